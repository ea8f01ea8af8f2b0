"""`hallnav train-wifi`: train and evaluate paper B's WiFi 1D-CNN (hallnav/training/wifi_cnn.py).

Usage:
    hallnav train-wifi --data data/wifi --test data/wifi-test --out models/wifi.pt --epochs 40

Nothing heavy is imported here; torch loads inside the handler.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

from hallnav.shared.errors import CommandError


def register(groups) -> None:
    """Add ``train-wifi`` to the root commands."""
    doc = ast.get_docstring(ast.parse(Path(__file__).with_name("wifi_cnn.py").read_text())) or ""
    p = groups["root"].add_parser("train-wifi", help="train paper B's WiFi 1D-CNN on RSSI windows (dataset wifi)",
                                  description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="training windows (hallnav dataset wifi --out DIR)")
    p.add_argument("--test", type=Path, help="held-out windows to evaluate on (another --seed)")
    p.add_argument("--out", type=Path, required=True, help="checkpoint to write (.pt); the edge's .npz goes beside it")
    p.add_argument("--epochs", type=int, default=40, help="epochs (default %(default)s)")
    p.add_argument("--batch", type=int, default=64, help="batch size (default %(default)s)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default %(default)s, paper B)")
    p.add_argument("--aps", help="access points to use, comma-separated (default: all in the data)")
    p.add_argument("--seed", type=int, default=0, help="initialisation and shuffling seed (default 0)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--json", type=Path, help="also write the history and test figures as JSON")
    p.set_defaults(func=cmd_train_wifi)


def cmd_train_wifi(args: argparse.Namespace) -> int:
    from hallnav.edge.wifi import WifiDataError, read_windows
    from hallnav.shared import atomic
    from hallnav.shared.modelfile import ModelError
    from hallnav.training import wifi_cnn as W

    if args.out.suffix != ".pt":
        raise CommandError(f"--out {args.out}: expected a .pt file name (the .npz is written beside it)", 2)
    aps = [a.strip() for a in args.aps.split(",") if a.strip()] if args.aps else None
    try:
        train = read_windows(args.data)
        test = read_windows(args.test) if args.test else None
        if test is not None and test.manifest.get("map_hash") != train.manifest.get("map_hash"):
            raise CommandError(f"{args.test}: windows of map {test.manifest.get('map')!r}, the training data's "
                               f"is {train.manifest.get('map')!r}", 2)
        net, info = W.train_wifi(train, args.epochs, aps, batch=args.batch, lr=args.lr, seed=args.seed,
                                 threads=args.threads)
        meta = W.model_meta(net, train, info)
        meta["train"] = {k: info[k] for k in ("best_epoch", "train_windows", "val_windows", "seconds")}
        meta["train"].update(data=str(args.data), seed=train.manifest.get("seed"), epochs=args.epochs)
        if test is not None:
            meta["test"] = W.evaluate(net, test, info["ap_ids"])
            meta["test"].update(data=str(args.test), seed=test.manifest.get("seed"))
        path = W.save_wifi_model(net, meta, args.out)
        meta = W.load_wifi_model(path)[1]
        npz = W.export_numpy(net, meta, args.out.with_suffix(".npz"))
        sample = W.select_aps(test or train, info["ap_ids"])[0][:512]
        diff = W.check_export(net, npz, sample)
    except (WifiDataError, ModelError, ValueError) as exc:
        raise CommandError(str(exc), 2) from None
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB) and {npz} ({npz.stat().st_size / 1024:.0f} KiB; "
          f"numpy vs torch within {diff:.1e} m), model {meta['model_hash']}, best epoch {info['best_epoch']}")
    if test is not None:
        t = meta["test"]
        print(f"held-out ({t['n']} windows): mean |error| x {t['mean_abs_x_m']:.2f} m, y {t['mean_abs_y_m']:.2f} m "
              f"= ({t['mean_abs_x_px']:.0f}, {t['mean_abs_y_px']:.0f}) px at {W.PAPER_CM_PER_PX} cm/px; "
              f"RMS {t['rms_m']:.2f} m, median {t['median_m']:.2f} m, p90 {t['p90_m']:.2f} m")
        print(f"paper B: ({W.PAPER_ERROR_PX[0]}, {W.PAPER_ERROR_PX[1]}) px = "
              f"({t['paper_b']['mean_abs_x_m']}, {t['paper_b']['mean_abs_y_m']}) m")
    if args.json:
        atomic.write_json(args.json, {"meta": meta, "history": info["history"]})
    return 0
