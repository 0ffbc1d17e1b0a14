"""One control tick as a pure function, shared by the simulated and the live loop.

The drivers in ``app/`` decide where the measurement comes from (the simulated plant, or mocap over zenoh)
and where the force goes; everything in between (mode logic, the control law, the command) is here, so the
same code flies in both. Positions in m (world frame, z up), angles in rad, forces in N, times in s.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from core.controllers.base import Controller, ControlOutput, Measurement, Vec3
from core.params import Gains


@dataclass(frozen=True, slots=True)
class LoopState:
    """Everything the loop carries from one tick to the next.

    ``controller_state`` is the law's own state (adaptive estimates, or None for the LQR); ``gains`` and
    ``target`` are the values in force; ``mode`` is one of ``core.log_schema.MODES``.
    """

    controller_state: Any
    gains: Gains
    target: Vec3
    mode: str = "track"


@dataclass(frozen=True, slots=True)
class LoopInput:
    """What arrives for one tick: loop time ``t`` (s) and the measurement the controller acts on."""

    t: float
    meas: Measurement


@dataclass(frozen=True, slots=True)
class LoopOutput:
    """The commanded world force (N), the mode it was computed in and the controller's full output."""

    force: Vec3
    mode: str
    control: ControlOutput


def initial_loop_state(
    controller: Controller[Any], gains: Gains, target: Vec3, mode: str = "track"
) -> LoopState:
    """The state at the start of a flight."""
    return LoopState(controller_state=controller.initial_state(), gains=gains, target=target, mode=mode)


def loop_step(
    controller: Controller[Any], state: LoopState, inp: LoopInput, dt: float
) -> tuple[LoopOutput, LoopState]:
    """One tick: the control law on ``inp.meas`` with the gains and target in ``state``."""
    out, cstate = controller.step(state.controller_state, inp.meas, state.target, state.gains, dt)
    new_state = dataclasses.replace(state, controller_state=cstate)
    return LoopOutput(force=out.force, mode=state.mode, control=out), new_state
