"""Config files (TOML): ``[gains]``, ``[plant]`` and ``[scenario]`` tables become dotted ``--set`` overrides.

Other top-level keys (``flights``, ``vehicle``, ...) are settings for the app layer. Command-line ``--set``
values are applied after the file's, so they win; ``--set live.KEY=VALUE`` lands in the ``[live]`` table
(read as a TOML value, so ``0.2``, ``true`` and ``"confirm"`` or plain ``confirm`` all work).
"""

from __future__ import annotations

import argparse
import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from app.errors import ConfigError
from core.mission import Mission, parse_mission
from core.params import ParameterError
from core.scenarios import Scenario, apply_overrides, case, parse_assignment

OVERRIDE_SECTIONS = ("gains", "plant", "scenario")
#: ``--set`` prefixes that are settings tables of the config file rather than scenario overrides.
TABLE_PREFIXES = ("live.",)


def load_config(path: str | None, assignments: list[str] | None = None) -> dict[str, Any]:
    """The parsed TOML file at ``path`` ({} when ``path`` is None) with ``--set live.*`` merged into ``[live]``.

    ``ConfigError`` on a bad file.
    """
    config: dict[str, Any] = {}
    if path is not None:
        try:
            with Path(path).open("rb") as fh:
                config = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"config file {path} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    for text in assignments or []:
        key, value = parse_assignment(text)
        if key.startswith(TABLE_PREFIXES):
            table_name, _, name = key.partition(".")
            table = config.setdefault(table_name, {})
            if not isinstance(table, dict) or not name:
                raise ConfigError(f"--set {key}: [{table_name}] must be a table and the key must be named")
            table[name] = _toml_value(value)
    return config


def _toml_value(text: str) -> object:
    """``text`` read as a TOML value (number, boolean, string, array); a bare word stays a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def overrides_from(config: dict[str, Any], assignments: list[str]) -> dict[str, object]:
    """Dotted overrides from the config's tables followed by the ``--set KEY=VALUE`` assignments."""
    out: dict[str, object] = {}
    for section in OVERRIDE_SECTIONS:
        table = config.get(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"[{section}] in the config file must be a table")
        for key, value in table.items():
            out[f"{section}.{key}"] = value
    for text in assignments:
        key, value = parse_assignment(text)
        if not key.startswith(TABLE_PREFIXES):  # those went into the config by load_config
            out[key] = value
    return out


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The case chosen on the command line (``--case``, ``--duration``) with the config file's and
    ``--set``'s overrides applied."""
    config = load_config(args.config, getattr(args, "assignments", None))
    overrides = overrides_from(config, args.assignments)
    if args.duration is not None:
        overrides["scenario.duration"] = args.duration
    sc = apply_overrides(case(args.case), overrides)
    mission_file = getattr(args, "mission", None)
    if mission_file is not None:
        sc = with_mission(sc, load_mission(Path(mission_file)), args.duration)
    return sc


def load_mission(path: Path) -> Mission:
    """The mission file at ``path`` (TOML, ``core.mission``); ``ConfigError`` (one line) if unreadable."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read mission file {path}: {exc.strerror or exc}") from None
    try:
        return parse_mission(text, path.stem)
    except ParameterError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def with_mission(sc: Scenario, mission: Mission, duration: float | None) -> Scenario:
    """``sc`` flying ``mission``: named after it; a mission with a take-off starts on the floor under its
    hover point's x, y (unless the scenario already starts there); the flight lasts ``duration`` s, or by
    default until the mission ends (at most ``MISSION_MAX_S``)."""
    changes: dict[str, object] = {"mission": mission, "name": mission.name}
    if mission.takeoff is not None and sc.ground_z is not None and sc.q0[2] > sc.ground_z + 1e-9:
        hx, hy, _ = mission.takeoff.hover
        changes["q0"] = (hx, hy, sc.ground_z, 0.0, 0.0)
    if duration is None:
        changes["duration"] = MISSION_MAX_S
    return dataclasses.replace(sc, **changes)  # type: ignore[arg-type]


#: A mission flies until it ends; this long at most (s) unless ``--duration`` says otherwise.
MISSION_MAX_S = 600.0
