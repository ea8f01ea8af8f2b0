"""The payload generator of ``hallnav bench fuzz`` (pure: no network, deterministic per seed).

    from hallnav.deploy.fuzz_payloads import Fuzzer
    for case in Fuzzer(seed=0, stream="put").cases(1000):
        print(case.kind, case.key, case.verdict, len(case.payload))

Each case is a key, a payload and the verdict of the real decoders
(``classify``): the receiver must reject an ``invalid`` one and count it; a
``valid`` one is only ever a fake robot's message or a ``status`` request.
Any case regenerates alone from (seed, stream, index): a reproducer.
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import msgpack

from hallnav.shared import keys
from hallnav.shared import messages as M

ROBOT = "r1"
DESTINATION = "library"
FAKE_ROBOTS = tuple(f"fake{i}" for i in range(1000))
# Key chunks zenoh accepts as a key but keys.check_robot refuses ("*" is a wildcard put).
HOSTILE_KEY_NAMES = ("r1\n", "r1 ", " r1", "r1\t", "\x00", "ü-robot", "робот-1", "🤖", "x" * 64, "y" * 300,
                     "fleet", "map", "offboard", "-r1", ".hidden", "*")
# Robot fields that are not a robot name, or not this key's robot.
HOSTILE_ROBOT_FIELDS = (*HOSTILE_KEY_NAMES, "", "r1/x", "r1$", "r2", "fake7", "R1", 1, None, True, b"r1", ["r1"],
                        {"robot": "r1"}, 1.0)
BAD_VERSIONS = (0, 2, -1, True, False, 1.0, 1.0000001, "1", "v1", None, [1], {"v": 1}, 2**63 - 1, 2**64 - 1,
                -(2**63), b"\x01", math.nan, math.inf)
WEIRD_VALUES = (None, True, False, -1, 2**63 - 1, 2**64 - 1, -(2**63), 1.5, -0.0, math.nan, math.inf, -math.inf,
                "", "x", "é" * 40, "\x00", "a" * 5000, b"", b"\xff" * 64, [], [1, 2], {}, {"a": 1},
                [[[[[[[[1]]]]]]]], "route", "goto", 1e308)
PUT_KINDS = ("prediction", "status", "event", "cmd_put", "acl")
GET_KINDS = ("request", "cmd", "events", "telemetry", "map")
# Shares of the payloads: the puts of one stream, the gets of the other.
PUT_WEIGHTS = {"prediction": 30, "status": 24, "event": 24, "cmd_put": 18, "acl": 4}
GET_WEIGHTS = {"request": 42, "cmd": 38, "events": 8, "telemetry": 8, "map": 4}
PUT_SHARE = 0.6
# The warm-up (see Fuzzer._sweep_case): each stream opens with BURST big payloads back to back, then every
# other case up to SWEEP goes to a fake robot.
BURST = 200
SWEEP = {"put": 6000, "get": 2000}
MAX_SIZE = 1 << 20
MESSAGE_OF = {"prediction": M.Prediction, "status": M.EdgeStatus, "event": M.Event, "cmd_put": M.Command,
              "cmd": M.Command, "request": M.MissionRequest, "events": M.EventsRequest}
# How each receiver decodes: the offboard's subscribers take msgpack only; commands and requests take JSON too.
DECODER = {"prediction": M.Prediction.unpack, "status": M.EdgeStatus.unpack, "event": M.Event.unpack,
           "cmd_put": M.Command.decode, "cmd": M.Command.decode, "request": M.MissionRequest.decode,
           "events": M.EventsRequest.decode}
JSON_TOO = ("cmd", "cmd_put", "request", "events")   # the receivers that take JSON as well as msgpack
SAFE_VALID_OPS = ("status",)   # the only valid request the fuzz may send: it moves nothing



# --- the payload generator (pure) ------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One payload and where it goes.

    ``verdict``: ``invalid`` (the receiver must reject and count it; ``why`` is ``key``, ``decode``
    or ``robot``), ``valid`` (it decodes and names its key's robot), ``acl`` (the router must drop
    it: a role that may not send it), ``ignored`` (a telemetry or map query: payloads are not read).
    ``origin`` regenerates it: ``Fuzzer(seed, stream).case_at(index)``.
    """

    stream: str
    index: int
    kind: str
    key: str
    payload: bytes
    verdict: str
    why: str
    strategy: str
    role: str

    @property
    def key_robot(self) -> str | None:
        try:
            return keys.robot_of(self.key)
        except ValueError:
            return None

    def describe(self, head: int = 96) -> dict:
        """A reproducer: where it went, how to regenerate it, and its first bytes."""
        return {"kind": self.kind, "key": self.key, "role": self.role, "verdict": self.verdict, "why": self.why,
                "strategy": self.strategy, "origin": f"seed stream {self.stream!r} index {self.index}",
                "size": len(self.payload), "head_hex": self.payload[:head].hex()}


def classify(kind: str, key: str, payload: bytes) -> tuple[str, str]:
    """(verdict, why) of a payload on ``key`` by the real decoders, as its receiver will judge it."""
    if kind in ("telemetry", "map"):
        return "ignored", ""
    try:
        key_robot = keys.robot_of(key)
    except ValueError:
        return "invalid", "key"
    try:
        message = DECODER[kind](payload)
    except M.DecodeError:
        return "invalid", "decode"
    except Exception as exc:   # a decoder bug: it must raise DecodeError, and nothing else, for any payload
        return "invalid", f"raises {type(exc).__name__}"
    if getattr(message, "robot", None) != key_robot:
        return "invalid", "robot"
    return "valid", ""


def decoded(kind: str, payload: bytes) -> M.Message | None:
    try:
        return DECODER[kind](payload)
    except Exception:  # DecodeError, or a decoder bug that classify reports
        return None


def _allowed_valid(kind: str, key_robot: str | None, payload: bytes) -> bool:
    """Whether a payload that decodes cleanly may be sent: it must move nothing and not speak for r1."""
    if kind in ("prediction", "status", "event"):
        return key_robot != ROBOT      # a fake robot's message: exercises the service's robot limit
    if kind == "request":
        message = decoded(kind, payload)
        return isinstance(message, M.MissionRequest) and message.op in SAFE_VALID_OPS
    if kind == "events":
        return True                    # asking an edge for its recent events moves nothing
    return False                       # a valid command would be operator action, not fuzz


class Fuzzer:
    """Deterministic hostile payloads; one instance per stream (``put`` or ``get``) of a seed."""

    def __init__(self, seed: int, stream: str, robot: str = ROBOT):
        if stream not in ("put", "get"):
            raise ValueError(f"stream must be put or get, got {stream!r}")
        self.seed, self.stream, self.robot = seed, stream, robot
        self._weights = PUT_WEIGHTS if stream == "put" else GET_WEIGHTS

    def case_at(self, index: int) -> Case:
        """The ``index``-th case of this stream (each index has its own RNG: any one can be regenerated)."""
        rng = random.Random(f"hallnav-fuzz:{self.seed}:{self.stream}:{index}")
        if index < BURST or (index < SWEEP[self.stream] and index % 2 == 0):
            return self._sweep_case(rng, index, index // 2)
        kind = rng.choices(list(self._weights), weights=list(self._weights.values()))[0]
        return self._case(rng, index, kind)

    def _sweep_case(self, rng: random.Random, index: int, j: int) -> Case:
        """The warm-up touches, once, what costs a service memory once: a burst of the biggest payloads to
        every receiver (an allocator keeps what it once held: up to --in-flight of them at a time), then
        every fake robot's keys (a quarter of the robots with valid messages, which fills the offboard's
        robot table). The memory check then measures growth, not these."""
        puts = self.stream == "put"
        if index < BURST:
            kinds = ("prediction", "status", "event", "cmd_put") if puts else ("request", "cmd", "events")
            return self._case(rng, index, kinds[index % len(kinds)], self.robot, "biggest")
        if puts:
            robot = FAKE_ROBOTS[(j // 3) % len(FAKE_ROBOTS)]
            return self._case(rng, index, ("prediction", "status", "event")[j % 3], robot,
                              "valid" if (j // 3) % 4 == 0 else None)
        return self._case(rng, index, "request", FAKE_ROBOTS[j % len(FAKE_ROBOTS)])

    def cases(self, n: int, start: int = 0) -> Iterator[Case]:
        for index in range(start, start + n):
            yield self.case_at(index)

    # --- keys ---------------------------------------------------------------------------------------
    def _robot_for_key(self, rng: random.Random, kind: str) -> str:
        if kind in ("cmd", "cmd_put", "events"):
            return self.robot
        x = rng.random()
        r1_share = 0.6 if kind in ("prediction", "status", "event") else 0.85
        if x < r1_share:
            return self.robot
        if x < r1_share + (1 - r1_share) * 0.6:
            return rng.choice(FAKE_ROBOTS) if rng.random() < 0.97 else "z" * 63
        return rng.choice(HOSTILE_KEY_NAMES)

    @staticmethod
    def _key(kind: str, robot: str) -> str:
        # Built by hand: keys.* refuse hostile robot names, which is what these keys are for.
        tail = {"prediction": "edge/prediction", "status": "edge/status", "event": "edge/event",
                "cmd": "edge/cmd", "cmd_put": "edge/cmd", "request": "mission/request", "events": "edge/events"}[kind]
        return f"{keys.ROOT}/{robot}/{tail}"

    # --- cases ---------------------------------------------------------------------------------------
    def _case(self, rng: random.Random, index: int, kind: str, robot: str | None = None,
              strategy: str | None = None) -> Case:
        if kind == "telemetry":
            key = rng.choice((keys.telemetry_all(self.robot),
                              *(keys.telemetry(self.robot, k) for k in keys.TELEMETRY_KINDS)))
            strategy, payload = self._payload(rng, "request", self.robot)
            return Case(self.stream, index, kind, key, payload, "ignored", "", strategy, "operator")
        if kind == "map":
            strategy, payload = self._payload(rng, "request", self.robot)
            return Case(self.stream, index, kind, keys.MAP, payload, "ignored", "", strategy, "operator")
        if kind == "acl":
            return self._acl_case(rng, index)
        robot = robot or self._robot_for_key(rng, kind)
        key = self._key(kind, robot)
        # Only a mission service may ask an edge for its events (router.json5).
        role = {"prediction": "edge", "status": "edge", "event": "edge", "events": "offboard"}.get(kind, "operator")
        for _attempt in range(20):
            used, payload = self._payload(rng, kind, robot, strategy)
            verdict, why = classify(kind, key, payload)
            if verdict == "invalid" or _allowed_valid(kind, robot, payload):
                return Case(self.stream, index, kind, key, payload, verdict, why, used, role)
        payload = b"\xc1" + rng.randbytes(rng.randrange(0, 64))   # 0xc1 is never msgpack; never JSON either
        verdict, why = classify(kind, key, payload)
        return Case(self.stream, index, kind, key, payload, verdict, why, "reserved-byte", role)

    def _acl_case(self, rng: random.Random, index: int) -> Case:
        """A put from a role the router's access control must refuse (nothing may count it)."""
        choice = rng.randrange(3)
        if choice == 0:      # the operator may not publish robot data
            kind = rng.choice(("prediction", "status", "event"))
            key, role = self._key(kind, self.robot), "operator"
        elif choice == 1:    # the edge may not put commands
            kind, key, role = "cmd_put", self._key("cmd", self.robot), "edge"
        else:                # a robot name with a '/': not one chunk, outside every rule
            kind = rng.choice(("prediction", "status", "event"))
            key, role = self._key(kind, "r1/x"), "edge"
        used, payload = self._payload(rng, kind, self.robot)
        return Case(self.stream, index, "acl", key, payload, "acl", kind, used, role)

    # --- payloads ------------------------------------------------------------------------------------
    def _payload(self, rng: random.Random, kind: str, robot: str, strategy: str | None = None) -> tuple[str, bytes]:
        strategies = [("random", 14), ("fields", 36), ("bytes", 22), ("nonfinite", 7), ("deep", 5),
                      ("huge", 1), ("toplevel", 5), ("json", 6 if kind in JSON_TOO else 2)]
        if kind in ("prediction", "status", "event") and robot != self.robot and robot in FAKE_ROBOTS:
            strategies.append(("valid", 8))
        if kind in ("request", "events"):
            strategies.append(("valid", 3))
        names, weights = zip(*strategies)
        strategy = strategy or rng.choices(names, weights=weights)[0]
        for _attempt in range(5):
            try:
                return strategy, getattr(self, f"_s_{strategy}")(rng, kind, robot)
            except (TypeError, ValueError, OverflowError):   # msgpack cannot pack what was drawn: draw again
                continue
        return "random", self._s_random(rng, kind, robot)

    @staticmethod
    def _size(rng: random.Random) -> int:
        x = rng.random()
        if x < 0.6:
            return rng.randrange(0, 48)
        if x < 0.9:
            return rng.randrange(48, 600)
        if x < 0.998:
            return rng.randrange(600, 70_000)
        return rng.randrange(70_000, MAX_SIZE + 1)

    def _s_random(self, rng, kind, robot) -> bytes:
        return rng.randbytes(self._size(rng))

    def _s_biggest(self, rng, kind, robot) -> bytes:
        return rng.randbytes(rng.choice((M.MAX_PAYLOAD + 1, 200_000, 500_000, MAX_SIZE)))

    def _s_valid(self, rng, kind, robot) -> bytes:
        message = valid_message(rng, kind, robot)
        if kind == "request":
            message = message.replace(op="status", dest=None, hallway=None)
        return self._encode(rng, kind, message.to_dict() if not message.PACK_AS_ARRAY else _as_array(message))

    def _s_fields(self, rng, kind, robot) -> bytes:
        """A valid message with one or two of its fields removed, added, retyped or given a bad version/robot."""
        message = valid_message(rng, kind, robot)
        data: Any = _as_array(message) if message.PACK_AS_ARRAY else message.to_dict()
        for _ in range(1 if rng.random() < 0.8 else 2):
            data = _mutate_fields(rng, data, message)
        return self._encode(rng, kind, data)

    def _s_nonfinite(self, rng, kind, robot) -> bytes:
        message = valid_message(rng, kind, robot)
        data: Any = _as_array(message) if message.PACK_AS_ARRAY else message.to_dict()
        floats = [i for i, (_name, value) in enumerate(_items(data)) if isinstance(value, float)]
        value = rng.choice((math.nan, math.inf, -math.inf, -math.nan))
        if floats:
            data = _set_item(data, rng.choice(floats), value)
        else:
            data = _set_item(data, rng.randrange(len(_items(data))), value)
        if kind in JSON_TOO and rng.random() < 0.5:
            text = json.dumps(data, default=_jsonable, allow_nan=True)
            token = rng.choice(("NaN", "Infinity", "-Infinity", "1e400", "-1e400", "1" * 400))
            for literal in ("NaN", "-Infinity", "Infinity"):
                text = text.replace(literal, token)
            return text.encode()
        return self._encode(rng, kind, data, allow_json=False)

    def _s_bytes(self, rng, kind, robot) -> bytes:
        """A valid encoded message, then truncated, bit-flipped, spliced or given a reserved byte."""
        message = valid_message(rng, kind, robot)
        payload = bytearray(self._encode(rng, kind, _as_array(message) if message.PACK_AS_ARRAY
                                         else message.to_dict()))
        how = rng.randrange(5)
        if how == 0 and len(payload) > 1:
            return bytes(payload[:rng.randrange(len(payload))])
        if how == 1:
            for _ in range(rng.randint(1, 8)):
                i = rng.randrange(len(payload))
                payload[i] ^= 1 << rng.randrange(8)
            return bytes(payload)
        if how == 2:
            i = rng.randrange(len(payload) + 1)
            return bytes(payload[:i] + rng.randbytes(rng.randint(1, 16)) + payload[i:])
        if how == 3:
            return bytes(payload + (payload if rng.random() < 0.5 else rng.randbytes(rng.randint(1, 8))))
        payload[rng.randrange(len(payload))] = 0xC1
        return bytes(payload)

    def _s_deep(self, rng, kind, robot) -> bytes:
        n = rng.choice((7, 8, 64, 1000, 1000, 10_000, 60_000))
        return rng.choice((
            b"\x91" * n + b"\xc0",                          # [[[...nil]]]
            b"\x81\xa1a" * n + b"\xc0",                      # {"a": {"a": ...}}
            b'{"a":' + b"[" * n,                             # JSON, never closed
            b"[" * n + b"]" * n,
            b'{"a":' * n + b"1" + b"}" * n,
            b"\xdc" + min(n, 0xFFFF).to_bytes(2, "big") + b"\x91" * n,   # array16 of nested arrays
        ))

    def _s_huge(self, rng, kind, robot) -> bytes:
        size = rng.choice((M.MAX_PAYLOAD - 1, M.MAX_PAYLOAD, M.MAX_PAYLOAD + 1, 200_000, MAX_SIZE))
        form = rng.randrange(6)
        if form == 0:
            return rng.randbytes(size)
        if form == 1:
            return b"\xc6" + (size - 5).to_bytes(4, "big") + bytes(size - 5)      # bin32 of zeros
        if form == 2:                                                             # a valid message, one huge field
            message = valid_message(rng, kind, robot)
            data = message.to_dict()
            data[rng.choice([k for k in data if k != "v"])] = "A" * (size - 200)
            return msgpack.packb(data, use_bin_type=True)
        if form == 3:
            return json.dumps({"v": 1, "robot": robot, "op": "status", "dest": "B" * (size - 60)}).encode()
        # headers that claim gigabytes and carry nothing
        return rng.choice((b"\xdd\xff\xff\xff\xff", b"\xdb\xff\xff\xff\xff", b"\xc6\xff\xff\xff\xff",
                           b"\xdf\xff\xff\xff\xff", b"\xc9\xff\xff\xff\xff\x01"))

    def _s_toplevel(self, rng, kind, robot) -> bytes:
        """Well-formed msgpack of the wrong shape: a scalar, a map for an array, ext types, int keys."""
        message = valid_message(rng, kind, robot)
        shape = rng.randrange(8)
        if shape == 0:
            value: Any = rng.choice((1, -1, "r1", None, True, 1.5, b"\x00", [], {}))
        elif shape == 1:
            value = message.to_dict() if message.PACK_AS_ARRAY else list(message.to_dict().values())
        elif shape == 2:
            value = msgpack.ExtType(rng.randrange(128), rng.randbytes(8))
        elif shape == 3:
            value = msgpack.ExtType(-1, (2**32 - 1).to_bytes(4, "big"))          # the timestamp ext
        elif shape == 4:
            value = {1: 2, "v": 1}
        elif shape == 5:
            value = [1] * (len(_as_array(message)) if message.PACK_AS_ARRAY else 13)
        elif shape == 6:
            value = [message.to_dict()]
        else:
            value = {"v": 1, "robot": robot, **{f"f{i}": i for i in range(300)}}  # more than max_map_len
        return msgpack.packb(value, use_bin_type=True)

    def _s_json(self, rng, kind, robot) -> bytes:
        message = valid_message(rng, kind, robot)
        data = message.to_dict() if not message.PACK_AS_ARRAY else _as_array(message)
        text = json.dumps(_mutate_fields(rng, data, message) if rng.random() < 0.7 else data, default=_jsonable)
        form = rng.randrange(8)
        if form == 0:
            return b"\xef\xbb\xbf" + text.encode()                 # a byte-order mark: not a JSON object start
        if form == 1:
            return b" \t\r\n" + text.encode()
        if form == 2:
            return text.encode()[: rng.randrange(1, max(2, len(text)))]
        if form == 3:
            return b'{"robot": "r1\xff\xfe", "v": 1, "op": "status"}'   # not UTF-8
        if form == 4:
            return ("[" + text + "]").encode()
        if form == 5:
            return text.replace("{", '{"v": true, ', 1).encode()
        if form == 6:
            return text.replace("{", '{/* comment */', 1).encode()
        return rng.choice((b"{}", b"{", b'{"v": 1}', b'{"v": 1.0, "robot": "r1"}', b"null", b'{"robot": null}'))

    # --- encoding ----------------------------------------------------------------------------------------
    @staticmethod
    def _encode(rng: random.Random, kind: str, data: Any, allow_json: bool = True) -> bytes:
        if allow_json and kind in JSON_TOO and rng.random() < 0.3:
            return json.dumps(data, default=_jsonable, allow_nan=True).encode()
        return msgpack.packb(data, use_bin_type=rng.random() < 0.85, use_single_float=rng.random() < 0.2)


def _jsonable(value: Any) -> Any:
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, msgpack.ExtType):
        return [value.code, list(value.data)]
    raise TypeError(f"cannot encode {type(value).__name__}")


def _as_array(message: M.Message) -> list:
    """The positional (msgpack array) form of a PACK_AS_ARRAY message, as ``pack`` writes it."""
    return msgpack.unpackb(message.pack(), raw=False)


def _items(data: Any) -> list[tuple[Any, Any]]:
    return list(enumerate(data)) if isinstance(data, list) else list(data.items())


def _set_item(data: Any, position: int, value: Any) -> Any:
    if isinstance(data, list):
        out = list(data)
        out[position] = value
        return out
    name = list(data)[position]
    return {**data, name: value}


def _mutate_fields(rng: random.Random, data: Any, message: M.Message) -> Any:
    """One field-level change to the dict (or array) form of a message."""
    items = _items(data)
    op = rng.randrange(7)
    if op == 0 and items:                                    # remove a field
        position = rng.randrange(len(items))
        if isinstance(data, list):
            return data[:position] + data[position + 1:]
        return {k: v for i, (k, v) in enumerate(items) if i != position}
    if op == 1:                                              # add a field
        if isinstance(data, list):
            return [*data, rng.choice(WEIRD_VALUES)]
        name = rng.choice(("extra", "robot2", "V", "", "\x00", "é", "steps_", "v "))
        return {**data, name: rng.choice(WEIRD_VALUES)}
    if op == 2 and items:                                    # retype a field
        return _set_item(data, rng.randrange(len(items)), rng.choice(WEIRD_VALUES))
    if op == 3:                                              # a wrong schema version
        return _set_item(data, 0, rng.choice(BAD_VERSIONS)) if isinstance(data, list) \
            else {**data, "v": rng.choice(BAD_VERSIONS)}
    if op == 4:                                              # a robot that is not this key's, or not a name
        value = rng.choice(HOSTILE_ROBOT_FIELDS)
        return _set_item(data, 1, value) if isinstance(data, list) else {**data, "robot": value}
    if op == 5 and isinstance(data, dict) and "steps" in data:   # a route step gone wrong
        steps = list(data["steps"]) or [{"hallway": 1, "turn": "none"}]
        bad = rng.choice(({"hallway": 64, "turn": "left"}, {"hallway": 1, "turn": "up"}, {"hallway": 1},
                          {"hallway": 1, "turn": "none", "stop_at": 1.5}, {"hallway": 1, "turn": "none", "x": 1},
                          [1, "left"], None, {"hallway": True, "turn": "left"}))
        steps[rng.randrange(len(steps))] = bad
        return {**data, "steps": steps if rng.random() < 0.9 else steps * 70}
    if op == 6 and items:                                    # a field nested too deep
        deep: Any = 1
        for _ in range(rng.randint(6, 40)):
            deep = [deep] if rng.random() < 0.5 else {"a": deep}
        return _set_item(data, rng.randrange(len(items)), deep)
    return _set_item(data, 0, rng.choice(BAD_VERSIONS)) if isinstance(data, list) \
        else {**data, "v": rng.choice(BAD_VERSIONS)}


def _word(rng: random.Random, n: int) -> str:
    return "".join(rng.choice("abcdefghijklmnopqrstuvwxyz0123456789") for _ in range(n))


def valid_message(rng: random.Random, kind: str, robot: str) -> M.Message:
    """A random valid message of the type ``kind`` carries, for ``robot``."""
    cls = MESSAGE_OF.get(kind, M.MissionRequest)
    u = rng.random
    if cls is M.Prediction:
        return M.Prediction(robot=robot, seq=rng.randrange(2**40), t_capture_ns=rng.randrange(2**62),
                            hallway=rng.randrange(64), hallway_conf=u(),
                            hallway_filtered=rng.choice((None, rng.randint(1, 63))),
                            driveable=rng.randbytes(64), intersection=u(), goal=(u(), u()),
                            infer_ms=u() * 100, model=_word(rng, 8), map=_word(rng, 8))
    if cls is M.EdgeStatus:
        return M.EdgeStatus(robot=robot, t_ns=rng.randrange(2**62), mode=rng.choice(M.MODES),
                            safety=rng.choice(M.SAFETY_STATES), safety_reason=_word(rng, rng.randrange(20)),
                            v_cmd=u(), w_cmd=u() - 0.5, mission=rng.choice((None, _word(rng, 12))),
                            route_step=rng.choice((None, rng.randrange(10))),
                            hallway=rng.choice((None, rng.randint(1, 63))), frame_hz=10 * u(), infer_ms=30 * u(),
                            e2e_ms=50 * u(), drops=rng.randrange(1000), map=_word(rng, 8), model=_word(rng, 8),
                            odometry_m=100 * u(), bad_commands=rng.randrange(100))
    if cls is M.Event:
        extra = {"boot": rng.choice((0, rng.randrange(2**62)))} if "boot" in M.Event.__dataclass_fields__ else {}
        return M.Event(robot=robot, t_ns=rng.randrange(2**62), kind=rng.choice(M.EVENT_KINDS),
                       detail=_word(rng, rng.randrange(30)), mission=rng.choice((None, _word(rng, 12))),
                       hallway=rng.choice((None, rng.randrange(64))), seq=rng.randrange(10**6), **extra)
    if cls is M.Command:
        steps = tuple(M.RouteStep(hallway=rng.randint(1, 63), turn=rng.choice(M.STEP_TURNS),
                                  stop_at=rng.choice((None, u()))) for _ in range(rng.randrange(4)))
        return M.Command(robot=robot, kind=rng.choice(M.COMMAND_KINDS), id=_word(rng, 16),
                         mission=rng.choice((None, _word(rng, 12))), steps=steps,
                         map=rng.choice((None, _word(rng, 8))), teleop_v=u() - 0.5, teleop_w=u() - 0.5,
                         deadman=rng.random() < 0.5, t_ns=rng.randrange(2**62), sender="fuzz")
    if cls is M.EventsRequest:
        return M.EventsRequest(robot=robot, boot=rng.choice((0, rng.randrange(2**62))), after=rng.randrange(2**20))
    return M.MissionRequest(robot=robot, op=rng.choice(M.MISSION_OPS),
                            dest=rng.choice((None, DESTINATION, "cafe", str(rng.randint(1, 63)), _word(rng, 6))),
                            hallway=rng.choice((None, rng.randint(1, 63))), id=_word(rng, 10), sender="fuzz")
