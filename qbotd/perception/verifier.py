"""Stage 2 of the learned detector: a small CNN that scores each proposal and refines it.

Input per proposal: the square window of side ``2 · context · radius`` around its centre (the
ball fills 1/``context`` of it; parts outside the image repeat the border), resized to
``patch_px``² with area averaging, as four channels — R, G, B (÷255) and the colour score of the
patch's pixels (``ColourTable.scores``; (score − 128)/64) — so the network sees both what the
ball looks like and how ball-coloured the venue's table says it is.  Output per proposal: the
logit of "a ball is centred here at about this size", and the corrections (du, dv) in radii and
log(r_true / r) — the centre and radius of the ball the network sees.

The network runs in OpenCV's ``cv2.dnn`` from the ONNX bytes in the model file (no other
runtime; docs/architecture.md has the measurement that chose it).  ``cv2.dnn`` spreads over the
threads OpenCV is allowed (the bench sets one).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.perception.colortable import ColourTable
from qbotd.perception.modelfile import ModelFileError, VerifierModel
from qbotd.perception.proposals import Proposal

SCORE_SCALE = 1.0 / 64.0


def extract(
    rgb: npt.NDArray[np.uint8], centres: Sequence[tuple[float, float, float]], patch_px: int, context: float
) -> npt.NDArray[np.uint8]:
    """RGB windows (N × patch × patch × 3) of (u, v, radius) centres (module doc)."""
    import cv2

    h, w = rgb.shape[:2]
    out = np.empty((len(centres), patch_px, patch_px, 3), np.uint8)
    for i, (u, v, r) in enumerate(centres):
        half = max(1.0, context * r)
        x0, y0 = int(math.floor(u - half + 0.5)), int(math.floor(v - half + 0.5))
        side = max(2, int(round(2 * half)))
        x1, y1 = x0 + side, y0 + side
        cx0, cy0, cx1, cy1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        if cx1 <= cx0 or cy1 <= cy0:
            out[i] = 0
            continue
        crop = rgb[cy0:cy1, cx0:cx1]
        if (cx0, cy0, cx1, cy1) != (x0, y0, x1, y1):
            crop = np.asarray(cv2.copyMakeBorder(crop, cy0 - y0, y1 - cy1, cx0 - x0, x1 - cx1, cv2.BORDER_REPLICATE), np.uint8)
        interp = cv2.INTER_AREA if side > patch_px else cv2.INTER_LINEAR
        out[i] = cv2.resize(crop, (patch_px, patch_px), interpolation=interp)
    return out


def network_input(patches: npt.NDArray[np.uint8], table: ColourTable) -> npt.NDArray[np.float32]:
    """N × 4 × patch × patch float32 (module doc) from RGB windows."""
    n, p = patches.shape[0], patches.shape[1]
    scores = table.scores(patches.reshape(n * p, p, 3)).reshape(n, p, p, 1) if n else np.zeros((0, p, p, 1), np.uint8)
    x = np.empty((n, 4, p, p), np.float32)
    x[:, :3] = patches.transpose(0, 3, 1, 2) * np.float32(1.0 / 255.0)
    x[:, 3] = (scores[..., 0].astype(np.float32) - 128.0) * np.float32(SCORE_SCALE)
    return x


def sigmoid(x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    out: npt.NDArray[np.float32] = (1.0 / (1.0 + np.exp(-np.clip(x, -30.0, 30.0)))).astype(np.float32)
    return out


class Verifier:
    """The model file's network in ``cv2.dnn`` (module doc)."""

    def __init__(self, model: VerifierModel) -> None:
        import cv2

        self.model = model
        try:
            self._net: Any = cv2.dnn.readNetFromONNX(np.frombuffer(model.onnx, np.uint8))
        except cv2.error as exc:
            first = str(exc).strip().splitlines()[-1] if str(exc).strip() else "unknown error"
            raise ModelFileError(f"{model.source}: the verifier network does not load in cv2.dnn: {first}") from None
        probe = np.zeros((1, 4, model.patch_px, model.patch_px), np.float32)
        out = self._forward(probe)
        if out.shape != (1, 4):
            raise ModelFileError(f"{model.source}: the verifier network outputs {out.shape[1:]} per patch, expected 4 values")

    def _forward(self, x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        self._net.setInput(x)
        return np.asarray(self._net.forward(), np.float32).reshape(x.shape[0], -1)

    def score(
        self, rgb: npt.NDArray[np.uint8], proposals: Sequence[Proposal], table: ColourTable
    ) -> list[tuple[float, float, float, float]]:
        """(probability, u, v, radius) of each proposal: the network's score and refined circle."""
        if not proposals:
            return []
        m = self.model
        patches = extract(rgb, [(p.u_px, p.v_px, p.radius_px) for p in proposals], m.patch_px, m.context)
        out = self._forward(network_input(patches, table))
        # Logits past ±30 are clipped: a probability that rounds to 1.0 in float32 still ranks.
        prob = sigmoid(out[:, 0]).astype(np.float64) + np.clip(out[:, 0], -30, 30).astype(np.float64) * 1e-9
        result = []
        for p, q, (du, dv, dlr) in zip(proposals, prob.tolist(), out[:, 1:4].tolist(), strict=True):
            r = p.radius_px
            result.append((q, p.u_px + float(np.clip(du, -1.5, 1.5)) * r, p.v_px + float(np.clip(dv, -1.5, 1.5)) * r, r * math.exp(float(np.clip(dlr, -1.5, 1.5)))))
        return result
