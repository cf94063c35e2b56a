"""From labelled images to a model file: the generic colour table, the samples, the network.

:func:`fit` is what ``qbotd vision train`` and every fold of ``qbotd vision crossval`` run, with
the same :class:`Recipe` (the defaults are the shipped model's): the ball and background colour
counts of the training images give the generic table; the samples (``samples.build``) under that
table train the verifier (``train.train``, PyTorch); the result is a
:class:`~qbotd.perception.modelfile.VerifierModel` ready for ``save_model``.

:func:`load_folders` reads the shared data's folders (the CSV format of
``robocup-msl/ball_boxes_pixels.csv``) as :class:`~qbotd.perception.learning.samples.LabelledImage`
grouped by date (the first path component: one date is one venue and one light).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from qbotd.perception.colortable import ColourTable
from qbotd.perception.evaluation import group_by_image, read_labels
from qbotd.perception.frames import read_rgb
from qbotd.perception.learning.samples import LabelledImage, build, colour_counts, hard_negatives
from qbotd.perception.modelfile import VerifierModel
from qbotd.perception.verifier import Verifier

LABELS_FILE = "ball_boxes_pixels.csv"


@dataclass(frozen=True, slots=True)
class Recipe:
    """Everything that decides a trained model (seeded: the same recipe, the same model)."""

    patch_px: int = 24
    context: float = 1.5
    ds: int = 2
    top: int = 16
    jitter: int = 6
    augment: float = 0.6
    epochs: int = 12
    seed: int = 0
    threshold: float = 0.5
    synthetic_frames: int = 120
    hard_rounds: int = 1
    hard_top: int = 48
    hard_min_probability: float = 0.3


@dataclass(frozen=True, slots=True)
class Folder:
    """One session folder of a data set: its images and its group (date)."""

    root: Path
    name: str
    images: tuple[LabelledImage, ...]

    @property
    def group(self) -> str:
        return self.name.split("/", 1)[0]


def load_folders(roots: Sequence[Path], on_image: Callable[[], None] | None = None) -> list[Folder]:
    """Every folder of every data set under ``roots`` (each with a ``ball_boxes_pixels.csv``)."""
    folders: list[Folder] = []
    for root in roots:
        labels = read_labels(root / LABELS_FILE)
        by_folder: dict[str, list[LabelledImage]] = {}
        for im in group_by_image(labels):
            group = im.image.split("/", 1)[0]
            by_folder.setdefault(im.subset, []).append(
                LabelledImage(read_rgb(root / im.image), im.boxes, group, im.image)
            )
            if on_image is not None:
                on_image()
        folders.extend(Folder(root, name, tuple(images)) for name, images in sorted(by_folder.items()))
    return folders


def fit(
    images: Sequence[LabelledImage],
    recipe: Recipe,
    *,
    threads: int = 2,
    progress: Callable[[str, int, int], None] | None = None,
    data: str = "",
) -> VerifierModel:
    """Train a model on ``images`` with ``recipe`` (module doc).  ``progress(stage, done,
    total)``; ``data`` names the training data in the model's card."""
    from qbotd.perception.learning.train import train

    ball, background = colour_counts(images)
    table = ColourTable.from_counts(ball, background)
    samples = build(
        images, table, patch_px=recipe.patch_px, context=recipe.context, ds=recipe.ds, top=recipe.top,
        jitter=recipe.jitter, augment_p=recipe.augment, seed=recipe.seed,
    )
    if progress is not None:
        progress("samples", samples.y.size, samples.y.size)

    rounds = 1 + recipe.hard_rounds
    done = [0]

    def on_epoch(_epoch: int, _epochs: int, loss: float) -> None:
        done[0] += 1
        if progress is not None:
            progress(f"epochs (loss {loss:.3f})", done[0], rounds * recipe.epochs)

    onnx = train(samples, patch_px=recipe.patch_px, epochs=recipe.epochs, seed=recipe.seed, threads=threads, progress=on_epoch)
    model = VerifierModel(table.ball, table.background, onnx, recipe.patch_px, recipe.context, recipe.threshold)
    if recipe.hard_rounds:
        # Round two: the first network's confident mistakes on the training images join the
        # negatives, and the network is trained again from the same seed.
        verifier = Verifier(model)
        mistakes = hard_negatives(
            images, lambda rgb, props: [q for q, *_ in verifier.score(rgb, props, table)], table,
            ds=recipe.ds, top=recipe.hard_top, min_probability=recipe.hard_min_probability,
        )
        samples = build(
            images, table, patch_px=recipe.patch_px, context=recipe.context, ds=recipe.ds, top=recipe.top,
            jitter=recipe.jitter, augment_p=recipe.augment, seed=recipe.seed, extra_negatives=mistakes,
        )
        if progress is not None:
            progress("hard negatives", sum(len(m) for m in mistakes), samples.y.size)
        onnx = train(samples, patch_px=recipe.patch_px, epochs=recipe.epochs, seed=recipe.seed, threads=threads, progress=on_epoch)
    training = {
        "recipe": asdict(recipe),
        "data": data,
        "images": len(images),
        "samples": int(samples.y.size),
        "positives": samples.positives,
    }
    return VerifierModel(table.ball, table.background, onnx, recipe.patch_px, recipe.context, recipe.threshold, training=training)
