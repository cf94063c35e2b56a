"""What ``qbotd vision eval`` writes beside its metrics: a per-image file and a contact sheet.

* :class:`PerImageWriter` — one row per scored image (``evaluation.ImageResult``): image, subset,
  outcome (hit, miss, false, correct_reject), the labelled balls, the detection (centroid,
  radius, confidence), the centroid error and the processing time.  CSV for a ``.csv`` path,
  JSON lines otherwise (``.jsonl``, ``.json``).
* :class:`ContactSheet` — the misses and false detections as tiles of one PNG, so a person sees
  what fails: each tile a crop around the missed ball (its box in yellow) or the false detection
  (its circle in red, the image's ball boxes in yellow), captioned with the image's path and
  the outcome.  Tiles are cropped as the images go by (at most ``max_tiles``), so memory stays
  small.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from qbotd.core.jsonsafe import finite_json
from qbotd.perception.evaluation import ImageResult

FIELDS = (
    "image", "subset", "outcome", "balls", "u_px", "v_px", "radius_px", "confidence",
    "error_px", "processing_ms", "reason",
)


class PerImageWriter:
    """Writes one row per image to ``path`` (CSV for ``.csv``, JSON lines otherwise)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._csv = path.suffix.lower() == ".csv"
        try:
            self._fh: IO[str] = path.open("w", newline="", encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"{path}: cannot write the per-image file: {exc.strerror}") from None
        self._writer = csv.DictWriter(self._fh, FIELDS) if self._csv else None
        if self._writer is not None:
            self._writer.writeheader()

    def add(self, r: ImageResult) -> None:
        t = r.target
        row: dict[str, Any] = {
            "image": r.labels.image,
            "subset": r.labels.subset,
            "outcome": r.outcome,
            "balls": len(r.labels.boxes),
            "u_px": t.u_px if t.detected else None,
            "v_px": t.v_px if t.detected else None,
            "radius_px": t.radius_px if t.detected else None,
            "confidence": round(t.confidence, 4) if t.detected else None,
            "error_px": r.error_px if math.isfinite(r.error_px) else None,
            "processing_ms": round(t.processing_ms, 3),
            "reason": t.reason,
        }
        if self._writer is not None:
            self._writer.writerow({k: "" if v is None else v for k, v in row.items()})
        else:
            self._fh.write(json.dumps(finite_json(row)) + "\n")

    def close(self) -> None:
        self._fh.close()


TILE_PX = 160
COLUMNS = 6
CAPTION_PX = 24
YELLOW = (255, 220, 0)
RED = (255, 0, 0)


class ContactSheet:
    """Tiles of the misses and false detections (module doc), written by :meth:`save`."""

    def __init__(self, max_tiles: int = 60) -> None:
        self.max_tiles = max_tiles
        self.tiles: list[npt.NDArray[np.uint8]] = []
        self.left_out = 0

    def add(self, r: ImageResult) -> None:
        if r.outcome not in ("miss", "false"):
            return
        if len(self.tiles) >= self.max_tiles:
            self.left_out += 1
            return
        self.tiles.append(_tile(r))

    def save(self, path: Path) -> int:
        """Write the sheet (a placeholder tile when nothing failed); returns the tile count."""
        import cv2

        tiles = self.tiles or [_caption(np.zeros((TILE_PX, TILE_PX, 3), np.uint8), "no misses", "no false detections")]
        rows = math.ceil(len(tiles) / COLUMNS)
        cols = min(COLUMNS, len(tiles))
        th, tw = tiles[0].shape[:2]
        sheet = np.zeros((rows * th, cols * tw, 3), np.uint8)
        for i, tile in enumerate(tiles):
            y, x = divmod(i, COLUMNS)
            sheet[y * th : (y + 1) * th, x * tw : (x + 1) * tw] = tile
        if not cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
            raise ValueError(f"{path}: cannot write the contact sheet")
        return len(self.tiles)


def _tile(r: ImageResult) -> npt.NDArray[np.uint8]:
    """A ``TILE_PX`` square crop around the failure, boxes and detection drawn, captioned."""
    import cv2

    t = r.target
    if r.outcome == "false":
        cu, cv, half = t.u_px, t.v_px, max(40.0, 3.0 * t.radius_px)
    else:
        box = r.labels.box
        assert box is not None
        cu, cv, half = box[0], box[1], max(40.0, 1.5 * max(box[2], box[3]))
    h, w = r.rgb.shape[:2]
    x0, y0 = int(max(0, cu - half)), int(max(0, cv - half))
    x1, y1 = int(min(w, cu + half)), int(min(h, cv + half))
    crop = np.ascontiguousarray(r.rgb[y0:y1, x0:x1].copy())
    for bx, by, bw, bh in r.labels.boxes:
        p0 = (round(bx - bw / 2 - x0), round(by - bh / 2 - y0))
        p1 = (round(bx + bw / 2 - x0), round(by + bh / 2 - y0))
        cv2.rectangle(crop, p0, p1, YELLOW, 1)
    if t.detected:
        cv2.circle(crop, (round(t.u_px - x0), round(t.v_px - y0)), max(2, round(t.radius_px)), RED, 1)
    side = max(crop.shape[0], crop.shape[1], 1)
    scale = (TILE_PX - CAPTION_PX) / side
    small = cv2.resize(crop, (max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    tile = np.zeros((TILE_PX, TILE_PX, 3), np.uint8)
    tile[: small.shape[0], : small.shape[1]] = small
    detail = f"conf {t.confidence:.2f}" if t.detected else "no detection"
    return _caption(tile, r.labels.image.split("/", 2)[-1][-26:], f"{r.outcome}: {detail}")


def _caption(tile: npt.NDArray[np.uint8], first: str, second: str) -> npt.NDArray[np.uint8]:
    import cv2

    y = TILE_PX - CAPTION_PX
    cv2.putText(tile, first, (2, y + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(tile, second, (2, y + 21), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 255), 1, cv2.LINE_AA)
    return tile
