"""``hallnav bench fuzz``: its payload generator, and the deployment under the CI-size run.

The generator tests are pure (no network). The run starts router, offboard and
edge as processes and sends 100,000 payloads (about a minute on 2 busy cores);
``hallnav bench fuzz --payloads 1000000`` is the full run.
"""

from __future__ import annotations

import json
import subprocess
from collections import Counter

import pytest

from hallnav.deploy.fuzz_payloads import DECODER, FAKE_ROBOTS, MAX_SIZE, ROBOT, Fuzzer, classify
from hallnav.deploy.procs import hallnav_argv
from hallnav.shared import keys
from hallnav.shared import messages as M

N_CASES = 1500   # per stream, from its start (the warm-up sweep) and from past the sweep (the mix)


@pytest.fixture(scope="module")
def cases():
    return [c for stream in ("put", "get") for start in (0, 7000) for c in Fuzzer(11, stream).cases(N_CASES, start)]


def test_same_seed_same_payloads_other_seed_others():
    a = [(c.kind, c.key, c.payload) for c in Fuzzer(5, "put").cases(300)]
    assert a == [(c.kind, c.key, c.payload) for c in Fuzzer(5, "put").cases(300)]
    assert Fuzzer(5, "get").case_at(1234) == Fuzzer(5, "get").case_at(1234)   # any case regenerates alone
    b = [(c.kind, c.key, c.payload) for c in Fuzzer(6, "put").cases(300)]
    assert sum(x != y for x, y in zip(a, b)) > 250


def _rejected(kind: str, key: str, payload: bytes) -> bool:
    """The receiver's own rule, written out again: a bad key, a decoder error, or another robot's message."""
    try:
        robot = keys.robot_of(key)
    except ValueError:
        return True
    try:
        message = DECODER[kind](payload)
    except Exception:   # DecodeError; anything else is a decoder bug, which the run reports
        return True
    return message.robot != robot


def test_invalid_payloads_are_rejected_by_the_real_decoders(cases):
    invalid = [c for c in cases if c.verdict == "invalid"]
    assert len(invalid) > 0.85 * len([c for c in cases if c.verdict != "ignored"])
    for c in invalid:
        assert _rejected(c.kind, c.key, c.payload), c.describe()
        assert classify(c.kind, c.key, c.payload) == (c.verdict, c.why)


def test_nothing_valid_moves_a_robot_or_speaks_for_r1(cases):
    for c in cases:
        if c.verdict != "valid":
            continue
        assert c.kind not in ("cmd", "cmd_put"), c.describe()          # no valid command, ever
        message = DECODER[c.kind](c.payload)
        if c.kind == "request":
            assert message.op == "status", c.describe()
        elif c.kind == "events":                                        # asking for events moves nothing
            assert c.role == "offboard" and message.robot == c.key_robot == ROBOT, c.describe()
        else:
            assert c.key_robot != ROBOT and message.robot == c.key_robot, c.describe()   # a fake robot


def test_it_covers_every_key_and_the_hostile_forms(cases):
    kinds = Counter(c.kind for c in cases)
    assert set(kinds) == {"prediction", "status", "event", "cmd_put", "acl", "request", "cmd", "events",
                          "telemetry", "map"}
    whys = Counter(c.why for c in cases if c.verdict == "invalid")
    assert whys["decode"] > 1000 and whys["key"] > 20 and whys["robot"] > 0
    payloads = [c.payload for c in cases]
    assert max(map(len, payloads)) == MAX_SIZE
    assert any(p.startswith(b"\x91" * 1000) for p in payloads)                        # deep msgpack
    assert any(p.startswith(b'{"a":[[[[') or p.startswith(b"[[[[[[[[") for p in payloads)   # deep JSON
    key_robots = {c.key.split("/")[1] for c in cases}
    assert {"r1\n", "fleet", "*"} & key_robots and any(len(r) > 63 for r in key_robots)
    assert len({r for r in key_robots if r in FAKE_ROBOTS}) > 300
    strategies = Counter(c.strategy for c in cases)
    for strategy in ("random", "fields", "bytes", "nonfinite", "deep", "toplevel", "json", "biggest", "valid"):
        assert strategies[strategy] > 0, strategy


def test_wrong_versions_include_true_and_one_point_zero():
    seen = set()
    for c in Fuzzer(3, "get").cases(3000):
        if c.kind == "request" and c.payload[:1] == b"{":
            try:
                data = json.loads(c.payload)
            except (ValueError, RecursionError):
                continue
            if isinstance(data, dict) and "v" in data:
                seen.add(repr(data["v"]))
    assert {"True", "1.0"} <= seen
    with pytest.raises(M.DecodeError):
        M.MissionRequest.decode(b'{"v": true, "robot": "r1", "op": "status"}')


@pytest.mark.timeout(660)
def test_bench_fuzz_ci_size_passes_every_check(tmp_path):
    out = tmp_path / "fuzz.json"
    # Memory: the bench's own bound is 10 MB a process after warm-up. On a loaded CI machine the allocator's
    # high-water marks alone have moved the offboard by up to 7.4 MB in a 100k run, so CI holds 20 MB here
    # (a leak of even 200 bytes a payload is 20 MB); the 1M run in docs/benchmarks.md is held to 10 MB.
    # Time: what is checked is that nothing breaks, not the rate; at load 6 on 2 cores the sender managed
    # 248 payloads/s, so 100,000 get 540 s (a quiet machine needs about a third of that).
    proc = subprocess.run(hallnav_argv("bench", "fuzz", "--payloads", "100000", "--max-seconds", "540",
                                       "--max-growth-mb", "20",
                                       "--json", str(out), "--logs", str(tmp_path / "fuzz")),
                          capture_output=True, text=True, timeout=630)
    assert out.is_file(), (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    report = json.loads(out.read_text())
    failed = [f"{c['name']}: {c['detail']}" for c in report["checks"] if not c["ok"]]
    assert proc.returncode == 0 and report["passed"] and not failed, "\n".join(failed) + "\n" + proc.stdout[-3000:]
    names = " | ".join(c["name"] for c in report["checks"])
    for must in ("payloads sent", "no crash", "every get answered", "invalid request or command answered ok",
                 "bad r1 prediction", "bad r1 status", "bad r1 event", "bad r1 request", "bad command",
                 "hostile robots' keys", "robot limit", "memory", "telemetry still flowing", "arrives",
                 "nothing left running"):
        assert must in names, must
    figures = report["figures"]
    assert sum(figures["sent_by_kind"].values()) == 100_000
    assert all(figures["sent_by_kind"].get(k, 0) > 1000 for k in ("prediction", "status", "event", "cmd_put",
                                                                  "acl", "request", "cmd", "telemetry", "map"))
    assert figures["goto_s"] is not None
