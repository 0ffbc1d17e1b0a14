"""A ``Scenario`` as plain JSON data and back, so a log can say exactly what was flown (and replay it).

``scenario_record(sc)`` walks the frozen dataclasses (``Scenario``, ``PlantParams``, ``Gains``,
``Disturbance``, and whatever the scenario holds: faults, wind, ...) into dicts, lists, numbers, strings and
None; ``scenario_from_record(record)`` rebuilds them from the field types, so a field added to a scenario
dataclass later is carried without a change here. Fields the record lacks keep their defaults (logs written
before the field existed).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

from core.scenarios import Scenario


class ScenarioRecordError(ValueError):
    """A scenario record that does not fit the scenario dataclasses."""


def _encode(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _encode(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [_encode(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # "inf", "nan": strict JSON has no such numbers
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise ScenarioRecordError(f"cannot record a {type(value).__name__} in a scenario")


def scenario_record(sc: Scenario) -> dict[str, Any]:
    """Every field of ``sc`` as JSON-ready data (nested dataclasses as objects, tuples as lists)."""
    return _encode(sc)


def _decode(kind: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(kind)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(kind)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _decode(option, value, where)
            except (ScenarioRecordError, TypeError, ValueError) as exc:
                errors.append(str(exc))
        raise ScenarioRecordError(f"{where}: {value!r} fits none of {kind} ({'; '.join(errors)})")
    if origin is typing.Literal:
        if value not in typing.get_args(kind):
            raise ScenarioRecordError(f"{where}: {value!r} is not one of {typing.get_args(kind)}")
        return value
    if origin is tuple:
        args = typing.get_args(kind)
        if not isinstance(value, list | tuple):
            raise ScenarioRecordError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ScenarioRecordError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_decode(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if isinstance(kind, type) and dataclasses.is_dataclass(kind):
        return dataclass_from_record(kind, value, where)
    if kind is float:
        if isinstance(value, str) and value in ("inf", "-inf", "nan"):
            return float(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioRecordError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioRecordError(f"{where}: expected an integer, got {value!r}")
        return value
    if kind is bool or kind is str:
        if not isinstance(value, kind):
            raise ScenarioRecordError(f"{where}: expected {kind.__name__}, got {value!r}")
        return value
    if kind is Any:
        return value
    raise ScenarioRecordError(f"{where}: cannot rebuild a field of type {kind}")


def dataclass_from_record(cls: type, value: Any, where: str = "record") -> Any:
    """An instance of the dataclass ``cls`` from its record (missing fields keep their defaults)."""
    if not isinstance(value, dict):
        raise ScenarioRecordError(f"{where}: expected an object, got {value!r}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in value and f.init:
            kwargs[f.name] = _decode(hints[f.name], value[f.name], f"{where}.{f.name}")
    return cls(**kwargs)


def scenario_from_record(record: dict[str, Any]) -> Scenario:
    """The ``Scenario`` of ``record`` (``ScenarioRecordError`` if it does not fit the dataclasses)."""
    sc = dataclass_from_record(Scenario, record, "scenario")
    assert isinstance(sc, Scenario)
    return sc
