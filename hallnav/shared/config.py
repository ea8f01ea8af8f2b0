"""Typed configuration: dataclasses built from YAML and validated once, at load.

A config class is a dataclass whose fields have type hints (int, float, str,
bool, Optional, list[...], dict[str, ...], nested dataclasses). Range and
consistency checks go in ``__post_init__`` and raise ``ValueError``; the loader
turns every problem into one ``ConfigError`` line naming the key::

    edge.yaml: edge.safety.decel_mps2: expected a number, got 'fast'
    edge.yaml: edge.camera.type: unknown type 'usb' (expected one of: file, folder, gstreamer, sim, v4l2)

Implementations chosen by a ``type:`` key (``camera: {type: v4l2, device:
/dev/video0}``) register with ``@registry.register("v4l2")`` on a ``Registry``;
a field annotated with the registry's base class is built from the subclass
that the ``type`` names.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import yaml

from hallnav.shared import paths

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")  # the configs are dataclasses


class ConfigError(ValueError):
    """A configuration problem, one line naming the key at fault."""


def positive(name: str, value: float) -> None:
    """A config check: ValueError naming ``name`` unless ``value`` is a finite number > 0."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")


def non_negative(name: str, value: float) -> None:
    """A config check: ValueError naming ``name`` unless ``value`` is a finite number >= 0."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be >= 0, got {value!r}")


class Registry:
    """Maps ``type:`` names to implementation config classes of one base."""

    def __init__(self, base: type):
        self.base = base
        self.types: dict[str, type] = {}
        base.__config_registry__ = self  # type: ignore[attr-defined]  # build() looks for it on the base

    def register(self, name: str):
        def decorate(cls: type[T]) -> type[T]:
            self.types[name] = cls
            return cls
        return decorate


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", str(hint))


def _convert(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        errors = []
        for option in options:
            try:
                return _convert(option, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        if len(errors) == 1:
            raise ConfigError(errors[0])
        raise ConfigError(f"{where}: expected {' or '.join(map(_type_name, options))}, got {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: expected one of {', '.join(map(str, args))}, got {value!r}")
        return value
    if origin in (list, tuple) or hint in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        inner = args[0] if args else Any
        items = [_convert(inner, item, f"{where}[{i}]") for i, item in enumerate(value)]
        return tuple(items) if (origin or hint) is tuple else items
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        inner = args[1] if len(args) == 2 else Any
        return {str(k): _convert(inner, v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return build(hint, value, where)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return str(value)
    if hint is Path:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a path, got {value!r}")
        return Path(value)
    return value


def build(cls: type[T], data: Any, where: str = "config") -> T:
    """Build dataclass ``cls`` from parsed YAML ``data``; ConfigError names the key."""
    registry = getattr(cls, "__config_registry__", None)
    if registry is not None and registry.base is cls:
        if not isinstance(data, dict) or "type" not in data:
            raise ConfigError(f"{where}.type: missing (expected one of: {', '.join(sorted(registry.types))})")
        chosen = registry.types.get(data["type"])
        if chosen is None:
            raise ConfigError(f"{where}.type: unknown type {data['type']!r} "
                              f"(expected one of: {', '.join(sorted(registry.types))})")
        cls = chosen
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (expected one of: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], f"{where}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}.{name}: missing")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        text = str(exc)
        # __post_init__ messages may start with the field name: "decel_mps2 must be > 0".
        first = text.split()[0] if text else ""
        prefix = f"{where}.{first.rstrip(':')}" if first.rstrip(":") in fields else where
        rest = text[len(first):].lstrip(": ") if first.rstrip(":") in fields else text
        raise ConfigError(f"{prefix}: {rest}") from None


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file; ConfigError with file and line on bad YAML or a missing file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else str(path)
        raise ConfigError(f"{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None


def resolve_paths(data: Any, fields: tuple[str, ...], base: Path | None) -> Any:
    """``data`` with the dotted ``fields`` that name files made absolute (hallnav.shared.paths):
    relative to ``base`` (a config file's folder), or to the working directory when None."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for dotted in fields:
        head, _, rest = dotted.partition(".")
        if head not in out:
            continue
        if rest:
            out[head] = resolve_paths(out[head], (rest,), base)
        elif isinstance(out[head], (str, Path)) and str(out[head]):
            out[head] = str(paths.resolve(out[head], base))
    return out


def merge(base: dict, over: dict) -> dict:
    """``over`` merged into ``base``; a section that names its own ``type`` replaces the old one."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and "type" not in value:
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(cls: type[T], path: str | Path | None, section: str | None = None,
                overrides: dict | None = None, path_fields: tuple[str, ...] = ()) -> T:
    """Load ``cls`` from a YAML file (optionally one top-level ``section`` of it), then overrides.

    ``path_fields`` (dotted keys) name files: relative to the config file's folder
    when they come from the file, to the working directory when they come from
    ``overrides`` (the command line), to the shipped files when neither names them.
    """
    data: Any = {}
    where = section or (Path(path).stem if path else "config")
    if path is not None:
        data = load_yaml(path)
        if section is not None:
            if not isinstance(data, dict) or section not in data:
                raise ConfigError(f"{path}: missing top-level section {section!r}")
            data = data[section]
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping{f' under {section!r}' if section else ''}")
        data = resolve_paths(data, path_fields, Path(path).resolve().parent)
    merged = merge(data, resolve_paths(overrides or {}, path_fields, None))
    merged = resolve_paths(_defaults_named(cls, merged, path_fields), path_fields, paths.data_root())
    try:
        return build(cls, merged, where)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}" if path else str(exc)) from None


def _defaults_named(cls: type, data: dict, path_fields: tuple[str, ...]) -> dict:
    """``data`` plus the class defaults of top-level path fields it leaves out (so they resolve too)."""
    out = dict(data)
    defaults = {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
    for dotted in path_fields:
        if "." not in dotted and dotted not in out and isinstance(defaults.get(dotted), str):
            out[dotted] = defaults[dotted]
    return out
