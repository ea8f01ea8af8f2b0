"""The field checks of hallnav.shared.messages: each takes a raw value and returns the normalised one, or raises
ValueError with an "expected ..., got ..." text (the message class adds the field's name). Pure."""

from __future__ import annotations

import math
import reprlib
from collections.abc import Callable
from typing import Any

from hallnav.shared import keys

INT64_MAX = 2**63 - 1
KNOWN_ROBOT_NAMES = 4096   # robot names a decoder remembers as checked (the service's max_robots)
_REPR = reprlib.Repr()   # bounded repr for error texts (keywords need Python 3.12; set them here)
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxdict = 2, 30, 30, 4, 4

Check = Callable[[Any], Any]


def got(value: Any) -> str:
    text = _REPR.repr(value)   # bounded: a hostile value may be deep or huge
    return text if len(text) <= 40 else text[:37] + "..."


# Each check below first takes the common case (a value of exactly the field's type, in range) in one
# test; anything else goes the long way, which accepts the same values and names what is wrong.
def Int(lo: int = 0, hi: int = INT64_MAX) -> Check:
    def check(value: Any) -> int:
        if type(value) is int and lo <= value <= hi:
            return value
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ValueError(f"expected an integer in {lo}..{hi}, got {got(value)}")
        return value
    return check


def Float(lo: float = -math.inf, hi: float = math.inf) -> Check:
    bounded = math.isfinite(lo) and math.isfinite(hi)   # then lo <= value <= hi also rules out inf and nan

    def check(value: Any) -> float:
        if type(value) is float and lo <= value <= hi and (bounded or math.isfinite(value)):
            return value
        number = math.nan
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            try:
                number = float(value)   # an int past 1e308 overflows: not a number this field can hold
            except OverflowError:
                pass
        if not math.isfinite(number) or not lo <= number <= hi:
            rng = f" in {lo:g}..{hi:g}" if math.isfinite(lo) or math.isfinite(hi) else ""
            raise ValueError(f"expected a number{rng}, got {got(value)}")
        return number
    return check


def Str(max_len: int = 200, choices: tuple[str, ...] | None = None) -> Check:
    allowed = None if choices is None else frozenset(choices)

    def check(value: Any) -> str:
        if type(value) is str and len(value) <= max_len and (allowed is None or value in allowed):
            return value
        if not isinstance(value, str):
            raise ValueError(f"expected a string, got {got(value)}")
        if choices is not None and value not in choices:
            raise ValueError(f"expected one of {'|'.join(choices)}, got {got(value)}")
        if len(value) > max_len:
            raise ValueError(f"expected at most {max_len} characters, got {len(value)}")
        return value
    return check


def Robot() -> Check:
    valid: set[str] = set()   # names already checked (bounded: hostile names cannot grow it)

    def check(value: Any) -> str:
        if type(value) is str and value in valid:
            return value
        try:
            keys.check_robot(value)
            if type(value) is str and len(valid) < KNOWN_ROBOT_NAMES:
                valid.add(value)
            return value
        except ValueError as exc:
            raise ValueError(str(exc)) from None
    return check


def Bool() -> Check:
    def check(value: Any) -> bool:
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {got(value)}")
        return value
    return check


def Bytes(length: int) -> Check:
    def check(value: Any) -> bytes:
        if type(value) is bytes and len(value) == length:
            return value
        # The JSON form writes bytes as a list of 0..255.
        if isinstance(value, list) and all(isinstance(b, int) and not isinstance(b, bool) and 0 <= b <= 255
                                           for b in value):
            value = bytes(value)
        if not isinstance(value, (bytes, bytearray)) or len(value) != length:
            raise ValueError(f"expected {length} bytes, got {got(value)}")
        return bytes(value)
    return check


def Optional(inner: Check) -> Check:
    def check(value: Any) -> Any:
        return None if value is None else inner(value)
    return check


def Pair(inner: Check) -> Check:
    def check(value: Any) -> tuple:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ValueError(f"expected a pair [x, y], got {got(value)}")
        return (inner(value[0]), inner(value[1]))
    return check


def ListOf(inner: Check, max_len: int) -> Check:
    def check(value: Any) -> tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"expected a list, got {got(value)}")
        if len(value) > max_len:
            raise ValueError(f"expected at most {max_len} items, got {len(value)}")
        out = []
        for i, item in enumerate(value):
            try:
                out.append(inner(item))
            except ValueError as exc:
                raise ValueError(f"item {i}: {exc}") from None
        return tuple(out)
    return check
