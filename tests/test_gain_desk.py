"""The station's gain desk (app.station.gain_desk) in flights on the simulated plant, in simulated time: a
change the guard refuses never flies; a change it accepts is watched, and reverted when the plant is not
the one the guard believes in; a sound change on a plant that differs (or with noisy mocap) stays."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from app.recording.recorder import FlightRecorder
from app.station.settings import LiveSettings
from app.station.sim_port import SimStation
from app.station.station import Station
from core.params import with_values
from core.scenarios import Scenario, apply_overrides, case

TUNED = tomllib.loads((Path(__file__).parents[1] / "docs" / "tuned-gains.toml").read_text())["gains"]


def tuned_case1(duration: float = 14.0, **overrides: object) -> Scenario:
    sc = case(1)
    sc = dataclasses.replace(sc, gains=with_values(sc.gains, TUNED), duration=duration)
    return apply_overrides(sc, dict(overrides)) if overrides else sc


def fly_with_change(
    sc: Scenario,
    changes: Mapping[str, float],
    at: float,
    settings: LiveSettings,
    mocap: bool = False,
    plant_only: Mapping[str, float] | None = None,
) -> tuple[Station, pd.DataFrame, list[dict]]:
    """Fly ``sc`` on the simulated plant (``plant_only``: changed in the plant, not in the configuration
    the station and its guard believe), asking for ``changes`` at flight time ``at`` (s)."""
    rec = FlightRecorder(with_truth=True)
    sim = SimStation(sc, "adaptive", settings, rec, mocap=mocap)
    if plant_only:
        sim.port.set_plant(with_values(sc.plant, dict(plant_only)))
    dt = 1.0 / sc.control_rate
    asked = False
    for i in range(round(sc.duration * sc.control_rate)):
        tick = sim.measure_and_step(i * dt)
        if not asked and tick is not None and tick.t >= at:
            sim.station.set_gains(changes, "test")
            asked = True
        sim.actuate(dt)
    return sim.station, rec.frame(), list(rec.events)


def kinds(events: list[dict]) -> list[str]:
    return [e["kind"] for e in events]


def test_k_py_10_on_the_tuned_gains_is_refused_and_never_flies() -> None:
    sc = tuned_case1(10.0)
    station, df, events = fly_with_change(sc, {"k_py": 10.0}, 5.0, LiveSettings())
    assert station.gain_decision is not None and station.gain_decision.outcome == "refused"
    assert "unstable" in station.gain_decision.reason
    refused = [e for e in events if e["kind"] == "gain_refused"]
    assert len(refused) == 1 and refused[0]["details"]["changes"] == {"k_py": 10.0}
    assert "gain_change" not in kinds(events)
    assert set(df["gain_k_py"]) == {TUNED["k_py"]} and set(df["mode"]) == {"track"}
    assert station.counters["gains_refused"] == 1 and station.counters["gains_changes"] == 0


def test_a_change_the_believed_plant_takes_but_the_real_one_does_not_is_reverted(tmp_path: Path) -> None:
    # The guard believes the point plant (the paper's Remark 3: the force at once); the vehicle has an
    # attitude loop 50 ms slow. Tightening the x and y overshoot bounds to 3 cm makes the barrier a stiff
    # spring: the point plant takes it, the lagging attitude loop does not.
    belief = tmp_path / "plant.toml"
    belief.write_text('[scenario]\nplant_model = "point"\n')
    settings = LiveSettings.from_table({"gain_belief": str(belief)})
    sc = tuned_case1(14.0, **{"scenario.plant_model": "attitude", "scenario.attitude_tau": 0.05})
    at = 9.0  # settled at the target (inside the 3 cm bounds), as an operator tightening them would be
    station, df, events = fly_with_change(sc, {"eps_x": 0.03, "eps_y": 0.03}, at, settings)
    revert = [e for e in events if e["kind"] == "gain_revert"]
    assert len(revert) == 1, kinds(events)
    t_revert = revert[0]["t"]
    assert at < t_revert < at + settings.gain_watch_s
    assert station.gain_decision is not None and station.gain_decision.outcome == "reverted"
    after = df[df["t"] > t_revert + 0.01]
    assert set(after["gain_eps_x"]) == {1.5} and set(df["mode"]) == {"track"}  # no failsafe acted
    swing = np.degrees(np.abs(df[["gamma_x", "gamma_y"]].to_numpy())).max()
    assert swing < math.degrees(settings.supervision.safety.swing_limit_rad)
    # the same change on the plant the guard believes in flies its watch and stays
    sc_point = tuned_case1(14.0)
    station, df, events = fly_with_change(sc_point, {"eps_x": 0.03, "eps_y": 0.03}, at, settings)
    assert "gain_revert" not in kinds(events) and "gain_confirmed" in kinds(events)
    assert df["gain_eps_x"].iloc[-1] == 0.03
    assert station.gain_sets.sets["last good"]["eps_x"] == 0.03


def test_a_sound_change_on_a_heavier_payload_and_with_noisy_mocap_is_kept() -> None:
    # The plant's payload is twice what the guard believes; mocap adds 2 mm noise and 10 ms latency. A
    # change applied in the middle of the first step's swing is watched against its prediction and kept.
    settings = LiveSettings()
    heavier = {"m_p": 2 * case(1).plant.m_p}
    for sc, mocap, plant_only in (
        (tuned_case1(8.0), False, heavier),
        (tuned_case1(8.0, **{"scenario.mocap_noise": 0.002, "scenario.mocap_latency": 0.01}), True, None),
    ):
        changes = {"k_dgx": 3.0, "k_dgy": 2.5}
        station, df, events = fly_with_change(sc, changes, 1.5, settings, mocap=mocap, plant_only=plant_only)
        assert station.belief.plant.m_p == case(1).plant.m_p
        if plant_only:
            assert df["true_m_p"].iloc[-1] == heavier["m_p"]
        assert "gain_confirmed" in kinds(events) and "gain_revert" not in kinds(events), kinds(events)
        assert df["gain_k_dgx"].iloc[-1] == 3.0


def test_a_mission_leg_whose_gains_the_guard_refuses_is_refused_before_the_flight(tmp_path: Path) -> None:
    from cli_process import run_cli

    root = Path(__file__).parents[1]
    mission = tmp_path / "m.toml"
    mission.write_text(
        "[[leg]]\ntarget = [0.5, -1.0, -1.7]\nhold_s = 10\n"
        "[[leg]]\ntarget = [0.5, 0.0, -1.7]\nhold_s = 10\ngains = { k_py = 10.0 }\n"
    )
    tuned = str(root / "docs" / "tuned-gains.toml")
    proc = run_cli(
        "fly", "--mission", str(mission), "--config", tuned, "--out", str(tmp_path / "f"), cwd=root
    )
    assert proc.returncode == 2 and not (tmp_path / "f").exists()
    lines = proc.stderr.strip().splitlines()
    assert (
        len(lines) == 1
        and "leg 2's gains are refused by the gain guard" in lines[0]
        and "unstable" in lines[0]
    )
    # the same mission with a sound second leg flies
    mission.write_text(mission.read_text().replace("k_py = 10.0", "k_dgy = 2.0"))
    proc = run_cli(
        "fly",
        "--mission",
        str(mission),
        "--config",
        tuned,
        "--out",
        str(tmp_path / "g"),
        "--no-report",
        cwd=root,
    )
    assert proc.returncode == 0, proc.stderr
