"""Commands of the training package: train, eval, export, dataset select, bench inference.

Usage:
    hallnav train --data data/train --config deploy/config/train-cpu.yaml --run runs/cpu --out models/default.pt --fp16
    hallnav eval --model models/default.pt --data data/test
    hallnav export --model models/default.pt --out /tmp/default.onnx
    hallnav dataset select --models m0.pt m1.pt m2.pt m3.pt --data data/pool --k 200 --out sel.json
    hallnav bench inference --threads 2

Nothing heavy is imported here; torch and friends load inside the handlers.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

from hallnav.shared import paths
from hallnav.shared.errors import CommandError

DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "default.pt"


@contextmanager
def _user_errors():
    """Turn the package's one-line errors into CommandError (exit code 1 or 2)."""
    from hallnav.shared.mapfile import MapError
    from hallnav.shared.modelfile import ModelError
    from hallnav.training.data import DatasetError

    errors: tuple[type[Exception], ...] = (ModelError, DatasetError, MapError)
    try:
        yield
    except errors as exc:
        raise CommandError(str(exc), 2) from None
    except ValueError as exc:
        from hallnav.training.config import TrainError

        if isinstance(exc, TrainError):
            raise CommandError(str(exc), 2) from None
        raise


def _train(args) -> int:
    with _user_errors():
        from hallnav.training.config import load_config
        from hallnav.training.train import train

        cfg = load_config(args.config)
        if args.seed is not None:
            import dataclasses

            cfg = dataclasses.replace(cfg, seed=args.seed)
        meta = train(args.data, cfg, args.run, out=args.out, resume=args.resume, map_path=args.map,
                     half=args.fp16)
    print(f"model {meta['model_hash']} written to {args.run}/model.pt" + (f" and {args.out}" if args.out else ""))
    return 0


def _eval(args) -> int:
    with _user_errors():
        from hallnav.training.evaluate import evaluate, format_report, record_in_model, write_json

        result = evaluate(args.model, args.data, backend=args.backend)
        print(format_report(result))
        if args.json:
            write_json(result, args.json)
        if args.record:
            if not str(args.model).endswith(".pt"):
                raise CommandError("--record needs a .pt model (the ONNX file is a derived copy)", 2)
            record_in_model(args.model, result)
            print(f"errors recorded in {args.model}")
    return 0


def _export(args) -> int:
    with _user_errors():
        from hallnav.training.checkpoint import read_checkpoint, torch_net
        from hallnav.training.export import export_onnx, quantize_int8

        ckpt = read_checkpoint(args.model)
        out = Path(args.out)
        if args.int8:
            from hallnav.training.bench import _calibration_frames

            if args.calib is None:
                raise CommandError("--int8 needs --calib DIR (a dataset to calibrate activations on)", 2)
            tmp = out.with_name(f".{out.stem}.fp32.onnx")
            export_onnx(torch_net(ckpt), ckpt["meta"], tmp)
            try:
                quantize_int8(tmp, out, _calibration_frames(args.calib, None, n=args.calib_frames))
            finally:
                tmp.unlink(missing_ok=True)
        else:
            export_onnx(torch_net(ckpt), ckpt["meta"], out)
        if not args.no_check:
            from hallnav.training.export_check import parity

            worst = parity(args.model, out)
            print(f"parity vs torch: max abs difference {json.dumps(worst)}")
    print(f"{out} written")
    return 0


def _select(args) -> int:
    with _user_errors():
        from hallnav.training.select import select, write_selection

        result = select(args.models, args.data, args.k, include_labelled=args.all)
        write_selection(result, args.out)
    top = result["selected"][:5]
    print(f"{len(result['selected'])} of {result['candidates']} frames selected → {args.out}; top: "
          + ", ".join(f"{s['image']} ({s['score']:.2f})" for s in top))
    return 0


def _import_labelme(args) -> int:
    with _user_errors():
        from hallnav.shared.mapfile import default_map_path
        from hallnav.training.labelme import LabelmeError, import_labelme

        try:
            out, n = import_labelme(args.inputs, args.out, args.map or default_map_path(), overwrite=args.overwrite)
        except LabelmeError as exc:
            raise CommandError(str(exc), 2) from None
    print(f"imported {n} frames into {out}")
    return 0


def _import_mcap(args) -> int:
    with _user_errors():
        from hallnav.shared.mcaplog import McapFileError
        from hallnav.training.mcap_import import import_mcap

        try:
            out, n = import_mcap(args.recording, args.out, robot=args.robot, partial=args.partial,
                                 overwrite=args.overwrite, high=args.intersection_high, low=args.intersection_low)
        except McapFileError as exc:
            raise CommandError(str(exc), 2) from None
    print(f"imported {n} frames into {out}")
    return 0


def _bench(args) -> int:
    with _user_errors():
        from hallnav.training.bench import format_bench, run_bench

        res = run_bench(args.model, args.threads, args.runs, args.int8, args.calib)
        print(format_bench(res))
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


def _bench_step(args) -> int:
    with _user_errors():
        from hallnav.training.bench import format_step_bench, step_bench

        try:
            res = step_bench(args.config, args.runs)
        except ValueError as exc:
            raise CommandError(str(exc), 2) from None
        print(format_step_bench(res))
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


def _at_least_one(args, *names: str) -> None:
    """Refuse a count option (epochs, threads, ...) given below 1, naming it."""
    for name in names:
        value = getattr(args, name)
        if value is not None and value < 1:
            raise CommandError(f"--{name} must be at least 1, got {value}", 2)


def _train_scene(args) -> int:
    _at_least_one(args, "epochs", "batch", "limit", "threads")
    with _user_errors():
        from hallnav.training.scene_cnn import train_command

        r = train_command(args.data, args.out, args.map, args.epochs, args.batch, args.lr, args.seed, args.limit,
                          args.threads)
    print(f"scene CNN: {r['frames']} held-out frames, block accuracy {r['accuracy']:.1%} (paper B: 94 %), "
          f"hallway {r['hallway_accuracy']:.1%}; error x {r['error_m'][0]:.2f} m, y {r['error_m'][1]:.2f} m "
          f"({r['error_px'][0]:.0f}, {r['error_px'][1]:.0f} px at 0.705 cm/px; paper B: 9.25, 3.65 px), "
          f"median {r['median_m']:.2f} m; written to {args.out}")
    return 0


def _train_block_head(args) -> int:
    _at_least_one(args, "epochs", "threads", "limit")
    with _user_errors():
        from hallnav.training.block_head import command

        r = command(args.data, args.model, args.epochs, args.threads, args.limit)
    print(f"block head on backbone A: {r['frames']} held-out frames, block accuracy {r['accuracy']:.1%} (paper B's "
          f"scene CNN: 94 % on its 35 blocks), hallway {r['hallway_accuracy']:.1%}, within one block "
          f"{r['within_one_block']:.1%}; error x {r['error_m'][0]:.2f} m, y {r['error_m'][1]:.2f} m "
          f"({r['error_px'][0]:.0f}, {r['error_px'][1]:.0f} px; paper B: 9.25, 3.65 px), median {r['median_m']:.2f} m; "
          f"the head {r['head_ms']:.2f} ms a frame on top of backbone A ({r['head_params']:,} parameters)")
    if args.json:
        from hallnav.shared import atomic

        atomic.write_json(args.json, r)
    return 0


def _train_guide(args) -> int:
    _at_least_one(args, "epochs", "width", "threads")
    with _user_errors():
        from hallnav.training.guide_train import format_figures, train_command

        r = train_command(args.model, args.data, args.test, args.out, args.epochs, args.width, args.threads,
                          args.seed)
    print("\n".join([f"guide heads on {r['frames']} held-out frames ({args.test}):", *format_figures(r),
                     f"trained in {r['train_s']:.0f} s (+ {r['maps_s']:.0f} s of backbone maps); "
                     f"model {r['model_hash']} written to {args.out}"]))
    return 0


def _train_pspnet(args) -> int:
    _at_least_one(args, "epochs", "width", "threads", "limit")
    with _user_errors():
        from hallnav.training.pspnet_small import compare_command, format_result

        r = compare_command(args.model, args.data, args.test, args.epochs, args.width, args.threads, args.seed,
                            args.limit, args.out)
    print("\n".join(format_result(r)))
    if args.json:
        from hallnav.shared import atomic

        atomic.write_json(args.json, r)
    return 0


def _dense_args(p, model_help: str, epochs: int, width: int, width_help: str) -> None:
    """The arguments of the commands that train on frames with dense labels, held out on others."""
    p.add_argument("--model", default="models/default.pt", help=model_help)
    p.add_argument("--data", required=True, help="training frames with dense labels "
                   "(hallnav dataset generate --dense-labels)")
    p.add_argument("--test", required=True, help="held-out frames with dense labels "
                   "(hallnav dataset generate-test --dense-labels)")
    p.add_argument("--epochs", type=int, default=epochs)
    p.add_argument("--width", type=int, default=width, help=width_help)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, help="torch and ONNX Runtime threads (default: all cores)")


def register(groups) -> None:
    import argparse

    raw = {"formatter_class": argparse.RawDescriptionHelpFormatter}
    p = groups["root"].add_parser("train", help="train the perception network (paper A §4.3)",
                                  description=_doc("train"), **raw)
    p.add_argument("--data", required=True, help="dataset folder (manifest.json + labels.jsonl)")
    p.add_argument("--config", help="training config YAML (e.g. deploy/config/train-cpu.yaml)")
    p.add_argument("--run", required=True, help="run folder: checkpoints, cache, history, curve.png")
    p.add_argument("--out", help="also write the final model here (e.g. models/default.pt)")
    p.add_argument("--fp16", action="store_true", help="store --out weights in fp16 (half the size)")
    p.add_argument("--map", help="map file; checked against the dataset's map hash")
    p.add_argument("--seed", type=int, help="override the config's seed (active learning: 4 seeds)")
    p.add_argument("--resume", action="store_true", help="continue the run in --run after an interruption")
    p.set_defaults(func=_train)

    p = groups["root"].add_parser("train-scene", help="train paper B's scene CNN (positioning by block)",
                                  description=_doc("scene_cnn"), **raw)
    p.add_argument("--data", required=True, help="dataset whose frames carry block labels (hallnav dataset generate)")
    p.add_argument("--out", required=True, help="the model to write (.pt; its .onnx for the edge beside it)")
    p.add_argument("--map", help="map file (default: the shipped map); must be the dataset's")
    p.add_argument("--epochs", type=int, default=30, help="passes over the training frames (paper B: 100)")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (paper B: 0.001)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int, help="use only the first N frames (a quick look)")
    p.add_argument("--threads", type=int, help="torch threads (default: all cores)")
    p.set_defaults(func=_train_scene)

    p = groups["root"].add_parser("train-block-head", help="train a block head on backbone A (positioning by "
                                  "block, beside paper B's scene CNN)", description=_doc("block_head"), **raw)
    p.add_argument("--data", required=True, help="dataset whose frames carry block labels")
    p.add_argument("--model", default="models/default.pt", help="the network whose backbone A it reads")
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--limit", type=int, help="use only the first N frames (a quick look)")
    p.add_argument("--threads", type=int, help="torch and ONNX Runtime threads (default: all cores)")
    p.add_argument("--json", help="write the figures here")
    p.set_defaults(func=_train_block_head)

    p = groups["root"].add_parser("train-guide", help="train paper B's guide heads (walkable segmentation, "
                                  "detection) on backbone B", description=_doc("guide_train"), **raw)
    _dense_args(p, "the network to give the heads (default: models/default.pt); its backbones and paper-A heads "
                "stay as they are", epochs=8, width=48, width_help="channels of the heads' stride-8 layers")
    p.add_argument("--out", required=True, help="the model to write (.pt), e.g. models/default.pt")
    p.set_defaults(func=_train_guide)

    p = groups["root"].add_parser("train-pspnet", help="train paper B's PSPNet as a separate small network and "
                                  "compare it with the walkable head", description=_doc("pspnet_small"), **raw)
    _dense_args(p, "the network whose walkable head it is compared with (default: models/default.pt)", epochs=6,
                width=16, width_help="channels of the stride-4 stage (twice that at 1/8)")
    p.add_argument("--limit", type=int, help="train on the first N frames only")
    p.add_argument("--out", help="also write the trained network here (.pt)")
    p.add_argument("--json", help="write the figures here")
    p.set_defaults(func=_train_pspnet)

    p = groups["root"].add_parser("eval", help="test errors of a model on a dataset (paper A Table 1)",
                                  description=_doc("evaluate"), **raw)
    p.add_argument("--model", default=str(DEFAULT_MODEL), help="model file (.pt or .onnx)")
    p.add_argument("--data", required=True, help="test dataset folder")
    p.add_argument("--backend", default="auto", choices=("auto", "onnxruntime", "torch"))
    p.add_argument("--json", help="also write the full result as JSON")
    p.add_argument("--record", action="store_true", help="store the errors in the .pt model's metadata")
    p.set_defaults(func=_eval)

    p = groups["root"].add_parser("export", help="export a model to ONNX (fp32 or INT8) with a parity check",
                                  description=_doc("export"), **raw)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--int8", action="store_true", help="static INT8 quantisation (needs --calib)")
    p.add_argument("--calib", help="dataset whose frames calibrate INT8 activations")
    p.add_argument("--calib-frames", type=int, default=64)
    p.add_argument("--no-check", action="store_true", help="skip the torch-vs-ONNX parity check")
    p.set_defaults(func=_export)

    p = groups["dataset"].add_parser("select", help="active learning: frames where 4 models disagree",
                                     description=_doc("select"), **raw)
    p.add_argument("--models", nargs="+", required=True, help="models trained from different seeds")
    p.add_argument("--data", required=True, help="pool dataset (frames to choose from)")
    p.add_argument("--k", type=int, required=True, help="how many frames to pick")
    p.add_argument("--out", required=True, help="JSON file with the selected frames and their scores")
    p.add_argument("--all", action="store_true", help="rank labelled frames too")
    p.set_defaults(func=_select)

    p = groups["dataset"].add_parser(
        "import-labelme", help="convert LabelMe annotations of real images into a dataset",
        **raw,
        description=(
            "Convert LabelMe JSON files: a polygon labelled 'driveable' (or 'free') becomes the 64\n"
            "column boundaries, a point labelled 'goal' the goal; the hallway from flags or a label\n"
            "'hallway:ID', the intersection from the flag 'intersection' (or 'no_intersection').\n"
            "Shapes labelled 'not_driveable', 'exclude' or 'obstacle' are cut out of the polygons;\n"
            "each 10-px slice takes the lowest of its columns.\n"
            "Images are resized to 640x360. See hallnav/training/labelme.py for the exact rules.\n\n"
            "example:\n  hallnav dataset import-labelme --map deploy/maps/default.yaml --out data/real labelme/"))
    p.add_argument("--map", type=Path, default=None, help="map file the hallway IDs refer to (default map)")
    p.add_argument("--out", type=Path, required=True, help="dataset folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.add_argument("inputs", nargs="+", type=Path, metavar="FILE_OR_FOLDER", help="LabelMe .json files or folders")
    p.set_defaults(func=_import_labelme)

    p = groups["dataset"].add_parser("import-mcap", help="turn an MCAP recording (edge --record-mcap) into a dataset",
                                     description=_doc("mcap_import"), **raw)
    p.add_argument("recording", type=Path, metavar="REC.mcap", help="the recording")
    p.add_argument("-o", "--out", type=Path, required=True, help="dataset folder to create")
    p.add_argument("--robot", help="only this robot's frames (default: all in the file)")
    p.add_argument("--partial", action="store_true",
                   help="import a file whose writer did not finish (FILE.part) up to its last complete chunk")
    p.add_argument("--intersection-high", type=float, default=0.8, metavar="P",
                   help="label an intersection 1 at or above this probability (default %(default)s)")
    p.add_argument("--intersection-low", type=float, default=0.2, metavar="P",
                   help="and 0 at or below this one; unlabelled between (default %(default)s)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.set_defaults(func=_import_mcap)



    p = groups["bench"].add_parser("inference", help="ms per frame: torch eager vs fast runtime, FLOPs, matmul",
                                   description=_doc("bench"), **raw)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--threads", type=int, help="threads for both runtimes (default: all cores)")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--int8", action="store_true", help="also time a static-INT8 ONNX model")
    p.add_argument("--calib", help="dataset to calibrate INT8 on (default: one random frame)")
    p.add_argument("--json", help="also write the figures as JSON")
    p.set_defaults(func=_bench)

    p = groups["bench"].add_parser(
        "train-step", help="s per phase-2 training step, fp32 vs bf16, and what autocast: auto picks",
        description="Seconds per phase-2 step of each backbone's tail (the config's batch, tails and frozen\n"
                    "depthwise kernels; random frames, no dataset), fp32 and bf16 autocast timed in turn,\n"
                    "and what the config's autocast setting chooses on this CPU.",
        epilog="example:\n  hallnav bench train-step --config deploy/config/train-cpu-fast.yaml --runs 5\n"
               "  ONEDNN_MAX_CPU_ISA=AVX512_CORE hallnav bench train-step   # as on a CPU without bf16 units", **raw)
    p.add_argument("--config", default=str(paths.shipped("deploy/config/train-cpu-fast.yaml")),
                   help="training config (default: the shipped train-cpu-fast.yaml)")
    p.add_argument("--runs", type=int, default=5, help="steps timed per case (default: %(default)s)")
    p.add_argument("--json", help="also write the figures as JSON")
    p.set_defaults(func=_bench_step)

    from hallnav.training import wifi_cli

    wifi_cli.register(groups)  # hallnav train-wifi: paper B's WiFi 1D-CNN (training/wifi_cnn.py)


def _doc(module: str) -> str:
    """A command module's docstring, read without importing it (so --help stays instant)."""
    import ast

    path = Path(__file__).with_name(f"{module}.py")
    return ast.get_docstring(ast.parse(path.read_text())) or ""
