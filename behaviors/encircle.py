"""Encirclement (after Franchi, Stegagno & Oriolo 2016): a ring of radius r_d around the target.

In target-centred polar coordinates (ρ_i, φ_i) each robot uses only its ring neighbours — the
next robot counter-clockwise (gap β_i⁺) and the previous one (gap β_i⁻), by phase order:

    ρ̇_i = −k_ρ (ρ_i − r_d)
    φ̇_i = ω_d + k_φ (β_i⁺ − β_i⁻) / 2

The gaps sum to 2π, and the spacing law is a consensus on neighbouring gaps whose equilibrium is
β = 2π/n for every robot — n never appears, so the ring re-spaces by itself when a robot is lost
(its neighbours' gaps merge) or returns.  With the target velocity v_t as feed-forward the
Cartesian command is u_i = v_t + ρ̇_i e_ρ + ρ_i φ̇_i e_φ, saturated in norm (direction kept).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from qbotd.core.geometry import TWO_PI

Vec2 = tuple[float, float]


@dataclass(frozen=True, slots=True)
class EncircleParams:
    radius_m: float = 1.0
    angular_speed_radps: float = 0.0
    radial_gain: float = 1.0
    spacing_gain: float = 2.5
    max_speed_mps: float = 0.45


def _ccw(angle: float) -> float:
    """Angle mapped to [0, 2π)."""
    return angle % TWO_PI


def ring_gaps(own_phase: float, peer_phases: Sequence[float]) -> tuple[float, float]:
    """(β⁺, β⁻): counter-clockwise gap to the next robot and from the previous one, rad.

    Alone on the ring both gaps are 2π.  Coincident phases count as a zero gap.
    """
    if not peer_phases:
        return TWO_PI, TWO_PI
    ahead = min(_ccw(p - own_phase) or TWO_PI for p in peer_phases)
    behind = min(_ccw(own_phase - p) or TWO_PI for p in peer_phases)
    return ahead, behind


def encircle_velocity(
    own: Vec2, peers: Sequence[Vec2], target: Vec2, target_velocity: Vec2, p: EncircleParams
) -> Vec2:
    """The nominal single-integrator velocity (world frame, m/s) for one robot."""
    dx, dy = own[0] - target[0], own[1] - target[1]
    rho = math.hypot(dx, dy)
    phi = math.atan2(dy, dx)
    peer_phases = [math.atan2(q[1] - target[1], q[0] - target[0]) for q in peers]
    ahead, behind = ring_gaps(phi, peer_phases)
    phi_dot = p.angular_speed_radps + (p.spacing_gain * 0.5 * (ahead - behind) if peers else 0.0)
    rho_dot = -p.radial_gain * (rho - p.radius_m)
    er = (math.cos(phi), math.sin(phi))
    ephi = (-er[1], er[0])
    # Tangential speed uses at least a fraction of r_d so robots near the target still spread.
    tangential = max(rho, 0.5 * p.radius_m) * phi_dot
    ux = target_velocity[0] + rho_dot * er[0] + tangential * ephi[0]
    uy = target_velocity[1] + rho_dot * er[1] + tangential * ephi[1]
    return saturate_norm((ux, uy), p.max_speed_mps)


def hold_range_velocity(own: Vec2, target: Vec2, target_velocity: Vec2, p: EncircleParams) -> Vec2:
    """The radial part of the ring law alone: ρ̇ = v_t·e_ρ − k_ρ (ρ − r_d) along e_ρ, m/s.

    No spacing and no tangential feed-forward, so a robot driving it moves only toward or away
    from the target and can keep its camera on it (the fleet's acquisition phase).  The target's
    tangential motion is left to turning.
    """
    dx, dy = own[0] - target[0], own[1] - target[1]
    rho = math.hypot(dx, dy)
    if rho < 1e-9:
        return 0.0, 0.0
    ex, ey = dx / rho, dy / rho
    radial = target_velocity[0] * ex + target_velocity[1] * ey - p.radial_gain * (rho - p.radius_m)
    radial = max(-p.max_speed_mps, min(p.max_speed_mps, radial))
    return radial * ex, radial * ey


def saturate_norm(u: Vec2, max_norm: float) -> Vec2:
    """Scale ``u`` down to ``max_norm`` keeping its direction."""
    n = math.hypot(u[0], u[1])
    if n <= max_norm or n == 0.0:
        return u
    return u[0] * max_norm / n, u[1] * max_norm / n


def spacing_errors_rad(target: Vec2, positions: Sequence[Vec2]) -> list[float]:
    """|β_i⁺ − 2π/n| for every robot (the encirclement spacing metric), rad."""
    phases = [math.atan2(q[1] - target[1], q[0] - target[0]) for q in positions]
    n = len(phases)
    if n < 2:
        return [0.0] * n
    out = []
    for i, ph in enumerate(phases):
        ahead, _ = ring_gaps(ph, phases[:i] + phases[i + 1 :])
        out.append(abs(ahead - TWO_PI / n))
    return out
