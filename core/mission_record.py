"""A mission as the compiled station flies it: its record (``core.kernels.mission.M_*``) and the per-leg
columns of a batch summary (``core.kernels.mission_tick.MO_*``).

``mission_record`` packs ``core.phases.PhaseConfig``, the take-off, the set-down and every leg with the full
gains row in force from its start (``core.mission.leg_gains`` applied in order, as ``core.loop`` applies
them). ``mission_columns`` names what ``core.engine.run_batch`` adds to its summary for missions:

* ``mission.done`` (bool) the mission ended (landed, or its last leg held) before the duration;
* ``mission.failsafes``: entries into degraded, hold or land; ``mission.failsafes_lift``: those during the
  take-off or the lift; ``mission.failsafes_setdown``: during the set-down, offset or landing;
* ``mission.legs``: the legs started; ``mission.t_done`` (s, flight time; NaN: not done);
* ``leg<k>.T_a.<axis>``, ``leg<k>.sigma_d.<axis>``, ``leg<k>.M_r.<axis>`` for leg ``k`` (1-based) and every
  axis of ``core.metrics.AXES``: ``core.metrics.leg_metrics`` of that leg (s; m or degrees), NaN where the
  leg did not settle or was not flown.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from core.kernels import mission as km
from core.kernels import mission_tick as mt
from core.kernels.layout import N_GAINS, gain_record
from core.metrics import AXES
from core.mission import Mission, leg_gains
from core.params import Gains
from core.phases import PhaseConfig

Array = NDArray[np.float64]

_PHASE_FIELDS = (
    "ground_z", "cable_length", "m_q", "m_p", "g", "climb_mps", "lift_mps", "descend_mps", "final_mps",
    "final_height_m", "lift_swing_rad", "taut_fraction", "lift_margin_m", "rest_m", "rest_s",
    "clearance_fraction", "offset_fraction", "touchdown_speed", "touchdown_s", "arrive_m", "speed_tau_s", "kp",
    "kd", "swing_damping",
)  # fmt: skip
assert len(_PHASE_FIELDS) == km.N_PHASE_CONFIG and _PHASE_FIELDS[km.PC_SWING_DAMPING] == "swing_damping"


def mission_width(mission: Mission | None) -> int:
    """The length of the record of ``mission`` (0: none)."""
    return 0 if mission is None else km.leg_offset(len(mission.legs))


def mission_record(mission: Mission, phases: PhaseConfig, gains: Gains) -> Array:
    """The flat record (``M_*``) of ``mission`` flown under ``phases`` from ``gains``."""
    m = np.zeros(mission_width(mission))
    for j, name in enumerate(_PHASE_FIELDS):
        m[j] = getattr(phases, name)
    if mission.takeoff is not None:
        m[km.M_TAKEOFF_ON] = 1.0
        m[km.M_HOVER : km.M_HOVER + 3] = mission.takeoff.hover
        m[km.M_AT_S] = mission.takeoff.at_s
    if mission.setdown is not None:
        m[km.M_SETDOWN_ON] = 1.0
        m[km.M_POINT : km.M_POINT + 2] = mission.setdown.point
    m[km.M_N_LEGS] = len(mission.legs)
    g = gains
    for k, leg in enumerate(mission.legs):
        o = km.leg_offset(k)
        g = leg_gains(g, leg)
        m[o + km.L_TARGET : o + km.L_TARGET + 3] = leg.target
        m[o + km.L_HOLD] = leg.hold_s
        if leg.speed_mps is not None:
            m[o + km.L_SPEED_ON], m[o + km.L_SPEED] = 1.0, leg.speed_mps
        m[o + km.L_GAINS : o + km.L_GAINS + N_GAINS] = gain_record(g)
    return m


_HEAD = (
    ("mission.done", mt.MO_DONE),
    ("mission.t_done", mt.MO_DONE_T),
    ("mission.failsafes", mt.MO_FAILSAFES),
    ("mission.failsafes_lift", mt.MO_FAILSAFES_LIFT),
    ("mission.failsafes_setdown", mt.MO_FAILSAFES_SETDOWN),
    ("mission.legs", mt.MO_LEGS_STARTED),
)
_PER_LEG = (("T_a", mt.LO_T_A), ("sigma_d", mt.LO_SIGMA_D), ("M_r", mt.LO_M_R))


def mission_column_names(n_legs: int) -> tuple[str, ...]:
    """The names of ``mission_columns`` for ``n_legs`` legs, in order."""
    legs = (f"leg{k + 1}.{key}.{axis}" for k in range(n_legs) for key, _ in _PER_LEG for axis in AXES)
    return (*(name for name, _ in _HEAD), *legs)


def mission_columns(out: Array, flies: NDArray[np.bool_], n_legs: int) -> dict[str, np.ndarray]:
    """The summary columns (the module docstring) of the mission outputs ``out`` (one row per flight;
    ``flies``: the row flew a mission; the others get NaN, ``mission.done`` False)."""
    cols: dict[str, np.ndarray] = {}
    nan = np.full(out.shape[0], math.nan)
    for name, j in _HEAD:
        col = np.where(flies, out[:, j], math.nan) if out.shape[1] else nan.copy()
        cols[name] = col == 1.0 if name == "mission.done" else col
    for k in range(n_legs):
        o = mt.MO_LEGS + mt.N_LEG_OUT * k
        for key, base in _PER_LEG:
            for a, axis in enumerate(AXES):
                cols[f"leg{k + 1}.{key}.{axis}"] = np.where(flies, out[:, o + base + a], math.nan)
    return cols


def leg_rows(out: Array, n_legs: int) -> list[dict[str, object]]:
    """One flight's per-leg metrics as plain values (None for NaN): ``leg``, ``t_start``, ``t_end`` and
    ``axes`` (``axis: {T_a, sigma_d, M_r}``), for the legs it flew."""

    def value(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None

    rows: list[dict[str, object]] = []
    for k in range(n_legs):
        o = mt.MO_LEGS + mt.N_LEG_OUT * k
        if not math.isfinite(out[o + mt.LO_T_START]):
            continue
        axes = {
            axis: {key: value(out[o + base + a]) for key, base in _PER_LEG} for a, axis in enumerate(AXES)
        }
        rows.append(
            {"leg": k + 1, "t_start": out[o + mt.LO_T_START], "t_end": out[o + mt.LO_T_END], "axes": axes}
        )
    return rows


def mission_outcome(out: Array, n_legs: int) -> dict[str, object]:
    """One flight's outcome (``core.engine.FlightArrays.mission``): the ``mission.*`` values without the
    prefix (None for NaN) and ``legs_flown``, each leg's metrics (``leg_rows``)."""
    cols = mission_columns(out[None, :], np.array([True]), 0)
    head: dict[str, object] = {}
    for name, col in cols.items():
        v = col[0].item()
        head[name.removeprefix("mission.")] = None if isinstance(v, float) and not math.isfinite(v) else v
    head["legs_flown"] = leg_rows(out, n_legs)
    return head
