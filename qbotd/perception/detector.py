"""The learned ball detector: colour table → proposals → verifier, composed.

``LearnedDetector.detect(rgb)`` shrinks the frame by ``ds`` (area averaging), scores its colours
with the current :class:`~qbotd.perception.colortable.ColourTable` (the model's generic one, or
adapted to a venue by :meth:`LearnedDetector.adapt`), takes the ``top`` proposals
(``proposals.propose``) and lets the verifier (``verifier.Verifier``) score and refine each; the
result is every proposal as a :class:`Scored`, most probable first.  Whether the best is good
enough (``model.threshold``), and what depth says about it, is the pipeline's decision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.perception.colortable import ColourTable
from qbotd.perception.modelfile import VerifierModel
from qbotd.perception.proposals import Proposal, propose
from qbotd.perception.verifier import Verifier


CENTRE_MARGIN = 1.4
CENTRE_SCORE = 144
"""Ball-coloured: at least one octave more likely ball than background (128 + 16)."""
CENTRE_AREA = (0.5, 1.6)
"""The coloured blob's area as a share of the network circle's for its centroid to be used."""
REFINE = 4
REFINE_MIN = 0.05
"""The second pass looks again at the ``REFINE`` most probable proposals with at least this
probability (each costs one more network input)."""


@dataclass(frozen=True, slots=True)
class Scored:
    """A verified proposal: the network's probability and its refined circle (full-res px)."""

    probability: float
    u_px: float
    v_px: float
    radius_px: float
    proposal: Proposal


def shrink(rgb: npt.NDArray[np.uint8], ds: int) -> npt.NDArray[np.uint8]:
    """``rgb`` at 1/``ds`` resolution (area averaging keeps a small ball's colour)."""
    if ds == 1:
        return rgb
    import cv2

    h, w = rgb.shape[:2]
    return np.asarray(cv2.resize(rgb, (w // ds, h // ds), interpolation=cv2.INTER_AREA), dtype=np.uint8)


class LearnedDetector:
    """One model file's detector; :meth:`adapt` switches its colour table (module doc)."""

    def __init__(self, model: VerifierModel, *, top: int = 12) -> None:
        self.model = model
        self.top = top
        self.verifier = Verifier(model)
        self.generic = ColourTable(model.ball, model.background)
        self.table = self.generic

    def adapt(self, ball_counts: npt.NDArray[np.float64] | None, background_counts: npt.NDArray[np.float64] | None, bits: int) -> None:
        """Mix a venue's colour counts (``bits`` per channel) into the generic table; None: back
        to the generic table (no calibration)."""
        if ball_counts is None or background_counts is None or ball_counts.sum() <= 0:
            self.table = self.generic
        else:
            self.table = self.generic.adapted(ball_counts, background_counts, bits)

    def proposals(self, rgb: npt.NDArray[np.uint8], ds: int, top: int | None = None, *, coarse: bool = False) -> list[Proposal]:
        """Stage 1 only: the proposals of a full-resolution RGB frame (``coarse``:
        ``proposals.propose``'s levels for balls filling much of the frame too)."""
        return propose(self.table.scores(shrink(rgb, ds)), ds, self.top if top is None else top, coarse=coarse)

    def detect(self, rgb: npt.NDArray[np.uint8], ds: int, top: int | None = None, *, coarse: bool = False) -> list[Scored]:
        """Every proposal of ``rgb``, verified, most probable first (module doc).  The
        ``REFINE`` most probable are verified once more on the window of their refined circle
        (a proposal off the ball's centre or size sees the ball better there).  ``coarse``: the
        caller has depth to check a big candidate's size (``proposals.BIG_LEVEL``)."""
        props = self.proposals(rgb, ds, top, coarse=coarse)
        scored = [
            Scored(q, u, v, r, p) for p, (q, u, v, r) in zip(props, self.verifier.score(rgb, props, self.table), strict=True)
        ]
        scored.sort(key=lambda s: -s.probability)
        head = [s for s in scored[:REFINE] if s.probability >= REFINE_MIN]
        if head:
            again = self.verifier.score(rgb, [Proposal(s.u_px, s.v_px, s.radius_px, s.probability) for s in head], self.table)
            refined = [
                Scored(q, u, v, r, s.proposal) if q >= s.probability else s
                for s, (q, u, v, r) in zip(head, again, strict=True)
            ]
            scored = sorted(refined + scored[len(head):], key=lambda s: -s.probability)
        if scored:
            scored[0] = self._colour_centred(rgb, scored[0])
        return scored

    def _colour_centred(self, rgb: npt.NDArray[np.uint8], s: Scored) -> Scored:
        """The winner's centre and radius from its ball-coloured pixels at full resolution, when
        they form one blob of about its size (``CENTRE_AREA``): the network's circle is good to a
        few pixels, a big ball's pixels give its centroid to a fraction of one.  Otherwise (a
        ball in shadow, half hidden, colour the table doubts) the network's circle stands."""
        import cv2

        h, w = rgb.shape[:2]
        m = CENTRE_MARGIN * s.radius_px + 2.0
        x0, y0 = max(0, int(s.u_px - m)), max(0, int(s.v_px - m))
        x1, y1 = min(w, int(s.u_px + m) + 1), min(h, int(s.v_px + m) + 1)
        if x1 - x0 < 3 or y1 - y0 < 3:
            return s
        mask = (self.table.scores(np.ascontiguousarray(rgb[y0:y1, x0:x1])) >= CENTRE_SCORE).astype(np.uint8)
        count, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count <= 1:
            return s
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = float(stats[k, cv2.CC_STAT_AREA])
        # The circle's area inside the image (a ball cut by the border shows only that part).
        vv, uu = np.ogrid[y0:y1, x0:x1]
        expected = float(np.count_nonzero((uu - s.u_px) ** 2 + (vv - s.v_px) ** 2 <= s.radius_px**2))
        u, v = float(cents[k][0]) + x0, float(cents[k][1]) + y0
        if not (CENTRE_AREA[0] * expected <= area <= CENTRE_AREA[1] * expected) or (u - s.u_px) ** 2 + (v - s.v_px) ** 2 > (0.5 * s.radius_px) ** 2:
            return s
        bw, bh = int(stats[k, cv2.CC_STAT_WIDTH]), int(stats[k, cv2.CC_STAT_HEIGHT])
        radius = max(float(np.sqrt(area / np.pi)), 0.5 * max(bw, bh))
        return Scored(s.probability, u, v, radius, s.proposal)
