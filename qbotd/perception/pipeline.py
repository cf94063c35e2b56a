"""The vision pipeline: one RGB-D frame in, a ``Perception`` (target + obstacles) out.

Stages (seed §4.2 and beyond):

1. *Check* the frame (``FrameError`` for wrong shape/dtype/size — never anything else).
2. *Propose* candidates at 1/``downscale`` resolution: colour mask (``color.ColorModel``) and
   connected components (``blobs``), or — for ``method = "hough"`` / ``"mog2"`` — circles or
   moving blobs (``alternatives``).
3. *Refine* the best few at full resolution inside their bounding box: centroid from the blob's
   moments (moved down for a blob shortened from below), area, outline.  With a learned field
   rule, candidates without field colour around them are rejected.  Nothing convincing at the
   coarse scale: the search is repeated once at full resolution with hysteresis.
4. *Corroborate* with depth: median depth of the blob's pixels (holes ignored), the sphere's centre
   range, and the size check (``blobs.depth_agreement``); without depth the checks are skipped and
   the confidence is lower.
5. *Report*: bearing (REP-103, positive left, ``−atan((u − cx)/fx)``), range, robot-frame position
   via ``camera_model.optical_to_robot``, confidence, reason, processing time; and the obstacle
   report from depth (``obstacles``) with the target's pixels excluded.

Pure processing, no I/O: the daemon runs ``process`` in a worker thread; the CLI and evaluation run
the very same object.  Call ``cv2.setNumThreads(1)`` (the bench does) for predictable single-core
timing; OpenCV otherwise spreads some calls over all cores.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics, CameraMount, optical_to_robot, sphere_centre_pixel
from qbotd.core.observation import Perception, TargetObservation
from qbotd.core.robot import RgbdFrame
from qbotd.perception import blobs
from qbotd.perception.blobs import Candidate
from qbotd.perception.calibration import (
    GLARE_MIN_PIXELS,
    ColorCalibration,
    field_coloured,
    field_share,
    glare_pixels,
    load_calibration,
)
from qbotd.perception.color import SCORE_OFFSET, ColorModel
from qbotd.perception.detector import LearnedDetector
from qbotd.perception.errors import FrameError
from qbotd.perception.frames import check_depth, check_rgb
from qbotd.perception.modelfile import VerifierModel, load_model
from qbotd.perception.obstacles import ObstacleDetector
from qbotd.perception.selftrain import SelfTraining
from qbotd.perception.settings import VisionSettings

REFINE_TOP = 3
"""Proposals that get depth-corroborated and ranked; only the winner is refined."""
CHECK_MAX = 8
"""With a field rule, proposals are checked until ``REFINE_TOP`` pass, at most this many."""
NO_DEPTH_FACTOR = 0.7
"""Confidence multiplier when the frame has no depth image at all."""
NO_READING_FACTOR = 0.6
"""… and when it has one but no reading on the blob."""
SPHERE_MEDIAN_DEPTH = math.sqrt(0.5)
"""Median over a sphere's visible disc of (centre z − surface z), in radii: for uniformly spread
pixels ρ² is uniform, so the median of √(R² − ρ²) is R·√½."""
DEPTH_DISC = 0.8
"""The learned method reads depth inside this share of its circle's radius (its rim mixes in
the background behind the ball)."""
DISC_MEDIAN_DEPTH = math.sqrt(1.0 - DEPTH_DISC**2 / 2.0)
"""The median surface offset over that disc, in radii (see ``SPHERE_MEDIAN_DEPTH``)."""


@dataclass(frozen=True, slots=True)
class Detection:
    """``process_detailed``'s result: the perception plus what the overlay and evaluation need."""

    perception: Perception
    best: Candidate | None
    candidates: tuple[Candidate, ...] = field(default=())


class VisionPipeline:
    """Finds the target and obstacles in RGB-D frames (see module doc)."""

    def __init__(
        self,
        settings: VisionSettings,
        intrinsics: CameraIntrinsics,
        mount: CameraMount,
        *,
        robot_radius_m: float = 0.175,
        model: VerifierModel | None = None,
    ) -> None:
        """``model``: the learned method's verifier model (default: ``settings.model_file``, or
        the shipped one); ``ModelFileError`` if that file is unusable."""
        self.settings = settings
        self.intrinsics = intrinsics
        self.mount = mount
        self.robot_radius_m = robot_radius_m
        cal = ColorCalibration.from_settings(settings)
        if settings.calibration_file:
            cal = load_calibration(Path(settings.calibration_file))
        self._model = ColorModel(cal)
        self._self_training = self._new_self_training(cal)
        self._pending_fold: tuple[npt.NDArray[np.uint8], Candidate, float] | None = None
        self._obstacles: dict[CameraIntrinsics, ObstacleDetector] = {}
        self._proposer = _make_proposer(settings)
        self._learned: LearnedDetector | None = None
        self._rgb_for_depth: npt.NDArray[np.uint8] = np.zeros((1, 1, 3), np.uint8)
        if settings.method == "learned":
            if model is None:
                model = load_model(Path(settings.model_file) if settings.model_file else None)
            self._learned = LearnedDetector(model, top=settings.proposals)
            self._adapt_learned(cal)

    def _adapt_learned(self, cal: ColorCalibration) -> None:
        """The learned detector's colour table follows the calibration's colour histograms
        (``qbotd vision calibrate`` and the recalibration mode store them); without them it is
        the model's generic table."""
        if self._learned is None:
            return
        if cal.color_space == "learned" and cal.target_counts and cal.background_counts:
            from qbotd.perception.calibration import decode_counts

            self._learned.adapt(decode_counts(cal.target_counts, cal.lut_bits), decode_counts(cal.background_counts, cal.lut_bits), cal.lut_bits)
        else:
            self._learned.adapt(None, None, cal.lut_bits)

    @property
    def calibration(self) -> ColorCalibration:
        return self._model.calibration

    def apply_calibration(self, cal: ColorCalibration) -> None:
        """Use ``cal`` from the next frame on (the daemon calls this after recalibration); what
        self-training learned from earlier frames is dropped."""
        self._model = ColorModel(cal)
        self._self_training = self._new_self_training(cal)
        self._pending_fold = None
        self._adapt_learned(cal)

    def maintain(self) -> bool:
        """Do the work the last frame left for later: a self-training fold (rebuilding the
        colour table costs ~5 ms, once a second at most).  The daemon's vision task calls this
        after it has published that frame's perception, so the fold adds no frame latency;
        if nobody does, the next :meth:`process` does it first.  True if the model changed."""
        pending, self._pending_fold = self._pending_fold, None
        if pending is None or self._self_training is None:
            return False
        adapted = self._self_training.fold(*pending)
        if adapted is None:
            return False
        self._model = ColorModel(adapted)
        return True

    def _new_self_training(self, cal: ColorCalibration) -> SelfTraining | None:
        s = self.settings
        if not s.self_training or s.method != "scored":
            return None
        st = SelfTraining(cal, s.self_training_weight)
        return st if st.active else None

    def process(self, frame: RgbdFrame) -> Perception:
        """Target and obstacles of one frame; ``FrameError`` if the frame itself is unusable."""
        return self.process_detailed(frame).perception

    def process_detailed(self, frame: RgbdFrame) -> Detection:
        self.maintain()
        started = time.perf_counter()
        rgb = check_rgb(frame.rgb)
        depth = check_depth(frame.depth_mm, rgb.shape)
        intr = self._intrinsics_for(frame, rgb.shape)
        s = self.settings
        ds = s.downscale if min(rgb.shape[0], rgb.shape[1]) >= 64 * s.downscale else 1
        if self._learned is not None:
            return self._learned_detection(frame, rgb, depth, intr, ds, started)
        proposals, checked, best = self._search(rgb, depth, intr, ds)
        # mog2's background model is tied to one image size; Hough at full resolution on a
        # cluttered scene costs seconds.  Both stay at the coarse scale.
        coarse_only = s.method in ("mog2", "hough")
        if ds > 1 and s.fine_fallback and not coarse_only and (best is None or best.confidence < s.min_confidence):
            # Nothing convincing at the coarse scale: a small or far ball may have been lost in
            # the shrink.  Search again at full resolution (costs ~4× the proposal stage).
            fine = self._fallback(rgb, depth, intr, checked)
            if fine[2] is not None and (best is None or fine[2].confidence > best.confidence):
                proposals, checked, best = fine
                ds = 1
        if best is not None and best.confidence < s.min_confidence:
            best_rejected = replace(best, reason=f"low confidence {best.confidence:.2f} < {s.min_confidence:.2f}")
            checked = [best_rejected if c is best else c for c in checked]
            best = None
        if self._self_training is not None and best is not None and ds > 1 and self._self_training.wants(best, frame.stamp_s):
            # A confirmed coarse detection: folded into the colour model by maintain(), before the
            # next frame (a copy: a driver may reuse its frame buffers).
            self._pending_fold = (rgb.copy(), best, frame.stamp_s)
        return self._detection(frame, depth, intr, best, checked, len(proposals), ds, started)

    def _detection(
        self,
        frame: RgbdFrame,
        depth: npt.NDArray[np.uint16] | None,
        intr: CameraIntrinsics,
        best: Candidate | None,
        checked: list[Candidate],
        proposals: int,
        ds: int,
        started: float,
    ) -> Detection:
        """Stage 5 for either method: obstacles (the target's box cut out), the observation."""
        exclude = best.bbox if best is not None else None
        obstacles = self._obstacle_detector(intr).detect(depth, frame.stamp_s, exclude)
        elapsed_ms = (time.perf_counter() - started) * 1000.0
        target = self._observation(frame.stamp_s, best, checked, intr, elapsed_ms)
        extras = {"candidates": float(proposals), "downscale": float(ds)}
        return Detection(Perception(target, obstacles, frame.seq, extras), best, tuple(checked))

    def _learned_detection(
        self,
        frame: RgbdFrame,
        rgb: npt.NDArray[np.uint8],
        depth: npt.NDArray[np.uint16] | None,
        intr: CameraIntrinsics,
        ds: int,
        started: float,
    ) -> Detection:
        """The learned method: the verifier's most probable proposal, if it reaches the model's
        threshold and depth (where there is a reading) agrees with a ball of the configured
        size; the next ones (at most ``REFINE_TOP``) if depth rejects it."""
        assert self._learned is not None
        threshold = self._learned.model.threshold
        self._rgb_for_depth = rgb
        scored = self._learned.detect(rgb, ds, coarse=depth is not None)
        checked: list[Candidate] = []
        best: Candidate | None = None
        for s in scored[:REFINE_TOP]:
            c = _scored_candidate(s.u_px, s.v_px, s.radius_px, s.probability, rgb.shape)
            if s.probability < threshold:
                c = replace(c, reason=f"verifier {s.probability:.2f} < {threshold:.2f}")
            else:
                c = self._depth_check(c, depth, intr)
            checked.append(c)
            if not c.reason:
                best = c
                break
        checked.extend(
            replace(_scored_candidate(s.u_px, s.v_px, s.radius_px, s.probability, rgb.shape), reason=f"verifier {s.probability:.2f}")
            for s in scored[len(checked):]
        )
        return self._detection(frame, depth, intr, best, checked, len(scored), ds, started)

    def _depth_check(self, c: Candidate, depth: npt.NDArray[np.uint16] | None, intr: CameraIntrinsics) -> Candidate:
        """Range from depth and the size check for a verified candidate: the median reading of
        the central half of its circle's box; a ball of the configured diameter at that range
        must look about as big (``blobs.depth_agreement``).  No depth image: the verifier's word
        stands; no reading on it: as ``_corroborate`` judges a blob without one."""
        if depth is None:
            return c
        s = self.settings
        x, y, w, h = c.bbox
        patch = depth[y : y + h, x : x + w]
        vv, uu = np.ogrid[y : y + h, x : x + w]
        disc = (uu - c.u_px) ** 2 + (vv - c.v_px) ** 2 <= (DEPTH_DISC * c.radius_px) ** 2
        if self._learned is not None:
            # The ball's own pixels (more likely ball than background colour): a ball cut by
            # the border or in front of a robot has other things inside its circle.
            own = self._learned.table.scores(np.ascontiguousarray(self._rgb_for_depth[y : y + h, x : x + w])) > SCORE_OFFSET
            disc &= own
        readings = patch[disc & (patch > 0)]
        radius_m = 0.5 * s.target_diameter_m
        if readings.size < 3:
            far = _apparent_radius_px(intr, radius_m, s.depth_max_m + radius_m)
            near = _apparent_radius_px(intr, radius_m, s.depth_min_m + radius_m)
            if c.radius_px > far * (1.0 + s.size_tolerance) and c.radius_px < near * (1.0 - s.size_tolerance):
                return replace(c, reason=f"no depth reading, yet a target beyond the {s.depth_max_m:g} m range would be smaller "
                               f"and one nearer than {s.depth_min_m:g} m bigger (radius {c.radius_px:.1f} px)")
            return replace(c, confidence=c.confidence * NO_READING_FACTOR)
        # Pixels within DEPTH_DISC radii: ρ² is uniform up to (a·R)², so the median of the
        # surface's offset in front of the centre plane is R·√(1 − a²/2).
        z_centre = _median(readings) * 0.001 + DISC_MEDIAN_DEPTH * radius_m
        xo, yo = _centre_offsets(intr, c.u_px, c.v_px, z_centre, radius_m)
        range_m = math.sqrt(xo * xo + yo * yo + z_centre * z_centre)
        expected = _apparent_radius_px(intr, radius_m, range_m)
        agreement, size_reason = blobs.depth_agreement(c.radius_px, expected, s.size_tolerance)
        return replace(
            c, reason=size_reason, confidence=c.confidence * (0.5 + 0.5 * agreement),
            depth_m=z_centre - SPHERE_MEDIAN_DEPTH * radius_m, range_m=range_m, expected_radius_px=expected,
        )

    def fallback_candidates(self, frame: RgbdFrame, coarse: Detection) -> tuple[Candidate, ...]:
        """The candidates the full-resolution fallback search checks in ``frame`` (``coarse``:
        its ``process_detailed`` result), run whether or not the coarse search was confident —
        what the pipeline would look at in that frame if its target were less clear.  The
        calibration's ceiling rule learns from them (``calibration._ceiling_row``)."""
        rgb = check_rgb(frame.rgb)
        depth = check_depth(frame.depth_mm, rgb.shape)
        intr = self._intrinsics_for(frame, rgb.shape)
        return tuple(self._fallback(rgb, depth, intr, list(coarse.candidates))[1])

    # -- stages -------------------------------------------------------------------------------

    def _fallback(
        self,
        rgb: npt.NDArray[np.uint8],
        depth: npt.NDArray[np.uint16] | None,
        intr: CameraIntrinsics,
        coarse: list[Candidate],
    ) -> tuple[list[Candidate], list[Candidate], Candidate | None]:
        """The full-resolution search with hysteresis; the coarse search's rejections stand."""
        veto = [c for c in coarse if c.reason and not c.at_border] if self._model.can_grow else []
        return self._search(rgb, depth, intr, 1, grow=True, veto=veto)

    def _search(
        self,
        rgb: npt.NDArray[np.uint8],
        depth: npt.NDArray[np.uint16] | None,
        intr: CameraIntrinsics,
        ds: int,
        *,
        grow: bool = False,
        veto: list[Candidate] | None = None,
    ) -> tuple[list[Candidate], list[Candidate], Candidate | None]:
        """(proposals, checked candidates, winner or None) at 1/``ds`` resolution.

        The few best proposals are ranked on their coarse geometry; only the winner is refined at
        full resolution and checked again with its exact pixels.  ``grow`` (the full-resolution
        fallback of a colour method): blobs are seeded on strong colour and grown over the
        model's grow level (hysteresis), so a small blurred ball whose core alone is strong
        colour reaches the minimum area.  ``veto``: candidates the coarse search rejected; a
        blob that is mostly one of them keeps its rejection (a learned model's growth makes a
        poster's edges ragged enough to pass the shape rules: the fallback is for what the
        shrink lost, not a second opinion on what it saw; blobs cut by the image border, whose
        shape says little at the coarse scale, are judged again)."""
        if grow:
            # The evidence image (if evidence blobs are on) also gives the grow levels.
            threshold = self.calibration.evidence_min_contrast
            evidence = self.color_evidence(rgb) if self.settings.evidence_blobs and threshold > 0 else None
            proposals = _color_proposals(self, rgb, ds, grow=True, evidence=evidence)
            if evidence is not None:
                proposals = _with_evidence(evidence, threshold, proposals, rgb, self.calibration)
        else:
            proposals = self._proposer(self, _shrink(rgb, ds), ds)
        checked = self._check_best(rgb, proposals, depth, intr, veto or [])
        best = blobs.rank(checked, self.settings.method)
        if best is not None:
            refined = self._check(rgb, self._refine(rgb, best, ds, grow=grow), depth, intr)
            checked = [refined if c is best else c for c in checked]
            best = refined if not refined.reason else None
        return proposals, checked, best

    def color_mask(self, rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
        """Binary target-colour mask (strong level) of an RGB image."""
        return self._model.mask(rgb)

    def color_evidence(self, rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8] | None:
        """Colour evidence of a learned model (``ColorModel.evidence``), else None."""
        return self._model.evidence(rgb)

    def color_masks(
        self,
        rgb: npt.NDArray[np.uint8],
        scale: int,
        *,
        grow: bool = False,
        evidence: npt.NDArray[np.uint8] | None = None,
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.bool_] | None]:
        """(closed weak-or-strong mask, strong pixels or None without a weak level) for blobs;
        ``grow``: the weak level reaches down to the model's grow level (``ColorModel.grow_levels``,
        read off ``rgb``'s ``evidence`` when given)."""
        if grow:
            raw, weak = self._model.grow_levels(rgb, evidence)
        else:
            raw, weak = self._model.levels(rgb), self._model.has_weak_level
        levels = close_mask(raw, scale)
        if not weak:
            return levels, None
        return levels, levels == 255

    def _intrinsics_for(self, frame: RgbdFrame, shape: tuple[int, ...]) -> CameraIntrinsics:
        h, w = shape[0], shape[1]
        for intr in (self.intrinsics, frame.intrinsics):
            if intr.width_px == w and intr.height_px == h:
                return intr
        raise FrameError(
            f"frame is {w}×{h} px but the camera intrinsics are "
            f"{self.intrinsics.width_px}×{self.intrinsics.height_px} px"
        )

    def _refine(self, rgb: npt.NDArray[np.uint8], c: Candidate, ds: int, *, grow: bool = False) -> Candidate:
        """Centroid, area and outline of the candidate from the full-resolution colour mask (with
        ``grow``: the hysteresis mask the candidate was found in)."""
        if ds == 1 and c.component is not None:
            return c

        h_img, w_img = rgb.shape[:2]
        x, y, w, h = c.bbox
        m = 2 * ds
        x0, y0 = max(0, x - m), max(0, y - m)
        x1, y1 = min(w_img, x + w + m), min(h_img, y + h + m)
        if c.color_fraction < 1.0:  # a non-colour proposal (hough, mog2): keep its geometry
            return c
        crop = np.ascontiguousarray(rgb[y0:y1, x0:x1])
        roi, strong = self.color_masks(crop, ds, grow=grow)
        found = _largest_blob(roi, strong, self.settings.connectivity)
        if found is None:
            return c
        (bx, by, bw, bh), comp, area, (cu, cv) = found
        hull, hu, hv = blobs.hull_geometry(comp)
        solid = hull <= 0 or area >= 0.9 * hull
        # A solid blob's pixel centroid is exact; a broken-up one's is pulled towards the parts
        # the threshold kept, so use the centroid of its hull (the whole ball's outline).
        u, v = (cu if solid else hu) + bx + x0, (cv if solid else hv) + by + y0
        if self._model.can_grow:
            # The position (not the shape judgement) comes from the blob grown over its own
            # shaded rim: a learned model tends to keep only a ball's lit side.  (With ``grow``
            # the mask above already is that.)
            grown = roi if grow else close_mask(self._model.grow_levels(crop)[0], ds)
            seed = np.zeros(grown.shape, bool)
            seed[by : by + bh, bx : bx + bw] = comp > 0
            g = _largest_blob(grown, seed & (grown > 0), self.settings.connectivity)
            if g is not None:
                (gx, gy, gw, gh), _, _, (gu, gv) = g
                u, v = gu + gx + x0, _lower_rim_corrected(gv, gw, gh) + gy + y0
        return replace(
            c,
            hull_area_px=hull,
            u_px=u,
            v_px=v,
            area_px=area,
            bbox=(bx + x0, by + y0, bw, bh),
            component=comp,
            grid_px=1,
        )

    def _check_best(
        self,
        rgb: npt.NDArray[np.uint8],
        proposals: list[Candidate],
        depth: npt.NDArray[np.uint16] | None,
        intr: CameraIntrinsics,
        veto: list[Candidate],
    ) -> list[Candidate]:
        """Check proposals in order until ``REFINE_TOP`` pass (or ``CHECK_MAX`` were checked): a
        few same-colour things off the field must not crowd out a small ball further down."""
        checked: list[Candidate] = []
        passed = 0
        for c in proposals[:CHECK_MAX]:
            if passed >= REFINE_TOP or (len(checked) >= REFINE_TOP and not self._model.calibration.field_min_fraction):
                break
            vetoed = next((v for v in veto if _mostly(v, c)), None)
            checked.append(replace(c, reason=vetoed.reason) if vetoed else self._check(rgb, c, depth, intr))
            passed += not checked[-1].reason
        return checked

    def _check(
        self, rgb: npt.NDArray[np.uint8], c: Candidate, depth: npt.NDArray[np.uint16] | None, intr: CameraIntrinsics
    ) -> Candidate:
        """Shape, depth and context checks (field, field-coloured, ceiling, glare) of one candidate;
        the field-coloured one needs the candidate's full-resolution pixels (``component``: a
        refined winner or an evidence blob)."""
        c = self._check_field(rgb, self._corroborate(_at_border(c, rgb.shape), depth, intr))
        cal = self._model.calibration
        if c.reason or self.settings.method == "largest":
            return c
        if cal.field_coloured_rule and c.component is not None and field_coloured(rgb, c, cal.field_hsv_lower, cal.field_hsv_upper):
            return replace(c, reason="field-coloured: most of its pixels are the field's colour (a patch of the field, not a ball on it)")
        ceiling = cal.ceiling_row_fraction * rgb.shape[0]
        if c.v_px < ceiling:
            return replace(c, reason=f"above the field: row {c.v_px:.0f} is above row {ceiling:.0f}, the "
                           "calibration's ceiling (its balls all lie below)")
        if not cal.glare_rule:
            return c
        glare = glare_pixels(rgb, c.u_px, c.v_px, c.radius_px)
        if glare >= GLARE_MIN_PIXELS:
            return replace(c, reason=f"next to glare: {glare} clipped-white pixels around it (calibration balls: none)")
        return c

    def _check_field(self, rgb: npt.NDArray[np.uint8], c: Candidate) -> Candidate:
        """The field rule (if learned) on a corroborated candidate.  A blob cut by the image
        border that is only rejected for its box-like shape is judged as a cut ball when the
        field surrounds it (the field vouches, as depth does in ``_corroborate``)."""
        cal = self._model.calibration
        if cal.field_min_fraction <= 0.0 or self.settings.method == "largest":
            return c
        cut = bool(c.reason) and self._cut_ball_possible(c) and not blobs.shape_reason(c, cut_by_border=True)
        if c.reason and (not cut or c.reason != blobs.shape_reason(c)):
            return c
        share = field_share(rgb, c.u_px, c.v_px, c.radius_px, cal.field_hsv_lower, cal.field_hsv_upper)
        if share >= cal.field_min_fraction:
            return replace(c, reason="") if cut else c
        return replace(c, reason=f"not on the field: {share:.0%} of its surroundings are field colour "
                       f"(calibration: at least {cal.field_min_fraction:.0%})")

    def _corroborate(
        self, c: Candidate, depth: npt.NDArray[np.uint16] | None, intr: CameraIntrinsics
    ) -> Candidate:
        """Shape checks, then depth: median range, sphere size consistency, confidence."""
        s = self.settings
        if s.method == "largest":
            shape_conf, reason = 1.0 - math.exp(-c.area_px / (3.0 * s.min_area_px)), ""
        else:
            reason = blobs.shape_reason(c) if c.color_fraction >= 1.0 else blobs.color_reason(c)
            shape_conf = blobs.shape_confidence(c, s.min_area_px)
        if depth is None:
            return blobs.with_score(c, shape_conf * NO_DEPTH_FACTOR, reason)
        x, y, w, h = c.bbox
        patch = depth[y : y + h, x : x + w]
        if c.component is not None and c.component.shape == patch.shape:
            readings = patch[(c.component > 0) & (patch > 0)]
        else:  # coarse geometry: the central half of the box is mostly the blob's own pixels
            inner = patch[h // 4 : h - h // 4, w // 4 : w - w // 4]
            readings = inner[inner > 0]
        radius_m = 0.5 * s.target_diameter_m
        if readings.size < 3:
            # No reading on the blob: a hole, or beyond the sensor's range.  Beyond the range a
            # sphere is at most this big; anything larger cannot be a far target.
            # Nearer than the minimum range it is at least as big as at that range.
            far = _apparent_radius_px(intr, radius_m, s.depth_max_m + radius_m)
            near = _apparent_radius_px(intr, radius_m, s.depth_min_m + radius_m)
            too_big = c.radius_px > far * (1.0 + s.size_tolerance)
            too_small = c.radius_px < near * (1.0 - s.size_tolerance)
            if reason and not too_small and self._cut_ball_possible(c):
                # Too near for a reading and cut by the border: its size says "near ball".
                reason = blobs.shape_reason(c, cut_by_border=True)
            if not reason and too_big and too_small and s.method != "largest":
                reason = (
                    f"no depth reading, yet a target beyond the {s.depth_max_m:g} m range would be smaller "
                    f"and one nearer than {s.depth_min_m:g} m bigger (radius {c.radius_px:.1f} px)"
                )
            return blobs.with_score(c, shape_conf * NO_READING_FACTOR, reason)
        z_centre = _median(readings) * 0.001 + SPHERE_MEDIAN_DEPTH * radius_m
        xo, yo = _centre_offsets(intr, c.u_px, c.v_px, z_centre, radius_m)
        range_m = math.sqrt(xo * xo + yo * yo + z_centre * z_centre)
        expected = _apparent_radius_px(intr, radius_m, range_m)
        agreement, size_reason = blobs.depth_agreement(c.radius_px, expected, s.size_tolerance)
        if s.method == "largest":  # the seed's rule: depth gives the range, never a veto
            agreement, size_reason = 1.0, ""
        if reason and not size_reason and self._cut_ball_possible(c):
            # Cut by the image border, a near ball's outline is no longer round; depth vouches.
            reason = blobs.shape_reason(c, cut_by_border=True)
        return blobs.with_score(
            c,
            shape_conf * (0.5 + 0.5 * agreement),
            reason or size_reason,
            depth_m=z_centre - SPHERE_MEDIAN_DEPTH * radius_m,
            range_m=range_m,
            expected_radius_px=expected,
        )

    def _cut_ball_possible(self, c: Candidate) -> bool:
        """A colour blob cut by the image border, which depth may vouch for as a near ball."""
        return c.at_border and c.color_fraction >= 1.0 and self.settings.method != "largest"

    def _observation(
        self,
        stamp_s: float,
        best: Candidate | None,
        checked: list[Candidate],
        intr: CameraIntrinsics,
        elapsed_ms: float,
    ) -> TargetObservation:
        if best is None:
            rejected = [c for c in checked if c.reason]
            if rejected:
                top = max(rejected, key=lambda c: c.score + c.area_px * 1e-9)
                reason = f"best candidate at ({top.u_px:.0f}, {top.v_px:.0f}) rejected: {top.reason}"
            else:
                reason = "no blob of target colour"
            return TargetObservation.missing(stamp_s, reason, elapsed_ms)
        x_m = y_m = math.nan
        if math.isfinite(best.range_m):
            radius_m = 0.5 * self.settings.target_diameter_m
            z_centre = best.depth_m + SPHERE_MEDIAN_DEPTH * radius_m
            xo, yo = _centre_offsets(intr, best.u_px, best.v_px, z_centre, radius_m)
            x_m, y_m, _ = optical_to_robot(self.mount, xo, yo, z_centre)
        return TargetObservation(
            detected=True,
            stamp_s=stamp_s,
            processing_ms=elapsed_ms,
            u_px=best.u_px,
            v_px=best.v_px,
            radius_px=best.radius_px,
            bearing_rad=intr.bearing_rad(best.u_px),
            range_m=best.range_m,
            x_m=x_m,
            y_m=y_m,
            confidence=min(1.0, best.confidence),
        )

    def _obstacle_detector(self, intr: CameraIntrinsics) -> ObstacleDetector:
        det = self._obstacles.get(intr)
        if det is None:
            det = ObstacleDetector(self.settings, intr, self.mount, self.robot_radius_m)
            self._obstacles[intr] = det
        return det


Blob = tuple[tuple[int, int, int, int], npt.NDArray[np.uint8], float, tuple[float, float]]


def _scored_candidate(u: float, v: float, r: float, probability: float, shape: tuple[int, ...]) -> Candidate:
    """A verified circle as a ``Candidate`` (box clipped to the image; no blob outline)."""
    h_img, w_img = shape[0], shape[1]
    x0, y0 = max(0, int(u - r)), max(0, int(v - r))
    x1, y1 = min(w_img, int(math.ceil(u + r)) + 1), min(h_img, int(math.ceil(v + r)) + 1)
    box = (x0, y0, max(1, x1 - x0), max(1, y1 - y0))
    touches = x0 <= 0 or y0 <= 0 or x1 >= w_img or y1 >= h_img
    return Candidate(u, v, math.pi * r * r, box, at_border=touches, confidence=probability, score=probability)


def _largest_blob(
    mask: npt.NDArray[np.uint8], strong: npt.NDArray[np.bool_] | None, connectivity: int
) -> Blob | None:
    """(bbox, its 0/255 crop, pixel count, centroid in the crop) of the biggest blob of ``mask``
    (with ``strong``: the biggest containing a strong pixel), or None."""
    import cv2

    if strong is None and connectivity == 8:
        # Outer contours are 8-connected, and far cheaper than labelling with statistics.
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            return None
        outline = max(contours, key=lambda k: (cv2.contourArea(k), len(k)))
        bx, by, bw, bh = cv2.boundingRect(outline)
        comp = np.zeros((bh, bw), np.uint8)
        cv2.drawContours(comp, [outline], -1, 255, -1, offset=(-bx, -by))
        comp = np.asarray(cv2.bitwise_and(comp, mask[by : by + bh, bx : bx + bw]), np.uint8)  # holes stay holes
        m = cv2.moments(comp, binaryImage=True)
        if m["m00"] <= 0:
            return None
        return (bx, by, bw, bh), np.asarray(comp, np.uint8), float(m["m00"]), (m["m10"] / m["m00"], m["m01"] / m["m00"])
    count, labels, stats, cents = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask, connectivity, cv2.CV_32S, cv2.CCL_BBDT
    )
    if count <= 1:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA]
    if strong is not None:
        areas = np.where(np.bincount(labels[strong], minlength=count)[1:] > 0, areas, 0)
        if not areas.any():
            return None
    k = 1 + int(np.argmax(areas))
    bx, by, bw, bh, area = (int(v) for v in stats[k])
    crop = np.ascontiguousarray(np.where(labels[by : by + bh, bx : bx + bw] == k, 255, 0).astype(np.uint8))
    return (bx, by, bw, bh), crop, float(area), (float(cents[k][0]) - bx, float(cents[k][1]) - by)


def _mostly(inner: Candidate, outer: Candidate) -> bool:
    """``inner``'s centre lies in ``outer``'s box and it has at least half of ``outer``'s area."""
    x, y, w, h = outer.bbox
    return x <= inner.u_px < x + w and y <= inner.v_px < y + h and inner.area_px >= 0.5 * outer.area_px


LOWER_RIM_SHIFT = 0.25
"""At most this share of the blob's height the centre may move down (``_lower_rim_corrected``)."""


def _lower_rim_corrected(v_px: float, width_px: int, height_px: int) -> float:
    """Centre row of a blob wider than tall, in its box: towards the centre of the circle through
    its top edge with its width as diameter, at most ``LOWER_RIM_SHIFT`` × its height below the
    pixel centroid.  Lit from above, a ball's lower rim is too dark for the colour model, and a
    robot in front hides a ball's lower part: both shorten the blob from below and lift its
    centroid (2–4 px on 10–25 px balls in the RoboCup halls).  The cap keeps the estimate in the
    middle half of what is visible, so a ball hidden more than that is not pushed off its pixels."""
    if width_px <= height_px:
        return v_px
    return min((width_px - 1) / 2.0, v_px + LOWER_RIM_SHIFT * height_px)


def _median(values: npt.NDArray[np.uint16]) -> float:
    """Median (upper median for an even count) without ``np.median``'s per-call overhead."""
    k = values.size // 2
    return float(np.partition(values, k)[k])


def _at_border(c: Candidate, shape: tuple[int, ...]) -> Candidate:
    x, y, w, h = c.bbox
    touches = x <= 0 or y <= 0 or x + w >= shape[1] or y + h >= shape[0]
    return replace(c, at_border=touches) if touches != c.at_border else c


def _centre_offsets(intr: CameraIntrinsics, u_px: float, v_px: float, z_m: float, radius_m: float) -> tuple[float, float]:
    """Optical-frame (x, y) of the ball's centre at depth ``z_m`` from its blob's centroid.

    Off axis the centroid of a sphere's image lies outside the centre's projection (the image
    is an ellipse stretched radially): up to 5 mm sideways at 1 m at the image border, a bias
    the fleet's shared estimate turned into a wrong turn rate.  ``sphere_centre_pixel`` undoes
    it (the range it needs comes from the uncorrected ray: the difference is second order).
    """
    xo = (u_px - intr.cx_px) / intr.fx_px * z_m
    yo = (v_px - intr.cy_px) / intr.fy_px * z_m
    uc, vc = sphere_centre_pixel(intr, u_px, v_px, radius_m, math.sqrt(xo * xo + yo * yo + z_m * z_m))
    return (uc - intr.cx_px) / intr.fx_px * z_m, (vc - intr.cy_px) / intr.fy_px * z_m


def _apparent_radius_px(intr: CameraIntrinsics, radius_m: float, range_m: float) -> float:
    """Image radius of a sphere whose centre is ``range_m`` away: f·tan(asin(r/d))."""
    return intr.fx_px * radius_m / math.sqrt(max(range_m**2 - radius_m**2, 1e-6))


def close_mask(mask: npt.NDArray[np.uint8], scale: int) -> npt.NDArray[np.uint8]:
    """Morphological closing with a (2·scale+1)² square at full resolution (3×3 at 1/scale):
    a ball broken up by a highlight, a shadow or a thin occluder becomes one blob again."""
    import cv2

    size = 2 * scale + 1
    return np.asarray(cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((size, size), np.uint8)), dtype=np.uint8)


def _shrink(rgb: npt.NDArray[np.uint8], ds: int) -> npt.NDArray[np.uint8]:
    if ds == 1:
        return rgb
    import cv2

    h, w = rgb.shape[:2]
    # Area averaging (not nearest): a small ball's colour survives the shrink.
    return np.asarray(cv2.resize(rgb, (w // ds, h // ds), interpolation=cv2.INTER_AREA), dtype=np.uint8)


def _color_proposals(
    p: VisionPipeline,
    small: npt.NDArray[np.uint8],
    ds: int,
    *,
    grow: bool = False,
    evidence: npt.NDArray[np.uint8] | None = None,
) -> list[Candidate]:
    s = p.settings
    mask, strong = p.color_masks(small, 1, grow=grow, evidence=evidence)
    found = blobs.components(mask, s.connectivity, s.min_area_px, ds, strong=strong)  # largest first
    if s.method == "largest":
        return found
    return sorted(found, key=lambda c: -_prior(c, s.min_area_px))


def _with_evidence(
    scores: npt.NDArray[np.uint8],
    threshold: float,
    proposals: list[Candidate],
    rgb: npt.NDArray[np.uint8],
    cal: ColorCalibration,
) -> list[Candidate]:
    """``proposals`` interleaved with the peaks of the colour evidence ``scores`` of at least
    ``threshold`` octaves (``blobs.evidence_candidates``) that are roundish
    (``blobs.EVIDENCE_MIN_ASPECT``), not field-coloured themselves when a field rule is learned
    (``calibration.field_coloured``: a patch of carpet, not a ball on it) and lie outside every
    proposal's (and earlier peak's) box, so both sources get checked (``_check_best`` looks at
    the first few only)."""
    boxes = [c.bbox for c in proposals]
    extra: list[Candidate] = []
    field_rule = cal.field_min_fraction > 0.0
    for e, _ in blobs.evidence_candidates(blobs.evidence_contrast(scores), threshold):
        if e.aspect < blobs.EVIDENCE_MIN_ASPECT or any(x <= e.u_px < x + w and y <= e.v_px < y + h for x, y, w, h in boxes):
            continue
        # Last, as the only test with pixel work (an HSV conversion of the blob's box).
        if field_rule and field_coloured(rgb, e, cal.field_hsv_lower, cal.field_hsv_upper):
            continue
        extra.append(e)
        boxes.append(e.bbox)
    merged: list[Candidate] = []
    for i in range(max(len(proposals), len(extra))):
        merged.extend(group[i] for group in (proposals, extra) if i < len(group))
    return merged


def _prior(c: Candidate, min_area_px: float) -> float:
    """Pre-refinement ranking: shape confidence, 0 for blobs the shape rules reject (ties: area)."""
    ok = 0.0 if blobs.shape_reason(c) else 1.0
    return ok * blobs.shape_confidence(c, min_area_px) * math.sqrt(c.area_px)


class Proposer(Protocol):
    """Stage 2: candidates from the 1/``ds`` image, most promising first."""

    def __call__(self, p: VisionPipeline, small: npt.NDArray[np.uint8], ds: int) -> list[Candidate]: ...


def _make_proposer(settings: VisionSettings) -> Proposer:
    if settings.method == "hough":
        from qbotd.perception.alternatives import HoughProposer

        return HoughProposer(settings)
    if settings.method == "mog2":
        from qbotd.perception.alternatives import Mog2Proposer

        return Mog2Proposer(settings)
    return _color_proposals
