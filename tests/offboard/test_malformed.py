"""10,000+ malformed payloads at the mission service: it counts each and keeps working."""

from __future__ import annotations

import random

import msgpack

from hallnav.shared import keys
from hallnav.shared.messages import DecodeError, EdgeStatus, Event, MissionRequest, Prediction
from hallnav.shared.session import declare_publisher

from offboard_peer import request, telemetry, wait_alive, wait_until


def valid_payloads(robot, map_hash):
    p = Prediction(robot=robot, seq=1, t_capture_ns=1, hallway=1, hallway_conf=0.9, hallway_filtered=1,
                   driveable=bytes(64), intersection=0.1, goal=(0.5, 0.5), infer_ms=1.0, model="m", map=map_hash)
    s = EdgeStatus(robot=robot, t_ns=1, mode="idle", safety="ok", safety_reason="", v_cmd=0.0, w_cmd=0.0,
                   mission=None, route_step=None, hallway=1, frame_hz=20.0, infer_ms=1.0, e2e_ms=2.0, drops=0,
                   map=map_hash, model="m")
    e = Event(robot=robot, t_ns=1, kind="fault", detail="x")
    return {"prediction": (Prediction, p), "status": (EdgeStatus, s), "event": (Event, e)}


WRONG = [None, True, -1, 2**64 - 1, 1.5e300, float("nan"), "x" * 300, b"\x00" * 70, [], {}, [1, 2, 3], {"a": 1}]


def corrupt(rng, cls, message):
    """One invalid payload for ``cls``, built from a valid ``message``."""
    packed = message.pack()
    what = rng.randrange(7)
    if what == 0:  # truncated
        return packed[: rng.randrange(len(packed))]
    if what == 1:  # random bytes
        return rng.randbytes(rng.randrange(1, 300))
    if what == 2:  # wrong version
        if cls.PACK_AS_ARRAY:
            values = msgpack.unpackb(packed)
            values[0] = rng.choice([0, 2, 99, "1", None])
            return msgpack.packb(values)
        d = message.to_dict()
        d["v"] = rng.choice([0, 2, 99, "1", None])
        return msgpack.packb(d)
    if what == 3:  # a field of the wrong type or out of range
        if cls.PACK_AS_ARRAY:
            values = msgpack.unpackb(packed)
            values[rng.randrange(1, len(values))] = rng.choice(WRONG)
            return msgpack.packb(values)
        d = message.to_dict()
        d[rng.choice(sorted(k for k in d if k != "v"))] = rng.choice(WRONG)
        return msgpack.packb(d)
    if what == 4:  # huge
        return rng.randbytes(1) + b"\x00" * rng.choice([70_000, 200_000])
    if what == 5:  # missing or unknown fields, wrong container
        d = message.to_dict()
        if rng.random() < 0.5:
            d.pop(rng.choice(sorted(k for k in d if k not in ("v", "detail"))), None)
        else:
            d["surprise"] = 1
        return msgpack.packb(d if not cls.PACK_AS_ARRAY else list(d.values())[:-1])
    # deep nesting and other msgpack oddities
    return rng.choice([b"\x91" * 5000, b"\xc1", b"\xd4\x01\x00", msgpack.packb([[]] * 5000), b"{not json", b""])


def test_ten_thousand_malformed_payloads(service, make_robot, operator_session, small_map, zenoh_hub):
    robot = make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    rng = random.Random(7)
    # A publisher that blocks instead of dropping: every payload must reach the service.
    publishers = {kind: declare_publisher(robot.session, getattr(keys, kind)("r1"), "event")
                  for kind in ("prediction", "status", "event")}
    valid = valid_payloads("r1", small_map.hash)
    sent = {kind: 0 for kind in publishers}
    total = 0
    while total < 10_500:
        kind = rng.choice(sorted(publishers))
        cls, message = valid[kind]
        payload = corrupt(rng, cls, message)
        try:
            cls.unpack(payload)
            continue  # a corruption that happens to be valid (e.g. None for an optional field)
        except DecodeError:
            pass
        publishers[kind].put(payload)
        sent[kind] += 1
        total += 1
    # Another robot's message on r1's key is refused too.
    other = valid_payloads("r2", small_map.hash)["status"][1].pack()
    publishers["status"].put(other)
    sent["status"] += 1

    # Bad mission requests are answered bad_request, never dropped.
    bad_requests = [b"{\"v\": 1, \"robot\": \"r1\", \"op\": \"fly\"}", b"\xff\x00", b"{",
                    MissionRequest(robot="r2", op="status").pack()]
    for payload in bad_requests * 25:
        replies = [r for r in operator_session.get(keys.mission_request("r1"), payload=payload, timeout=3.0)
                   if r.ok is not None]
        assert len(replies) == 1
    sent["request"] = 100

    def counted():
        health = telemetry(operator_session, "r1", "health")
        return health["decode_errors_by_key"] == sent and health

    health = wait_until(counted, 30.0, f"decode errors counted per key {sent}")
    assert health["decode_errors"] == sum(sent.values())

    # Still serving: a valid goto works.
    reply = request(operator_session, "r1", "goto", dest="office")
    assert reply.ok, reply
    assert service.internal_errors == 0


def test_replies_name_the_concrete_key_and_every_request_is_answered(service, make_robot, operator_session):
    """A query on a wildcard gets replies keyed with the robot's own key, never the wildcard; a request
    on a key that names no robot, or nested 1,000 deep, is still answered (an error), and counted."""
    from hallnav.shared.messages import MissionReply, MissionRequest
    from hallnav.shared.session import payload_bytes

    make_robot("r1", hallway=1)
    wait_alive(service, "r1")
    ask = MissionRequest(robot="r1", op="status").pack()
    [reply] = list(operator_session.get("hallnav/r1/mission/request", payload=ask, timeout=5.0))
    assert str(reply.ok.key_expr) == "hallnav/r1/mission/request" and MissionReply.decode(payload_bytes(reply.ok)).ok
    [wild] = list(operator_session.get("hallnav/*/mission/request", payload=ask, timeout=5.0))
    assert "*" not in str(wild.ok.key_expr)              # a concrete key, not the querier's wildcard ...
    assert MissionReply.decode(payload_bytes(wild.ok)).code == "bad_request"   # ... and a key must name a robot
    for key, payload in (("hallnav/r1/mission/request", b"\x91" * 1000 + b"\xc0"),
                         ("hallnav/r1/mission/request", b'{"a":' + b"[" * 1000),
                         ("hallnav/-bad-/mission/request", ask)):
        replies = list(operator_session.get(key, payload=payload, timeout=5.0))
        assert len(replies) == 1, (key, payload[:20])
        answer = replies[0].ok if replies[0].ok is not None else replies[0].err
        assert not MissionReply.decode(payload_bytes(answer)).ok
    wait_until(lambda: (telemetry(operator_session, "r1", "health") or {}).get("decode_errors_by_key", {})
               .get("request") == 2, 5.0, "the two bad requests on r1's key counted")
