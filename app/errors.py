"""Errors that are the user's to fix: the CLI prints them as one line and exits with status 2."""

from __future__ import annotations

from core.metrics import MetricsError
from core.params import ParameterError


class LogError(ValueError):
    """A flight log that cannot be read: missing, truncated, corrupt, not a swingfree log, missing columns."""


class ConfigError(ValueError):
    """A config file that cannot be read or holds unknown keys."""


USER_ERRORS: tuple[type[BaseException], ...] = (ParameterError, MetricsError, LogError, ConfigError, OSError)
