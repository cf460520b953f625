"""Typed scenario configs: YAML → dataclass via ``pydrake.common.yaml.yaml_load_typed``.

``--set key=value`` overrides are applied to the YAML data before the typed load, so they are
type-checked exactly like the file. Unknown keys (typos) and values of the wrong type are
reported with their dotted path (``controller.kp``, ``ramps[2].t1``); a scalar given for a list
of floats is a one-entry list (a gain the same on every joint).
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from primo.systems.core.errors import ConfigError


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading ``1e9`` as a float (YAML 1.1 wants ``1.0e9``).

    YAML 1.2 and every other YAML reader take ``1e9`` for a number; PyYAML alone reads it as the
    string "1e9", which made ``--set controller.priorities=[1e9]`` a type error.
    """


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _yaml(text: str):
    return yaml.load(text, Loader=_YamlLoader)


def _dataclass_of(annotation):
    """The dataclass type inside an annotation (``X``, ``X | None``, ``Optional[X]``), if any."""
    if dataclasses.is_dataclass(annotation):
        return annotation
    for arg in typing.get_args(annotation):
        if dataclasses.is_dataclass(arg):
            return arg
    return None


_TYPE_NAMES = {
    float: "a float (a number)",
    int: "an int",
    str: "a str",
    bool: "a bool (true/false)",
}


def _wrong_type(dotted: str, expected: str, value, hint: str = "") -> ConfigError:
    return ConfigError(
        f"config key {dotted!r} expects {expected}, got {value!r} ({type(value).__name__}){hint}",
        key=dotted,
        value=value,
    )


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _checked_value(annotation, value, dotted: str):
    """``value`` checked against ``annotation`` (YAML-parsed data); returns it normalized.

    A scalar number given for a ``list[float]`` becomes a one-entry list (for gains: the same
    value on every joint). Raises ConfigError naming ``dotted`` on a type mismatch.
    """
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [arg for arg in args if arg is not type(None)]
        return _checked_value(inner[0], value, dotted) if len(inner) == 1 else value
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            raise _wrong_type(dotted, f"a mapping of {annotation.__name__} keys", value)
        _check_mapping(annotation, value, dotted + ".")
        return value
    if annotation is float:
        if not _is_number(value):
            raise _wrong_type(dotted, _TYPE_NAMES[float], value)
    elif annotation is int:
        if not (_is_number(value) and float(value).is_integer()):
            raise _wrong_type(dotted, _TYPE_NAMES[int], value)
        return int(value)
    elif annotation is bool:
        if not isinstance(value, bool):
            raise _wrong_type(dotted, _TYPE_NAMES[bool], value)
    elif annotation is str:
        if not isinstance(value, str):
            hint = ""
            if isinstance(value, (bool, int, float)):
                text = yaml.safe_dump(value).splitlines()[0]
                hint = (
                    f"; YAML reads an unquoted {text} as a {type(value).__name__}: quote it, "
                    f"e.g. --set '{dotted}=\"{text}\"'"
                )
            raise _wrong_type(dotted, _TYPE_NAMES[str], value, hint)
    elif origin is list:
        (item,) = args or (typing.Any,)
        if not isinstance(value, list):
            if item is float and _is_number(value):
                return [value]
            raise _wrong_type(dotted, "a list", value)
        return [_checked_value(item, v, f"{dotted}[{k}]") for k, v in enumerate(value)]
    return value


def _check_mapping(schema, data: dict, path: str = "") -> None:
    """Checks the keys and value types of ``data`` against ``schema``, normalizing in place.

    Raises:
        ConfigError: the first unknown key (with the valid ones) or mistyped value, named by
            its dotted path.
    """
    hints = typing.get_type_hints(schema)
    names = {f.name for f in dataclasses.fields(schema)}
    for key in list(data):
        dotted = f"{path}{key}"
        if key not in names:
            raise ConfigError(
                f"unknown config key {dotted!r} for {schema.__name__}; valid keys: "
                f"{', '.join(sorted(names))}",
                key=dotted,
            )
        data[key] = _checked_value(hints[key], data[key], dotted)


def _apply_override(data: dict, assignment: str) -> None:
    if "=" not in assignment:
        raise ConfigError(f"override {assignment!r} must look like key=value", key=assignment)
    key, text = assignment.split("=", 1)
    node = data
    parts = key.strip().split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {key!r}: {part!r} is not a mapping", key=key)
    node[parts[-1]] = _yaml(text)


def load_config(schema, *, filename: Path | None = None, text: str | None = None, overrides=()):
    """Loads a ``schema`` dataclass from a YAML file or text, with ``key=value`` overrides.

    Raises:
        ConfigError: unknown key (named with its dotted path), bad value or type.
    """
    if filename is not None:
        text = Path(filename).read_text()
    data = _yaml(text or "") or {}
    if not isinstance(data, dict):
        raise ConfigError(f"a scenario file must be a YAML mapping, got {type(data).__name__}")
    for assignment in overrides:
        _apply_override(data, assignment)
    _check_mapping(schema, data)
    try:
        return yaml_load_typed(schema=schema, data=yaml.safe_dump(data), defaults=schema())
    except (RuntimeError, AssertionError, TypeError, ValueError) as error:
        raise ConfigError(f"{schema.__name__}: {type(error).__name__}: {error}") from None
