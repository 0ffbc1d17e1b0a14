"""Open-loop replay: the control law on a flight's recorded measurements, tick by tick, against its forces.

Each tick gets what the law saw in flight, all from the log: the measurement (``x ... dgamma_y``), the
target (``x_d, y_d, z_d``), the gains in force (``gain_*``) and the mode (``mode``). The adaptive law's state
starts from the first tick's recorded estimates (``mp_hat, cx_hat, cy_hat, cz_hat`` are logged before the
tick's update). The force then goes through what the flight's driver did with it:

- a supervised flight (the station: ``fly`` under ``scenario.limits=vehicle``, zenoh, MAVLink; metadata
  ``live.settings``): ``track`` flies the law, ``degraded`` the law without the swing terms, each through
  ``core.command.limit_force`` with the station's limits (``LiveSettings.loop_config``). The law is not run
  in the other modes (``hold``, ``land``, ``idle``, ``kill`` command other forces), and those ticks are
  counted, not compared;
- the bare loop (``fly_sim``): the law's force, through the vehicle's tilt and thrust limits
  (``core.attitude.attitude_from_force``) under ``scenario.limits=vehicle``.

Tick length: a supervised loop steps the law by the time since its previous tick, clamped to [0, 0.1] s,
which is the difference of consecutive ``t`` to rounding (about 1e-14 s; forces move by far less than
1e-9 N). Only the first tick's step is unknown (its previous tick was not recorded), so the law's state at
the second tick is taken from that tick's recorded estimates. The bare loop steps by ``1 / control_rate``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from app.errors import LogError
from app.recording.logfile import FlightLog
from app.replay.closed_loop import recorded_scenario, recorded_settings
from core.attitude import attitude_from_force
from core.command import limit_force
from core.controllers.adaptive import AdaptiveController, AdaptiveState
from core.controllers.base import Controller, Measurement
from core.engine import CONTROLLERS, controller_for, vehicle_limits
from core.log_schema import ESTIMATE_COLUMNS, FORCE_COLUMNS, GAIN_COLUMNS, STATE_COLUMNS, TARGET_COLUMNS
from core.loop import without_swing
from core.params import GAIN_NAMES, Gains, ParameterError, with_values
from core.scenarios import apply_overrides

LAW_MODES = ("track", "degraded")
MAX_STEP_S = 0.1  # core.loop's supervised loops clamp the step to [0, 0.1] s


@dataclass(frozen=True, slots=True)
class OpenLoopResult:
    """``ticks`` compared; ``max_force_diff`` the largest ``|f_replayed - f_recorded|`` component (N);
    ``rms_force_diff`` per axis (N); ``max_at_t`` the time of the largest (s); ``skipped`` ticks by mode
    in which the law did not fly; ``forces`` the replayed forces (N, NaN where skipped)."""

    ticks: int
    max_force_diff: float
    rms_force_diff: dict[str, float]
    max_at_t: float | None
    skipped: dict[str, int]
    forces: np.ndarray


def _gains_per_tick(gain_rows: np.ndarray, changes: Mapping[str, object]) -> list[Gains]:
    """The ``Gains`` of every tick (one object per distinct row), ``changes`` applied to each."""
    out: list[Gains] = []
    last: tuple[float, ...] | None = None
    current = Gains()
    for row in gain_rows:
        key = tuple(float(v) for v in row)
        if key != last:
            # The recorded values were in force; only the changes asked for are checked again.
            current = dataclasses.replace(Gains(), **dict(zip(GAIN_NAMES, key, strict=True)))
            current = with_values(current, dict(changes))
            last = key
        out.append(current)
    return out


def open_loop(
    log: FlightLog, overrides: Mapping[str, object] | None = None, controller: str | None = None
) -> OpenLoopResult:
    """Run the law on ``log``'s measurements (with ``overrides``: ``gains.*`` only; another ``controller``)."""
    meta = log.metadata
    name = controller or str(meta.get("controller", "adaptive"))
    if name not in CONTROLLERS:
        raise ParameterError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    changes: dict[str, object] = {}
    for key, value in (overrides or {}).items():
        section, _, gain = str(key).partition(".")
        if section != "gains" or gain not in GAIN_NAMES:
            raise ParameterError(f"--open-loop changes gains only (gains.NAME=VALUE), not {key!r}")
        changes[gain] = float(value) if isinstance(value, int | float) else _number(key, value)
    sc = recorded_scenario(meta)
    sc = apply_overrides(sc, {})
    law = cast(Controller[Any], controller_for(sc, name))  # either law, through the one protocol
    frame = log.frame
    missing = [c for c in (*STATE_COLUMNS, *TARGET_COLUMNS, *FORCE_COLUMNS, *GAIN_COLUMNS) if c not in frame]
    if missing:
        raise LogError(f"{log.path}: missing columns {', '.join(missing[:4])}")
    n = len(frame)
    t = frame["t"].to_numpy(dtype=float)
    state_cols = frame[list(STATE_COLUMNS)].to_numpy(dtype=float)
    targets = frame[list(TARGET_COLUMNS)].to_numpy(dtype=float)
    recorded = frame[list(FORCE_COLUMNS)].to_numpy(dtype=float)
    estimates = frame[list(ESTIMATE_COLUMNS)].to_numpy(dtype=float)
    modes = frame["mode"].astype(str).to_numpy()
    gains = _gains_per_tick(frame[list(GAIN_COLUMNS)].to_numpy(dtype=float), changes)
    settings = recorded_settings(meta)
    supervised = settings is not None
    limits = settings.loop_config(sc).limits if settings is not None else None
    bare_limits = vehicle_limits(sc) if not supervised and sc.limits == "vehicle" else None
    if supervised:
        steps = np.minimum(np.maximum(np.diff(t, prepend=math.nan), 0.0), MAX_STEP_S)
    else:
        steps = np.full(n, 1.0 / sc.control_rate)

    def seeded(i: int) -> Any:
        if isinstance(law, AdaptiveController) and np.isfinite(estimates[i]).all():
            return AdaptiveState(*(float(v) for v in estimates[i]))
        return law.initial_state()

    cstate = seeded(0)
    forces = np.full((n, 3), math.nan)
    skipped: dict[str, int] = {}
    for i in range(n):
        if i == 1 and supervised:
            cstate = seeded(1)  # the first tick's step length is unknown: its result is the recorded one
        mode = modes[i]
        if supervised and mode not in LAW_MODES:
            skipped[mode] = skipped.get(mode, 0) + 1
            continue
        s = state_cols[i]
        meas = Measurement(tuple(s[:5]), tuple(s[5:]))  # type: ignore[arg-type]
        if mode == "degraded" and supervised:
            meas = without_swing(meas)
        step = float(steps[i]) if math.isfinite(steps[i]) else 0.0
        target = (float(targets[i, 0]), float(targets[i, 1]), float(targets[i, 2]))
        out, new_state = law.step(cstate, meas, target, gains[i], step)
        force = out.force
        if not all(map(math.isfinite, force)):
            skipped["not finite"] = skipped.get("not finite", 0) + 1  # the loop sent the hold force
            continue
        cstate = new_state
        if limits is not None:
            force = limit_force(force, limits)
        elif bare_limits is not None:
            sp = attitude_from_force(force, 0.0, bare_limits)
            if sp.valid:
                force = sp.force
        forces[i] = force
    compared = np.isfinite(forces).all(axis=1)
    diff = np.abs(forces[compared] - recorded[compared])
    ticks = int(compared.sum())
    if ticks == 0:
        raise LogError(f"{log.path}: the law flew no tick of this flight (modes: {dict(skipped)})")
    worst = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return OpenLoopResult(
        ticks=ticks,
        max_force_diff=float(diff.max()),
        rms_force_diff={c: float(np.sqrt(np.mean(diff[:, j] ** 2))) for j, c in enumerate(FORCE_COLUMNS)},
        max_at_t=float(t[compared][worst[0]]),
        skipped=skipped,
        forces=forces,
    )


def _number(key: str, value: object) -> float:
    try:
        v = float(str(value))
    except ValueError:
        raise ParameterError(f"{key} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{key} must be finite, got {value!r}")
    return v
