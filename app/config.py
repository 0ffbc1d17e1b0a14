"""Config files (TOML): ``[gains]``, ``[plant]`` and ``[scenario]`` tables become dotted ``--set`` overrides.

Other top-level keys (``flights``, ``vehicle``, ...) are settings for the app layer. Command-line ``--set``
values are applied after the file's, so they win.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from app.errors import ConfigError
from core.scenarios import parse_assignment

OVERRIDE_SECTIONS = ("gains", "plant", "scenario")


def load_config(path: str | None) -> dict[str, Any]:
    """The parsed TOML file at ``path`` ({} when ``path`` is None). ``ConfigError`` on a bad file."""
    if path is None:
        return {}
    try:
        with Path(path).open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None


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
        out[key] = value
    return out
