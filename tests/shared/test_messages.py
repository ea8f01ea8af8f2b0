"""Codecs: every message round-trips, Prediction stays small, garbage is rejected by name."""

from __future__ import annotations

import json
import random

import msgpack
import pytest

from hallnav.shared import messages as m
from hallnav.shared.messages import DecodeError


def samples() -> list[m.Message]:
    step = m.RouteStep(hallway=3, turn="left")
    return [
        m.Prediction(robot="r1", seq=123456, t_capture_ns=1_765_000_000_000_000_000, hallway=17, hallway_conf=0.875,
                     hallway_filtered=17, driveable=bytes(range(100, 164)), intersection=0.25, goal=(0.5, 0.375),
                     infer_ms=41.5, model="0123abcd", map="943500af"),
        m.Prediction(robot="robot-with-a-long-name", seq=2**62, t_capture_ns=2**63 - 1, hallway=63, hallway_conf=1.0,
                     hallway_filtered=None, driveable=b"\xff" * 64, intersection=1.0, goal=(1.0, 0.0),
                     infer_ms=99999.0, model="ffffffff", map="ffffffff"),
        m.EdgeStatus(robot="r2", t_ns=5, mode="turning", safety="slow", safety_reason="pedestrian 1.2 m ahead",
                     v_cmd=0.4, w_cmd=-0.5, mission="m-1", route_step=2, hallway=5, frame_hz=9.5, infer_ms=60.0,
                     e2e_ms=70.5, drops=3, map="943500af", model="0123abcd", odometry_m=12.5),
        m.Event(robot="r1", t_ns=10, kind="turn_done", detail="now in 17", mission="m-1", hallway=17, seq=4),
        m.Command(robot="r1", kind="route", id="c-1", mission="m-1",
                  steps=(step, m.RouteStep(hallway=21, turn="none", stop_at=0.5)), map="943500af", sender="offboard"),
        m.Command(robot="r1", kind="teleop", id="c-2", teleop_v=0.5, teleop_w=-0.25, deadman=True, t_ns=7),
        m.Ack(robot="r1", id="c-1", accepted=False, reason="e-stopped: send reset first", mode="estop"),
        m.MissionRequest(robot="r1", op="goto", dest="library", id="q1", sender="cli"),
        m.MissionReply(robot="r1", ok=True, code="ok", mission="m-1", state="dispatched", steps=(step,)),
        m.CmdVel(robot="r1", t_ns=1, seq=2, linear=0.8, angular=0.1),
    ]


@pytest.mark.parametrize("msg", samples(), ids=lambda s: type(s).__name__)
def test_round_trip_msgpack_and_json(msg):
    cls = type(msg)
    back = cls.unpack(msg.pack())
    if cls is m.Prediction:  # floats travel as float32: compare with tolerance
        assert back.replace(hallway_conf=msg.hallway_conf, goal=msg.goal, intersection=msg.intersection,
                            infer_ms=msg.infer_ms) == msg
        assert abs(back.hallway_conf - msg.hallway_conf) < 1e-6
    else:
        assert back == msg
    assert cls.from_json(msg.to_json()) == cls.from_dict(json.loads(msg.to_json()))
    assert cls.decode(msg.to_json().encode()) == cls.from_json(msg.to_json())


def test_prediction_fits_160_bytes():
    for msg in samples()[:2]:
        assert len(msg.pack()) <= 160, len(msg.pack())


def test_driveable_helpers():
    fr = [i / 63 for i in range(64)]
    enc = m.Prediction.encode_driveable(fr)
    assert len(enc) == 64 and enc[0] == 0 and enc[-1] == 255
    assert m.Prediction.encode_driveable([-1.0, 2.0] + [0.5] * 62)[:2] == b"\x00\xff"


@pytest.mark.parametrize("mutate,field_name", [
    (lambda d: d.update(hallway_conf=1.5), "hallway_conf"),
    (lambda d: d.update(hallway="12"), "hallway"),
    (lambda d: d.pop("seq"), "seq"),
    (lambda d: d.update(v=2), "v"),
    (lambda d: d.update(driveable=b"\x00" * 10), "driveable"),
    (lambda d: d.update(goal=[0.5]), "goal"),
    (lambda d: d.update(robot="r/1"), "robot"),
    (lambda d: d.update(extra=1), "extra"),
    (lambda d: d.update(intersection=float("nan")), "intersection"),
])
def test_decoder_names_the_bad_field(mutate, field_name):
    data = samples()[0].to_dict()
    mutate(data)
    if field_name != "extra":  # the wire form is positional: same values, no names
        names = ["v"] + [f for f in samples()[0].to_dict() if f != "v"]
        wire = [data.get(name) if name in data else None for name in names]
        if field_name == "seq":
            wire.pop(names.index("seq"))
        with pytest.raises(DecodeError) as err:
            m.Prediction.unpack(msgpack.packb(wire, use_bin_type=True))
        assert err.value.field in (field_name, "")  # a dropped item shifts the array: rejected as a whole
    with pytest.raises(DecodeError) as err:
        m.Prediction.from_dict(data)
    assert err.value.field == field_name
    assert field_name in str(err.value)


def test_nested_route_step_errors_name_the_item():
    data = samples()[4].to_dict()
    data["steps"][1]["turn"] = "sideways"
    with pytest.raises(DecodeError) as err:
        m.Command.from_dict(data)
    assert err.value.field == "steps" and "item 1" in str(err.value) and "turn" in str(err.value)


def _malformed_corpus(n: int, seed: int = 7) -> list[bytes]:
    """Truncations, bit flips, wrong types, wrong versions, huge and random payloads."""
    rng = random.Random(seed)
    good = [s.pack() for s in samples()] + [s.to_json().encode() for s in samples()]
    dicts = [s.to_dict() for s in samples()]
    weird = [None, True, -1, 2**63, -2**63, 1e308, "x" * 50, b"\x00" * 3, [], {}, [1, 2], {"a": 1}, float("inf")]
    out: list[bytes] = []
    while len(out) < n:
        kind = rng.randrange(7)
        base = rng.choice(good)
        if kind == 0 and len(base) > 1:
            out.append(base[: rng.randrange(1, len(base))])
        elif kind == 1:
            b = bytearray(base)
            for _ in range(rng.randint(1, 4)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            out.append(bytes(b))
        elif kind == 2:
            d = dict(rng.choice(dicts))
            key = rng.choice(list(d))
            d[key] = rng.choice(weird)
            out.append(msgpack.packb(d, use_bin_type=True))
        elif kind == 3:
            d = dict(rng.choice(dicts))
            d["v"] = rng.choice([0, 2, 99, "1", None])
            out.append(msgpack.packb(d, use_bin_type=True))
        elif kind == 4:
            out.append(b"\x00" * rng.choice([m.MAX_PAYLOAD + 1, 200_000]))
        elif kind == 5:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))))
        else:
            d = dict(rng.choice(dicts))
            d.pop(rng.choice(list(d)))
            out.append(msgpack.packb(d, use_bin_type=True) if rng.random() < 0.5
                       else json.dumps(d, default=list).encode())
    return out


def test_ten_thousand_malformed_payloads_raise_only_decode_error():
    corpus = _malformed_corpus(10_000)
    rejected = 0
    for payload in corpus:
        for cls in m.ALL_MESSAGES:
            try:
                cls.decode(payload)
            except DecodeError:
                rejected += 1
    # Some bit flips land on valid values; nearly everything must be rejected, and nothing else raised.
    assert rejected > 0.9 * len(corpus) * len(m.ALL_MESSAGES)


def test_constructing_a_bad_message_fails_before_sending():
    with pytest.raises(DecodeError, match="Event.kind"):
        m.Event(robot="r1", t_ns=0, kind="exploded")


def _reference(kind: str, value, lo=None, hi=None, length=None, choices=None):
    """What each check accepts, written out plainly (the checks take a fast path first: it must agree)."""
    import math

    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi
    if kind == "float":
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return False
        try:
            number = float(value)
        except OverflowError:   # an int past 1e308
            return False
        return math.isfinite(number) and lo <= number <= hi
    if kind == "str":
        return isinstance(value, str) and len(value) <= length and (choices is None or value in choices)
    return isinstance(value, (bytes, bytearray)) and len(value) == length


def _accepts(check, value) -> bool:
    try:
        check(value)
        return True
    except ValueError:
        return False


def test_the_checks_fast_paths_accept_exactly_what_the_long_way_does():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    values = st.one_of(st.booleans(), st.integers(-2**70, 2**70), st.integers(2**1023, 2**1030),
                       st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1.7e308, -1.7e308, 2**63]),
                       st.text(max_size=12), st.binary(max_size=6), st.none(),
                       st.lists(st.integers(0, 300), max_size=6))

    @settings(max_examples=400, deadline=None)
    @given(values, st.sampled_from([(0, 63), (-5, 5), (0, m.INT64_MAX)]),
           st.sampled_from([(0.0, 1.0), (-10.0, 10.0), (-float("inf"), float("inf")), (0.0, float("inf"))]))
    def agree(value, ints, floats):
        assert _accepts(m.Int(*ints), value) == _reference("int", value, *ints)
        assert _accepts(m.Float(*floats), value) == _reference("float", value, *floats)
        assert _accepts(m.Str(5), value) == _reference("str", value, length=5)
        assert _accepts(m.Str(16, ("ok", "stop")), value) == _reference("str", value, length=16, choices=("ok", "stop"))
        if not isinstance(value, list):   # a list of 0..255 is the JSON form of bytes: accepted on purpose
            assert _accepts(m.Bytes(3), value) == _reference("bytes", value, length=3)
        if _accepts(m.Float(*floats), value):
            assert type(m.Float(*floats)(value)) is float

    agree()


def test_a_robot_name_once_checked_is_still_checked_by_value():
    robot = m.Robot()
    assert robot("r1") == "r1" and robot("r1") == "r1"   # the second time from the names already checked
    for bad in ("fleet", "r 1", "", 7, None):
        with pytest.raises(ValueError):
            robot(bad)
