"""`hallnav dataset generate | generate-test | check | show | wifi`: make, validate and look at datasets.

Usage:
    hallnav dataset generate --map deploy/maps/default.yaml --n 6000 --seed 1 --out data/sim --workers 2
    hallnav dataset generate --n 600 --seed 1 --out data/sim-dense --dense-labels   # + class map, depth, boxes
    hallnav dataset check data/sim
    hallnav dataset show data/sim --index 12 -o frame12.png
    hallnav dataset show data/sim --index 12 --birdseye -o frame12.png
    hallnav dataset show data/sim-dense --index 12 --model models/default.onnx -o frame12.png   # + model's steps
    hallnav dataset generate-test --n 600 --seed 9001 --out data/test     # new poses, same building
    hallnav dataset wifi --n 20000 --seed 1 --out data/wifi                # RSSI windows (sim/wifi.py)

The format (DIR/images/*.jpg, DIR/labels.jsonl, DIR/manifest.json) is described
in hallnav/shared/dataset.py and docs/your-building.md; the optional dense labels
(DIR/dense/*.png and each record's "dense" field) in hallnav/shared/dataset_dense.py. Every command exits non-zero with
one line naming the bad file, record or field.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hallnav.shared.errors import CommandError


def register(groups: dict) -> None:
    """Add generate, generate-test, check, show and wifi to ``hallnav dataset``."""
    from hallnav.sim import heldout, wifi

    sub = groups["dataset"]
    fmt = argparse.RawDescriptionHelpFormatter

    p = sub.add_parser(
        "generate", help="render a labelled dataset in the simulator (paper A's collection)",
        formatter_class=fmt,
        description=(
            "Render N labelled frames: poses along every directed hallway (uniform arclength,\n"
            "lateral offset within the walkway, heading within +-30 degrees of the axis), a share\n"
            "near the intersection markers, with and without pedestrians, random lighting.\n"
            "Hallways are balanced; the same --seed gives the same bytes whatever --workers.\n"
            "One worker already uses every core through OpenCV; more workers pay off on big machines.\n\n"
            "example:\n  hallnav dataset generate --map deploy/maps/default.yaml --n 6000 --seed 1 --out data/sim"))
    p.add_argument("--map", type=Path, default=None, help="map file (default: deploy/maps/default.yaml)")
    p.add_argument("--n", type=int, required=True, help="number of frames")
    p.add_argument("--seed", type=int, default=0, help="random seed of world and poses (default 0)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder to create (written as OUT.partial first)")
    p.add_argument("--pedestrians-share", type=float, default=0.5, metavar="F",
                   help="share of frames with pedestrians/furniture, 0..1 (default 0.5)")
    p.add_argument("--approach-share", type=float, default=0.35, metavar="F",
                   help="share of frames near an intersection marker, 0..1 (default 0.35)")
    p.add_argument("--workers", type=int, default=1, metavar="K", help="render processes (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.add_argument("--dense-labels", action="store_true",
                   help="also write paper B's labels: per-pixel class map (640x360 PNG), depth (320x180 PNG, "
                        "mm) and object boxes with class and distance (hallnav/shared/dataset_dense.py)")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser(
        "check", help="validate a dataset and summarise its labels", formatter_class=fmt,
        description=("Validate every record, the manifest tallies and (unless --no-images) every image;\n"
                     "print label counts, intersection classes and a per-hallway table. Exits 1 with\n"
                     "one line naming the bad record or field.\n\nexample:\n  hallnav dataset check data/sim"))
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--no-images", action="store_true", help="skip decoding the images (only check they exist)")
    p.add_argument("--map", type=Path, default=None,
                   help="also require the dataset to match this map (hash and hallway IDs)")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser(
        "show", help="draw one frame with its labels (paper A Fig. 3/5)", formatter_class=fmt,
        description=("Draw frame K with its labels: driveable boundary (yellow), goal (magenta dot),\n"
                     "hallway ID and intersection flag (magenta text); --birdseye adds the boundary\n"
                     "projected onto the floor in the robot frame. A frame with dense labels also gets\n"
                     "its walkable mask (green tint; --classes: every class in its colour), its\n"
                     "object boxes with class and distance, and the guide's three step distances\n"
                     "(ahead, left, right; white) from its walkable mask and depth; --model adds the\n"
                     "model's (cyan: its driveable boundary through the edge's scan), as does\n"
                     "--prediction from the recorded boundary.\n\n"
                     "example:\n  hallnav dataset show data/sim --index 12 --birdseye -o frame12.png"))
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--index", type=int, default=0, metavar="K", help="frame index (default 0)")
    p.add_argument("--birdseye", action="store_true", help="add a bird's-eye panel of the projected boundary")
    p.add_argument("--prediction", action="store_true",
                   help="draw the frame's recorded prediction (edge --record) instead of its labels")
    p.add_argument("--classes", action="store_true",
                   help="tint every class of the class map, not only the walkable floor")
    p.add_argument("--model", type=Path, default=None,
                   help="an exported .onnx model: draw its step distances beside the ground truth's")
    p.add_argument("-o", "--output", type=Path, required=True, help="image to write (.png or .jpg)")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("generate-test", help="held-out sim frames: new poses, same building",
                       description=heldout.__doc__, formatter_class=fmt)
    p.add_argument("--map", type=Path, default=None, help="map file (default: the shipped default map)")
    p.add_argument("--n", type=int, required=True, help="number of frames")
    p.add_argument("--seed", type=int, required=True, help="seed of poses, crowds and lighting")
    p.add_argument("--world-seed", type=int, default=0, help="seed of the building's appearance (default 0)")
    p.add_argument("--out", required=True, help="dataset folder to create")
    p.add_argument("--workers", type=int, default=1, help="render processes (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.add_argument("--dense-labels", action="store_true",
                   help="also write the class map, depth and object boxes (as generate --dense-labels)")
    p.set_defaults(func=cmd_generate_test)

    wifi.register(groups)  # hallnav dataset wifi: RSSI windows (hallnav/sim/wifi.py)


def _map_path(path: Path | None) -> Path:
    from hallnav.shared.mapfile import MapError, default_map_path, load_map

    try:
        path = path if path is not None else default_map_path()
        load_map(path)
    except MapError as exc:
        raise CommandError(str(exc)) from None
    return path


def cmd_generate(args: argparse.Namespace) -> int:
    from hallnav.shared.dataset import DatasetError

    if args.n < 1:
        raise CommandError(f"--n must be >= 1, got {args.n}", 2)
    if not 0.0 <= args.pedestrians_share <= 1.0:
        raise CommandError(f"--pedestrians-share must be in 0..1, got {args.pedestrians_share}", 2)
    if not 0.0 <= args.approach_share <= 1.0:
        raise CommandError(f"--approach-share must be in 0..1, got {args.approach_share}", 2)
    if args.workers < 1:
        raise CommandError(f"--workers must be >= 1, got {args.workers}", 2)
    if args.out.exists() and not args.overwrite:
        raise CommandError(f"{args.out}: already exists (remove it or pass --overwrite)")
    map_path = _map_path(args.map)
    from hallnav.sim.collect import generate
    from hallnav.sim.world import WorldError

    try:
        out, rate = generate(map_path, args.out, args.n, args.seed, args.pedestrians_share,
                             args.approach_share, args.workers, args.overwrite, dense=args.dense_labels)
    except (DatasetError, WorldError) as exc:
        raise CommandError(str(exc)) from None
    print(f"wrote {args.n} frames to {out} ({rate:.1f} frames/s with {args.workers} worker(s))")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from hallnav.shared.dataset import DatasetError
    from hallnav.shared.dataset_check import check_dataset, format_summary

    map_ = None
    if args.map is not None:
        from hallnav.shared.mapfile import load_map

        map_ = load_map(_map_path(args.map))
    try:
        summary = check_dataset(args.dir, images=not args.no_images, map_=map_)
    except DatasetError as exc:
        raise CommandError(f"invalid dataset: {exc}") from None
    print(format_summary(summary))
    print(f"ok: {args.dir} is a valid dataset")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from hallnav.shared.atomic import write_image
    from hallnav.shared.dataset import DatasetError
    from hallnav.shared.dataset_reader import read_dataset
    from hallnav.sim.figures import draw_record

    if args.output.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise CommandError(f"-o {args.output}: expected a .png or .jpg file name", 2)
    try:
        ds = read_dataset(args.dir)
        if not 0 <= args.index < len(ds):
            raise CommandError(f"--index {args.index} out of range: {args.dir} has frames 0..{len(ds) - 1}", 2)
        rgb, record = ds.load_image(args.index), ds.records[args.index]
        classes = ds.load_classes(args.index, frame_size=True)
        truth, predicted = _show_steps(args, ds, rgb, record, classes)
        img = draw_record(rgb, record, ds.camera, birdseye=args.birdseye, prediction=args.prediction,
                          classes=classes, objects=ds.objects(args.index), all_classes=args.classes,
                          steps=truth, predicted_steps=predicted)
    except (DatasetError, ValueError) as exc:
        raise CommandError(f"{args.dir}: {exc}" if not isinstance(exc, DatasetError) else str(exc)) from None
    import cv2

    write_image(args.output, cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.output}")
    return 0


def _show_steps(args: argparse.Namespace, ds, rgb, record: dict, classes) -> tuple:
    """(ground-truth Steps, predicted Steps) of the frame ``show`` draws; None where it has no class map and
    depth, or nothing predicts."""
    from hallnav.edge.guide.truth import boundary_steps, label_steps
    from hallnav.shared.dataset_dense import walkable_mask
    from hallnav.sim.figures import prediction_fields

    depth = ds.load_depth(args.index, frame_size=True)
    if classes is None or depth is None:
        if args.model is not None:
            raise CommandError(f"--model: frame {args.index} of {args.dir} has no class map and depth to compare "
                               f"its steps with (generate it with --dense-labels)", 2)
        return None, None
    truth = label_steps(walkable_mask(classes), depth, ds.camera, ds.objects(args.index))
    drive = None
    if args.model is not None:
        from hallnav.edge.inference import ModelError, PerceptionModel

        if args.model.suffix != ".onnx":
            raise CommandError(f"--model {args.model}: expected an exported .onnx model (hallnav export)", 2)
        try:
            model = PerceptionModel.load(str(args.model), expect_map_hash=ds.manifest.get("map_hash"))
            drive = model.infer(rgb).driveable
        except (ModelError, OSError) as exc:
            raise CommandError(f"--model {args.model}: {exc}") from None
    elif args.prediction and isinstance(record.get("prediction"), dict):
        drive = prediction_fields(record["prediction"])[0]
    return truth, (boundary_steps(drive, ds.camera) if drive is not None else None)


def cmd_generate_test(args: argparse.Namespace) -> int:
    from hallnav.shared.dataset import DatasetError
    from hallnav.sim.heldout import generate_heldout

    try:
        out, fps = generate_heldout(_map_path(args.map), args.out, args.n, args.seed, args.world_seed,
                                    args.workers, args.overwrite, dense=args.dense_labels)
    except (DatasetError, ValueError) as exc:
        raise CommandError(str(exc), 2) from None
    print(f"wrote {args.n} frames to {out} (world seed {args.world_seed}, pose seed {args.seed}, "
          f"{fps:.1f} frames/s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run these commands without the ``hallnav`` dispatcher (``python -m hallnav.sim.dataset_cli``)."""
    parser = argparse.ArgumentParser(prog="hallnav dataset", description="Labelled datasets in hallnav's format.")
    register({"dataset": parser.add_subparsers(dest="dataset", metavar="ACTION", required=True)})
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"hallnav dataset: {exc}", file=sys.stderr)
        return exc.code


if __name__ == "__main__":
    sys.exit(main())
