"""The station's compiled steady tick (app.station.steady) against core.loop.loop_step, bit for bit.

Two stations fly the same simulated plant in lockstep, one with the steady kernel and one with every tick
by ``loop_step``: every command, every output, every loop state and every recorded row must be equal, through
faults, failsafes, operator actions and gain and target changes, while the kernel flies most of the ticks.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from app.recording.recorder import FlightRecorder
from app.station.settings import LiveSettings
from app.station.sim_port import SimStation
from core.engine import Supervision
from core.safety import SafetyConfig
from core.scenarios import apply_overrides, case
from transports.codec import encode_cmd

#: (tick, action) of the operator's script: gains and target moved, kill and confirm, land and confirm.
SCRIPT = {
    240: ("gains", {"k_px": 3.0, "k_dgx": 2.5}),
    480: ("target", (0.1, -0.2, -1.5)),
    720: ("kill", None),
    760: ("confirm", None),
    1100: ("land", None),
    1500: ("confirm", None),
}


def _act(sim: SimStation, action: tuple[str, object]) -> None:
    kind, value = action
    station = sim.station
    if kind == "gains":
        station.set_gains(value)  # type: ignore[arg-type]
    elif kind == "target":
        station.set_target(value)  # type: ignore[arg-type]
    else:
        getattr(station, kind)()


def _fly_pair(
    overrides: dict[str, object], controller: str, seconds: float, mocap: bool, settings: LiveSettings
) -> tuple[SimStation, SimStation, pd.DataFrame, pd.DataFrame]:
    sc = dataclasses.replace(apply_overrides(case(1), overrides), duration=seconds)
    recs = (FlightRecorder(with_truth=True), FlightRecorder(with_truth=True))
    fast, slow = (
        SimStation(sc, controller, settings, rec, mocap=mocap, seed=3, steady_kernel=steady)
        for rec, steady in zip(recs, (True, False), strict=True)
    )
    dt = 1.0 / sc.control_rate
    for i in range(round(seconds * sc.control_rate)):
        for sim in (fast, slow):
            if i in SCRIPT:
                _act(sim, SCRIPT[i])
            sim.measure_and_step(i * dt)
        a, b = fast.station.latest, slow.station.latest
        assert a is not None and b is not None
        assert encode_cmd(a.cmd) == encode_cmd(b.cmd), i
        assert a.output == b.output, i
        assert fast.station.loop_state == slow.station.loop_state, i
        for sim in (fast, slow):
            sim.actuate(dt)
    return fast, slow, recs[0].frame(), recs[1].frame()


@pytest.mark.parametrize(
    ("overrides", "controller", "mocap"),
    [
        ({"scenario.limits": "vehicle"}, "adaptive", False),
        ({"scenario.limits": "vehicle"}, "lqr", True),
        (
            {
                "scenario.limits": "vehicle",
                "scenario.mocap_loss": "2:0.5",
                "scenario.payload_loss": "4:0.3",
                "scenario.mocap_noise": 0.002,
                "scenario.mocap_latency": 0.01,
            },
            "adaptive",
            True,
        ),
    ],
    ids=["adaptive-truth", "lqr-mocap", "adaptive-faults"],
)
def test_the_steady_kernel_flies_exactly_as_loop_step(
    overrides: dict[str, object], controller: str, mocap: bool
) -> None:
    fast, slow, df_fast, df_slow = _fly_pair(overrides, controller, 8.0, mocap, LiveSettings())
    pd.testing.assert_frame_equal(df_fast, df_slow, check_exact=True)
    assert fast.station.snapshot_counters() == slow.station.snapshot_counters()
    modes = set(df_fast["mode"])
    assert {"track", "kill", "land"} <= modes, modes  # the script made the failsafes act
    n_ticks = len(df_fast)
    # The kernel flew most ticks; the others (failsafes, operator actions, changes) were loop_step's.
    assert slow.station.steady.ticks == 0
    assert 0.5 * n_ticks < fast.station.steady.ticks < n_ticks, (fast.station.steady.ticks, n_ticks)


def test_a_swing_beyond_the_limit_leaves_the_steady_kernel_for_hold() -> None:
    # Started at rest with a 50 deg swing and a 45 deg limit: the kernel must hand the tick to loop_step,
    # which holds (and resumes once the swing is back inside 40 deg); at 60 deg the kernel flies that swing.
    start = {"scenario.limits": "vehicle", "scenario.gamma_x0": 50.0}  # deg
    tight = LiveSettings(
        supervision=Supervision(safety=SafetyConfig(swing_limit_rad=math.radians(45.0), swing_clear_rad=0.7))
    )
    _fast, _slow, df, _df = _fly_pair(start, "adaptive", 1.0, False, tight)
    assert df["mode"].iloc[1] == "hold"
    wide, _s, df_wide, _ = _fly_pair(start, "adaptive", 1.0, False, LiveSettings())
    tracked = df_wide["mode"].to_numpy() == "track"
    swing = np.degrees(np.abs(df_wide["true_gamma_x"].to_numpy()))
    assert (tracked & (swing > 45.0)).sum() > 10  # the swing the tight limit refused, flown in track
    assert wide.station.steady.ticks > 10
