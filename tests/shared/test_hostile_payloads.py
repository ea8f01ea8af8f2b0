"""Decoders are total: every payload gives a message or one DecodeError (issue findings 2 and 4).

Deep nesting, exact types (``true`` is not 1, ``1.0`` is not the version),
names matched in full, JSON with leading blanks, and field limits that every
consumer can store.
"""

from __future__ import annotations

import json

import msgpack
import pytest

from hallnav.shared import keys
from hallnav.shared.messages import (
    TEXT_MAX,
    Command,
    DecodeError,
    Event,
    MissionReply,
    MissionRequest,
    Prediction,
    clip,
)

DEEP = [b"\x91" * 1000 + b"\xc0", b"\x91" * 100_000 + b"\xc0", b'{"a":' + b"[" * 1000,
        b'{"a":' + b"[" * 100_000 + b"]" * 100_000 + b"}", msgpack.packb({"v": 1, "x": [[[[[[[[[1]]]]]]]]]}),
        b'{"v": 1, "robot": "r1", "op": "goto", "dest": [[[[[[[[["x"]]]]]]]]]}']


@pytest.mark.parametrize("payload", DEEP, ids=range(len(DEEP)))
@pytest.mark.parametrize("cls", [MissionRequest, Command, Event])
def test_deep_nesting_is_one_decode_error(cls, payload):
    with pytest.raises(DecodeError) as err:
        cls.decode(payload)
    assert "\n" not in str(err.value) and len(str(err.value)) < 400


@pytest.mark.parametrize("v", [True, 1.0, "1", [1], None])
def test_the_version_must_be_exactly_the_integer(v):
    payload = msgpack.packb({"v": v, "robot": "r1", "kind": "stop"})
    with pytest.raises(DecodeError, match=r"Command\.v: unsupported schema version"):
        Command.decode(payload)
    assert Command.decode(msgpack.packb({"v": 1, "robot": "r1", "kind": "stop"})).kind == "stop"


@pytest.mark.parametrize("name", ["r1\n", "r1\r", " r1", "r1 ", "r1/x", "", "fleet", "r" * 64, "ä1"])
def test_robot_names_are_matched_in_full(name):
    with pytest.raises(ValueError, match="bad robot name"):
        keys.check_robot(name)
    with pytest.raises(DecodeError, match="robot"):
        Command.decode(msgpack.packb({"v": 1, "robot": name, "kind": "stop"}))


def test_json_with_leading_blanks_is_json():
    text = b'  \n\t{"v": 1, "robot": "r1", "op": "status"}'
    assert MissionRequest.decode(text).op == "status"


def test_every_free_text_field_has_the_one_limit_and_reasons_are_clipped():
    long = "x" * (TEXT_MAX + 2)
    with pytest.raises(DecodeError, match="detail"):
        Event(robot="r1", t_ns=1, kind="estop", detail=long)
    with pytest.raises(DecodeError, match="reason"):
        MissionReply(robot="r1", ok=False, code="refused", reason=long)
    detail = "x" * TEXT_MAX                     # the longest detail an edge may send ...
    reason = clip(f"emergency stop on the robot: {detail}")   # ... made into a reason, still fits
    assert len(reason) == TEXT_MAX
    assert MissionReply(robot="r1", ok=False, code="refused", reason=reason).reason == reason


def test_a_huge_or_garbage_payload_is_refused_without_echoing_it():
    with pytest.raises(DecodeError) as err:
        Command.decode(b"\x92" + b"\xa1x" * 70_000)
    assert len(str(err.value)) < 200
    with pytest.raises(DecodeError):
        MissionRequest.decode(json.dumps({"v": 1, "robot": "r1", "op": "goto", "dest": "x" * 10**5}).encode())


def test_a_number_past_float_range_is_a_decode_error_not_an_overflow():
    """Found by hallnav bench fuzz: math.isfinite of a 400-digit int raised OverflowError out of the edge."""
    payload = b'{"v": 1, "robot": "r1", "kind": "stop", "teleop_v": ' + b"1" * 400 + b"}"
    with pytest.raises(DecodeError, match="teleop_v"):
        Command.decode(payload)


@pytest.mark.parametrize("v", [True, 1.0, "1", None, 2])
def test_the_positional_prediction_checks_its_version_exactly_too(v):
    """The array form has its own path (no mapping is built for it): the same rule, the same error."""
    good = Prediction(robot="r1", seq=1, t_capture_ns=2, hallway=3, hallway_conf=0.5, hallway_filtered=None,
                      driveable=bytes(64), intersection=0.0, goal=(0.5, 0.5), infer_ms=1.0, model="m", map="h")
    wire = msgpack.unpackb(good.pack())
    assert Prediction.unpack(msgpack.packb(wire)) == good
    with pytest.raises(DecodeError, match=r"Prediction\.v: unsupported schema version"):
        Prediction.unpack(msgpack.packb([v, *wire[1:]]))


def test_a_missing_field_is_named_before_an_unknown_one_and_defaults_fill_the_rest():
    base = {"v": 1, "robot": "r1", "t_ns": 5, "kind": "estop"}
    assert Event.unpack(msgpack.packb(base)) == Event(robot="r1", t_ns=5, kind="estop")
    with pytest.raises(DecodeError) as err:
        Event.unpack(msgpack.packb({**{k: v for k, v in base.items() if k != "t_ns"}, "zz": 1, "aa": 2}))
    assert err.value.field == "t_ns" and "missing" in str(err.value)
    with pytest.raises(DecodeError) as err:
        Event.unpack(msgpack.packb({**base, "zz": 1, "aa": 2}))
    assert err.value.field == "aa" and "unknown field" in str(err.value)   # the first by name
