"""`hallnav bench dashboard`, short: it runs and reports sane numbers (the targets are for the full run)."""

from __future__ import annotations

import argparse
import re

import pytest

pytest.importorskip("websockets")


@pytest.mark.timeout(120)
def test_bench_reports_cpu_and_latency(capsys):
    from hallnav.dashboard import bench

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    assert bench.run(parser.parse_args(["--robots", "4", "--browsers", "2", "--seconds", "2"])) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[1].startswith("cpu: ")                        # the machine, as every bench prints
    cores = float(re.search(r"server CPU\s+([\d.]+) cores", out).group(1))
    assert 0.0 < cores < 2.0, out
    p50, p95, worst = map(float, re.search(r"p50 (\d+) ms, p95 (\d+) ms, max (\d+) ms", out).groups())
    assert 0 < p50 <= p95 <= worst < 5000, out
    frames = float(re.search(r"per browser\s+([\d.]+) frames/s", out).group(1))
    assert 2.0 < frames <= 11.0, out                                       # deltas at about 10 Hz
    published = int(re.search(r"telemetry published\s+(\d+) values", out).group(1))
    assert published > 4 * 4 * 2, out                                      # 4 robots x 4 keys x 2 Hz x 2 s, roughly


def test_bench_refuses_bad_options():
    from hallnav.dashboard import bench
    from hallnav.shared.errors import CommandError

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    with pytest.raises(CommandError, match="--robots and --browsers must be >= 1"):
        bench.run(parser.parse_args(["--robots", "0"]))
