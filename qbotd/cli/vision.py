"""``qbotd vision detect|calibrate|eval``: the perception pipeline on image files.

The commands run exactly the daemon's ``VisionPipeline``; their flags and JSON keys are stable
(scripts depend on them).  Bad input (unreadable image, wrong shape, depth size mismatch, bad
labels or calibration file) is one line on stderr and a non-zero exit.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from qbotd.cli.common import (
    CliError,
    add_config_options,
    non_negative_int,
    positive_float,
    print_json,
    robot_config_from_args,
)


def register(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("vision", help="find the target in image files")
    vsub = parser.add_subparsers(dest="vision", metavar="ACTION", parser_class=type(parser))
    vsub.required = True

    p = vsub.add_parser("detect", help="detect the target in one image (optionally with depth)")
    p.add_argument("image", type=Path, metavar="IMAGE")
    p.add_argument("--depth", type=Path, default=None, metavar="DEPTH_PNG", help="16-bit depth PNG, same size")
    p.add_argument("--depth-scale", type=positive_float, default=0.001, metavar="S", help="metres per depth unit (default 0.001; TUM/Kinect PNGs: 0.0002)")
    p.add_argument("--calibration", type=Path, default=None, metavar="FILE", help="calibration TOML from `qbotd vision calibrate`")
    p.add_argument("--overlay", type=Path, default=None, metavar="OUT.png", help="write the debug overlay here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_options(p)
    p.set_defaults(handler=_detect)

    p = vsub.add_parser("calibrate", help="learn colour thresholds from labelled frames")
    p.add_argument("images", type=Path, nargs="+", metavar="IMAGES")
    p.add_argument("--labels", type=Path, required=True, metavar="LABELS.csv")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="calibration.toml")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_options(p)
    p.set_defaults(handler=_calibrate)

    p = vsub.add_parser("eval", help="detection rate, false detections and centroid error on labelled images")
    p.add_argument("--images", type=Path, required=True, metavar="DIR")
    p.add_argument("--labels", type=Path, required=True, metavar="LABELS.csv")
    p.add_argument("--calibration", type=Path, default=None, metavar="FILE")
    p.add_argument("--calibrate-first", type=int, default=0, metavar="N", help="per subset (image directory), learn from its first N labelled frames with a target and evaluate on the rest")
    p.add_argument("--calibrate-sample", type=int, default=0, metavar="N", help="as --calibrate-first, but N random labelled frames with a target per subset (see --seed, --seeds)")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="K", help="random seed of --calibrate-sample (default 0)")
    p.add_argument("--seeds", type=_seed_range, default=None, metavar="A-B", help="with --calibrate-sample: one run per seed A..B (or a list A,B,C) and the spread of the metrics")
    p.add_argument("--per-image", type=Path, default=None, metavar="FILE", help="write one row per image (outcome, detection, error): CSV for .csv, else JSON lines")
    p.add_argument("--contact-sheet", type=Path, default=None, metavar="OUT.png", help="write the misses and false detections as tiles of one PNG")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_options(p)
    p.set_defaults(handler=_eval)

    p = vsub.add_parser("train", help="rebuild the learned detector's model file from labelled data (needs the [train] extra)")
    p.add_argument("--data", type=Path, nargs="+", default=list(DEFAULT_DATA), metavar="DIR", help="data sets with ball_boxes_pixels.csv (default: ../shared/data/robocup-venues ../shared/data/robocup-msl)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="MODEL.qbm", help="where to write the model file")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="K")
    p.add_argument("--epochs", type=_positive_int, default=None, metavar="N", help="training passes (default: the shipped recipe's)")
    p.add_argument("--synthetic", type=non_negative_int, default=None, metavar="N", help="synthetic renders added to the training data (default: the recipe's)")
    p.add_argument("--threads", type=_positive_int, default=2, metavar="N", help="CPU threads for training (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_options(p)
    p.set_defaults(handler=_train)

    p = vsub.add_parser("crossval", help="grouped cross-validation of the learned detector (folds by date)")
    p.add_argument("--data", type=Path, nargs="+", default=list(DEFAULT_DATA), metavar="DIR")
    p.add_argument("--folds", type=_positive_int, default=4, metavar="K")
    p.add_argument("--calibrate-first", type=non_negative_int, default=5, metavar="N", help="per test folder, calibrate from its first N images with a ball (default 5)")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="K")
    p.add_argument("--epochs", type=_positive_int, default=None, metavar="N")
    p.add_argument("--synthetic", type=non_negative_int, default=None, metavar="N")
    p.add_argument("--threads", type=_positive_int, default=2, metavar="N")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="RESULT.json", help="also write the JSON result here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_options(p)
    p.set_defaults(handler=_crossval)


DEFAULT_DATA = (Path("../shared/data/robocup-venues"), Path("../shared/data/robocup-msl"))


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _settings(args: argparse.Namespace) -> Any:
    cfg = robot_config_from_args(args)
    return cfg, cfg.vision


def _load_cal(path: Path | None) -> Any:
    if path is None:
        return None
    from qbotd.perception.calibration import load_calibration

    return load_calibration(path)


def _detect(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from qbotd.core.robot import RgbdFrame
    from qbotd.perception.errors import FrameError
    from qbotd.perception.evaluation import image_intrinsics
    from qbotd.perception.frames import read_depth_mm, read_rgb
    from qbotd.perception.overlay import draw_overlay
    from qbotd.perception.pipeline import VisionPipeline

    cfg, settings = _settings(args)
    cal = _load_cal(args.calibration)
    try:
        rgb = read_rgb(args.image)
        depth = read_depth_mm(args.depth, args.depth_scale) if args.depth else np.zeros((0, 0), np.uint16)
        h, w = rgb.shape[:2]
        intr = cfg.camera.intrinsics()
        if (intr.width_px, intr.height_px) != (w, h):
            intr = image_intrinsics(w, h)
        pipe = VisionPipeline(settings, intr, cfg.camera.mount(), robot_radius_m=cfg.limits.robot_radius_m)
        if cal is not None:
            pipe.apply_calibration(cal)
        det = pipe.process_detailed(RgbdFrame(rgb, depth, 0.0, 0, intr))
    except FrameError as exc:
        raise CliError(str(exc)) from None
    if args.overlay is not None:
        bgr = cv2.cvtColor(draw_overlay(rgb, det), cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(args.overlay), bgr):
            raise CliError(f"{args.overlay}: cannot write the overlay image")
    t, ob = det.perception.target, det.perception.obstacles
    if args.json:
        print_json({
            "image": str(args.image),
            "width_px": w,
            "height_px": h,
            "method": settings.method,
            "detected": t.detected,
            "u_px": t.u_px,
            "v_px": t.v_px,
            "radius_px": t.radius_px,
            "bearing_rad": t.bearing_rad,
            "range_m": t.range_m,
            "x_m": t.x_m,
            "y_m": t.y_m,
            "confidence": t.confidence,
            "reason": t.reason,
            "processing_ms": t.processing_ms,
            "candidates": [
                {"u_px": c.u_px, "v_px": c.v_px, "area_px": c.area_px, "confidence": c.confidence, "range_m": c.range_m, "reason": c.reason}
                for c in det.candidates
            ],
            "obstacles": {
                "nearest_m": ob.nearest_m,
                "nearest_bearing_rad": ob.nearest_bearing_rad,
                "sectors_free": list(ob.sectors_free),
                "sector_bearings_rad": list(ob.sector_bearings_rad),
                "sector_range_m": ob.sector_range_m,
                "valid_fraction": ob.valid_fraction,
            },
        })
    elif t.detected:
        rng = f"range {t.range_m:.3f} m" if math.isfinite(t.range_m) else "no range (no depth)"
        print(f"target at ({t.u_px:.1f}, {t.v_px:.1f}) px, radius {t.radius_px:.1f} px, bearing {t.bearing_rad:+.3f} rad, {rng}, confidence {t.confidence:.2f}")
    else:
        print(f"no target: {t.reason}")
    return 0


def _match_labels(images: list[Path], labels: list[Any]) -> list[tuple[Path, Any]]:
    """Each image with its label row (the row whose relative path ends the image's path)."""
    out = []
    for image in images:
        posix = image.resolve().as_posix()
        rows = [lab for lab in labels if posix.endswith("/" + lab.image.lstrip("./")) or image.as_posix() == lab.image]
        if not rows:
            raise CliError(f"{image}: not listed in the labels file")
        out.append((image, rows[0]))
    return out


def _calibrate(args: argparse.Namespace) -> int:
    from qbotd.perception.calibration import ColorCalibration, learn_from_labels, save_calibration
    from qbotd.perception.errors import FrameError
    from qbotd.perception.evaluation import read_labels
    from qbotd.perception.frames import read_rgb

    _cfg, settings = _settings(args)
    try:
        labels = read_labels(args.labels)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    pairs = _match_labels(list(args.images), labels)
    try:
        frames = [(read_rgb(path), lab.box) for path, lab in pairs]
        cal = learn_from_labels(
            frames,
            ColorCalibration.from_settings(settings),
            source=f"qbotd vision calibrate ({len(frames)} frames)",
            settings=settings,
        )
    except FrameError as exc:
        raise CliError(str(exc)) from None
    except ValueError as exc:
        raise CliError(f"{args.labels}: {exc}") from None
    save_calibration(cal, args.output)
    summary = {
        "output": str(args.output),
        "frames": len(frames),
        "frames_with_target": sum(1 for _, box in frames if box is not None),
        "target_pixels": cal.target_pixels,
        "hsv_lower": list(cal.hsv_lower),
        "hsv_upper": list(cal.hsv_upper),
    }
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {args.output}: learned from {summary['frames_with_target']} of {len(frames)} frames, {cal.target_pixels} target pixels; HSV {cal.hsv_lower}–{cal.hsv_upper}")
    return 0


def _seed_range(text: str) -> list[int]:
    """``A-B`` (inclusive) or ``A,B,C`` → the seeds."""
    try:
        if "-" in text.strip("-"):
            a, b = (int(v) for v in text.split("-", 1))
            seeds = list(range(a, b + 1))
        else:
            seeds = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A-B or A,B,C (integers), got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"expected at least one seed >= 0, got {text!r}")
    return seeds


def _eval(args: argparse.Namespace) -> int:
    from qbotd.perception.errors import FrameError
    from qbotd.perception.evaluation import ImageResult, check_images_exist, evaluate, evaluate_seeds, read_labels
    from qbotd.perception.reports import ContactSheet, PerImageWriter

    _cfg, settings = _settings(args)
    for flag, value in (("--calibrate-first", args.calibrate_first), ("--calibrate-sample", args.calibrate_sample)):
        if value < 0:
            raise CliError(f"{flag}: expected a count >= 0, got {value}")
    if args.calibrate_first and args.calibrate_sample:
        raise CliError("--calibrate-first and --calibrate-sample exclude each other")
    if args.seeds is not None and not args.calibrate_sample:
        raise CliError("--seeds needs --calibrate-sample N")
    if args.seeds is not None and (args.per_image or args.contact_sheet):
        raise CliError("--per-image and --contact-sheet score one run: not with --seeds")
    if not args.images.is_dir():
        raise CliError(f"{args.images}: not a directory")
    cal = _load_cal(args.calibration)
    writer: PerImageWriter | None = None
    sheet = ContactSheet() if args.contact_sheet else None

    def on_image(r: ImageResult) -> None:
        if writer is not None:
            writer.add(r)
        if sheet is not None:
            sheet.add(r)

    try:
        labels = read_labels(args.labels)
        check_images_exist(args.images, labels)
        if args.seeds is not None:
            spread = evaluate_seeds(args.images, labels, settings, count=args.calibrate_sample, seeds=args.seeds, calibration=cal)
        else:
            writer = PerImageWriter(args.per_image) if args.per_image else None
            result = evaluate(
                args.images, labels, settings, calibration=cal, calibrate_first=args.calibrate_first,
                calibrate_sample=args.calibrate_sample, seed=args.seed, on_image=on_image,
            )
            if sheet is not None:
                sheet.save(args.contact_sheet)
    except FrameError as exc:
        raise CliError(str(exc)) from None
    except ValueError as exc:
        raise CliError(str(exc)) from None
    finally:
        if writer is not None:
            writer.close()
    if args.seeds is not None:
        return _print_spread(spread, args.json)
    if args.json:
        print_json(result)
        return 0
    subsets: dict[str, dict[str, Any]] = result["subsets"]  # type: ignore[assignment]
    rows = [("all", result)] + list(subsets.items())
    print(f"{'subset':<16} {'images':>6} {'target':>6} {'det':>4} {'rate':>6} {'false':>5} {'f.rate':>6} {'err px':>7} {'ms':>6}")
    for name, r in rows:
        print(
            f"{name:<16} {r['images']:>6} {r['with_target']:>6} {r['detected']:>4} {_f(r['detection_rate']):>6} "
            f"{r['false_detections']:>5} {_f(r['false_detection_rate']):>6} {_f(r['centroid_error_px_median'], 2):>7} {_f(r['ms_per_frame_median'], 2):>6}"
        )
    sys.stdout.flush()
    return 0


def _print_spread(spread: dict[str, Any], as_json: bool) -> int:
    if as_json:
        print_json(spread)
        return 0
    parts = [k for k in spread["spread"]]
    print(f"calibrated on {spread['calibrate_sample']} random labelled frames per subset; detected/with target, false")
    print(f"{'seed':>4} " + " ".join(f"{p:>22}" for p in parts))
    for run in spread["runs"]:
        cells = [f"{run[p]['detected']}/{run[p]['with_target']} {_f(run[p]['detection_rate'])} f{run[p]['false_detections']}" for p in parts]
        print(f"{run['seed']:>4} " + " ".join(f"{c:>22}" for c in cells))
    for key in ("detection_rate", "false_detection_rate", "centroid_error_px_median"):
        cells = [
            f"{_f(v['min'])}/{_f(v['median'])}/{_f(v['max'])}" for v in (spread["spread"][p][key] for p in parts)
        ]
        print(f"{key} min/median/max: " + "  ".join(f"{p} {c}" for p, c in zip(parts, cells, strict=True)))
    sys.stdout.flush()
    return 0


def _f(value: Any, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _recipe(args: argparse.Namespace) -> Any:
    import dataclasses

    from qbotd.perception.learning.fit import Recipe

    recipe = Recipe(seed=args.seed)
    if args.epochs is not None:
        recipe = dataclasses.replace(recipe, epochs=args.epochs)
    if args.synthetic is not None:
        recipe = dataclasses.replace(recipe, synthetic_frames=args.synthetic)
    return recipe


def _training_data(args: argparse.Namespace, recipe: Any) -> tuple[list[Any], list[Any]]:
    """(folders of --data, synthetic renders) with a progress bar over the images read."""
    from tqdm import tqdm

    from qbotd.perception.errors import FrameError
    from qbotd.perception.learning.fit import LABELS_FILE, load_folders

    for root in args.data:
        if not (root / LABELS_FILE).is_file():
            raise CliError(f"{root}: no {LABELS_FILE} (expected a data set like ../shared/data/robocup-msl)")
    with tqdm(desc="reading images", unit="img", disable=args.json) as bar:
        try:
            folders = load_folders(list(args.data), on_image=lambda: bar.update(1))
        except (FrameError, ValueError) as exc:
            raise CliError(str(exc)) from None
    return folders, synthetic_images(recipe.synthetic_frames, recipe.seed)


def synthetic_images(count: int, seed: int) -> list[Any]:
    """The fake world's rendered Kinect frames as labelled images (the ball's visible disc)."""
    import math

    from qbotd.core.camera import CameraIntrinsics
    from qbotd.perception.learning.samples import LabelledImage
    from qbotd.world import synthetic

    out = []
    for i, f in enumerate(synthetic.frames(CameraIntrinsics(), count, seed=seed + 1000)):
        boxes: tuple[tuple[float, float, float, float], ...] = ()
        if f.visible_area_px > 0:
            d = 2.0 * math.sqrt(f.visible_area_px / math.pi)
            boxes = ((f.visible_u_px, f.visible_v_px, d, d),)
        out.append(LabelledImage(f.rgb, boxes, "synthetic", f"synthetic/{i:04d}"))
    return out


def _train(args: argparse.Namespace) -> int:
    import time

    from tqdm import tqdm

    from qbotd.perception.learning.fit import fit
    from qbotd.perception.modelfile import load_model, save_model

    recipe = _recipe(args)
    started = time.monotonic()
    folders, synth = _training_data(args, recipe)
    images = [im for f in folders for im in f.images] + synth
    data = " + ".join(str(p) for p in args.data) + f" + {len(synth)} synthetic renders"
    with tqdm(total=recipe.epochs * (1 + recipe.hard_rounds), desc="training", unit="epoch", disable=args.json) as bar:
        def progress(stage: str, done: int, _total: int) -> None:
            if stage.startswith("epochs"):
                bar.n = done
                bar.set_postfix_str(stage.removeprefix("epochs ").strip("()"))
            else:
                bar.set_postfix_str(f"{stage}: {done}")

        try:
            model = fit(images, recipe, threads=args.threads, progress=progress, data=data)
        except RuntimeError as exc:
            raise CliError(str(exc)) from None
    sha = save_model(model, args.output)
    checked = load_model(args.output)
    summary = {
        "output": str(args.output),
        "sha256": sha,
        "bytes": args.output.stat().st_size,
        "images": len(images),
        "samples": checked.training.get("samples"),
        "positives": checked.training.get("positives"),
        "seconds": round(time.monotonic() - started, 1),
    }
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {args.output} ({summary['bytes']} bytes, sha256 {sha[:16]}…) from {len(images)} images in {summary['seconds']} s")
    return 0


def _crossval(args: argparse.Namespace) -> int:
    import json
    import time

    from qbotd.perception.learning.crossval import crossval

    _cfg, settings = _settings(args)
    recipe = _recipe(args)
    started = time.monotonic()
    folders, synth = _training_data(args, recipe)

    def progress(message: str) -> None:
        if not args.json:
            print(f"[{time.monotonic() - started:6.0f} s] {message}", file=sys.stderr, flush=True)

    try:
        result = crossval(folders, args.folds, recipe, settings, synthetic=synth, calibrate=args.calibrate_first, threads=args.threads, progress=progress)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    result["seconds"] = round(time.monotonic() - started, 1)
    if args.output is not None:
        from qbotd.core.jsonsafe import finite_json

        args.output.write_text(json.dumps(finite_json(result), indent=1) + "\n", encoding="utf-8")
    if args.json:
        print_json(result)
        return 0
    print(f"{'':<36} {'images':>6} {'ball':>5} {'det':>4} {'rate':>6} {'false':>5} {'f.rate':>6} {'err px':>7}")
    rows = [("pooled", result)] + [(name, r) for name, r in result["datasets"].items()] + list(result["folders"].items())
    for name, r in rows:
        for mode in ("calibrated", "uncalibrated"):
            m = r[mode]
            print(
                f"{(name + ' ' + mode[:5]):<36} {m['images']:>6} {m['with_target']:>5} {m['detected']:>4} {_f(m['detection_rate']):>6} "
                f"{m['false_detections']:>5} {_f(m['false_detection_rate']):>6} {_f(m['centroid_error_px_median'], 2):>7}"
            )
    print(f"{result['seconds']} s")
    return 0
