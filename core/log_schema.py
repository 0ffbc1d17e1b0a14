"""Column names of ``flight.parquet`` (docs/interfaces.md 3.1), built from one table so none is kept twice."""

from __future__ import annotations

from core.params import GAIN_NAMES

STATE_COLUMNS: tuple[str, ...] = (
    "x",
    "y",
    "z",
    "gamma_x",
    "gamma_y",
    "dx",
    "dy",
    "dz",
    "dgamma_x",
    "dgamma_y",
)
TARGET_COLUMNS: tuple[str, ...] = ("x_d", "y_d", "z_d")
FORCE_COLUMNS: tuple[str, ...] = ("f_x", "f_y", "f_z")
ESTIMATE_COLUMNS: tuple[str, ...] = ("mp_hat", "cx_hat", "cy_hat", "cz_hat")
GAIN_COLUMNS: tuple[str, ...] = tuple(f"gain_{n}" for n in GAIN_NAMES)
TRUE_COLUMNS: tuple[str, ...] = (*(f"true_{c}" for c in STATE_COLUMNS), "true_m_p")
#: After the ``true_*`` columns of a simulated flight: the cable tension the model needs (N, float64; the
#: rigid cable's may be negative) and whether the cable is slack (bool; rigid: the tension is negative).
CABLE_COLUMNS: tuple[str, ...] = ("tension", "slack")

#: Numeric columns of every log, in order; ``mode`` (a string) follows them.
NUMERIC_COLUMNS: tuple[str, ...] = (
    "t",
    *STATE_COLUMNS,
    *TARGET_COLUMNS,
    *FORCE_COLUMNS,
    *ESTIMATE_COLUMNS,
    *GAIN_COLUMNS,
)
REQUIRED_COLUMNS: tuple[str, ...] = (*NUMERIC_COLUMNS, "mode")
#: Columns that hold one value for long runs of ticks (gains, targets, the mode, the true payload mass, the
#: slack flag): Parquet's dictionary encoding shrinks them; on the float signals it only costs time.
DICTIONARY_COLUMNS: tuple[str, ...] = (*TARGET_COLUMNS, *GAIN_COLUMNS, "mode", "true_m_p", "slack", "leg")
#: The supervision's modes, then the phases of a mission (``core.phases``) that are modes of their own.
MODES: tuple[str, ...] = (
    "idle", "track", "degraded", "hold", "land", "kill", "ground", "takeoff", "lift", "setdown", "offset", "landing",
)  # fmt: skip
#: The leg of a mission each tick flies (1-based; 0: none), after every other column of the log.
LEG_COLUMN = "leg"
METADATA_KEY = "swingfree"
LOG_VERSION = 1
