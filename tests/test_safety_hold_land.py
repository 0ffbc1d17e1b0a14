"""Closed-loop hold and land (core.loop) flown on the simulated plant by the station, physics checked."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from app.recording.recorder import FlightRecorder
from app.station.settings import LiveSettings
from app.station.sim_port import SimStation
from core.command import CommandLimits
from core.controllers.base import Measurement
from core.engine import Supervision
from core.loop import LoopConfig, hold_force, land_setpoint
from core.safety import SafetyConfig
from core.scenarios import case

TARGET = case(1).target


def _fly(
    settings: LiveSettings, seconds: float, gamma0_deg: float = 0.0, land_at: float | None = None
) -> pd.DataFrame:
    """Case 1 started at its target with the payload swung out by ``gamma0_deg``; the station flies it."""
    sc = dataclasses.replace(case(1), q0=(*TARGET, math.radians(gamma0_deg), 0.0), duration=seconds)
    rec = FlightRecorder(with_truth=True)
    sim = SimStation(sc, "adaptive", settings, rec)
    dt = 1.0 / sc.control_rate
    for i in range(round(seconds * sc.control_rate) + 1):
        if land_at is not None and abs(i * dt - land_at) < dt / 2:
            sim.station.land()
        sim.measure_and_step(i * dt)
        sim.actuate(dt)
    return rec.frame()


def test_hold_keeps_the_quad_near_where_it_began_and_damps_the_swing() -> None:
    # A swing beyond the 60 deg limit: hold at once; resume only on the operator's word, never land.
    settings = LiveSettings(
        supervision=Supervision(safety=SafetyConfig(resume="confirm", violation_land_s=1e6))
    )
    df = _fly(settings, 20.0, gamma0_deg=65.0)
    assert (df["mode"] == "hold").all()
    start = np.array(TARGET)
    pos = df[["true_x", "true_y", "true_z"]].to_numpy()
    radius = np.linalg.norm(pos - start, axis=1).max()
    assert radius < 0.35, radius  # within 0.35 m of where the hold began, with a 65 deg swing to absorb
    swing = np.degrees(np.abs(df["true_gamma_x"].to_numpy()))
    t = df["t"].to_numpy()
    first, last = swing[t < 2.0].max(), swing[t > 17.0].max()
    assert first > 60.0 and last < first / 4, (first, last)
    # Without the swing damping the same hold leaves the swing almost untouched: the term is what damps it.
    undamped = dataclasses.replace(settings)
    df0 = _fly_without_damping(undamped, 20.0)
    swing0 = np.degrees(np.abs(df0["true_gamma_x"].to_numpy()))
    assert swing0[df0["t"].to_numpy() > 17.0].max() > 2 * last


def _fly_without_damping(settings: LiveSettings, seconds: float) -> pd.DataFrame:
    from app.station import settings as settings_module

    original = settings_module.LiveSettings.loop_config

    def no_damping(self: LiveSettings, sc: object) -> LoopConfig:
        return dataclasses.replace(original(self, sc), swing_damping=0.0)  # type: ignore[arg-type]

    settings_module.LiveSettings.loop_config = no_damping  # type: ignore[method-assign]
    try:
        return _fly(settings, seconds, gamma0_deg=65.0)
    finally:
        settings_module.LiveSettings.loop_config = original  # type: ignore[method-assign]


@pytest.mark.parametrize("speed", [0.3, 0.15])
def test_land_descends_no_faster_than_the_limit_then_cuts_thrust(speed: float) -> None:
    ground = TARGET[2] - 0.6
    settings = LiveSettings(supervision=Supervision(ground_z=ground, land_speed=speed))
    df = _fly(settings, 3.0 + 0.6 / speed + 3.0, land_at=3.0)
    landing = df[df["mode"] == "land"]
    assert landing["t"].iloc[0] == pytest.approx(3.0, abs=2e-3)
    assert (df.loc[df["t"] < 2.99, "mode"] == "track").all()
    assert (df.loc[df["t"] >= 3.0, "mode"] == "land").all()  # latched
    cut = landing.index[(landing["f_z"] == 0.0).to_numpy()]
    assert len(cut), "the thrust was never cut"
    assert df.loc[cut[0], "true_z"] - ground <= 0.05 + 1e-9
    assert (df.loc[cut[0] :, "f_z"] == 0.0).all()  # cut for good (the simulated plant has no floor)
    descent = landing.loc[: cut[0] - 1]
    dz = descent["true_dz"].to_numpy()
    assert dz.min() >= -speed * 1.01, dz.min()  # never faster than the limit (1 % for the payload's pull)
    assert dz.min() < -0.8 * speed  # and it does descend at about that speed (drag takes a little)
    assert descent["true_z"].iloc[0] - descent["true_z"].min() >= 0.5


def test_land_setpoint_stops_at_the_ground_and_detects_a_floor_above_it() -> None:
    cfg = LoopConfig.for_plant(1.0, 0.1, 9.81, ground_z=0.0, land_speed=0.3)
    sp, down = land_setpoint((0.0, 0.0, 0.02), (0.0, 0.0, 0.5), -0.3, False, cfg, 0.1)
    assert sp[2] == 0.0 and not down
    _, down = land_setpoint((0.0, 0.0, 0.0), (0.0, 0.0, 0.04), 0.0, False, cfg, 0.01)
    assert down
    # Standing on a floor 0.5 m above ground_z, the setpoint 0.3 m below and no motion: touched down.
    _, down = land_setpoint((0.0, 0.0, 0.2), (0.0, 0.0, 0.5), 0.0, False, cfg, 0.01)
    assert down


def test_hold_force_is_the_weight_at_rest_on_the_setpoint_and_finite_always() -> None:
    cfg = LoopConfig(m_q=1.0, g=9.81, m_p_nominal=0.1, limits=CommandLimits(total_mass=1.1, g=9.81))
    at_rest = Measurement((1.0, 2.0, 3.0, 0.0, 0.0), (0.0,) * 5)
    assert hold_force(cfg, at_rest, (1.0, 2.0, 3.0), 10.791, False) == (0.0, 0.0, 10.791)
    broken = Measurement((math.nan,) * 5, (0.0,) * 5)
    assert hold_force(cfg, broken, (1.0, 2.0, 3.0), 10.791, False) == (0.0, 0.0, 10.791)
