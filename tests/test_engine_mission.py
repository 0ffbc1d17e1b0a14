"""Missions in the compiled engine: a flight in legs and phases, floor to floor, is flown by
``core.kernels.station_flight`` (with ``core.kernels.mission``, the twin of ``core.phases``) exactly as the
Python station flies it (``app.station.sim_port.fly_supervised``): the same modes tick for tick, the same legs,
the states to 1e-9, the same end; a batch of missions equals its single flights; ``sweep --mission`` and
``tune --mission`` run end to end."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_process import run_cli

from app.config import with_mission
from app.recording.recorder import FlightRecorder
from app.station.settings import LiveSettings
from app.station.sim_port import fly_supervised
from core.engine import FlightSpec, run_batch, run_flight
from core.log_schema import FORCE_COLUMNS, STATE_COLUMNS
from core.metrics import AXES, compute_metrics, leg_metrics
from core.mission import FLOOR_MISSION, Leg, Mission
from core.scenarios import NAMED_CASES, Scenario, apply_overrides

FLOOR = NAMED_CASES["floor"]
#: A shorter floor-to-floor mission: take off, one leg with a gain change, a moving leg, set down, land.
SHORT = dataclasses.replace(
    FLOOR_MISSION,
    name="short",
    legs=(
        Leg(target=(0.5, -1.0, -1.7), hold_s=8.0, gains=(("k_dgx", 1.5),)),
        Leg(target=(-0.5, -1.0, -1.7), hold_s=6.0, speed_mps=0.4),
    ),
)
MISSION_FILE = """
[takeoff]
hover = [-0.5, 1.5, -1.6]
at_s = 0.5

[[leg]]
target = [0.5, -1.0, -1.7]
hold_s = 6.0

[setdown]
point = [1.0, 1.5]
"""


def short(sc: Scenario, mission: Mission = SHORT, **overrides: object) -> Scenario:
    return with_mission(apply_overrides(sc, dict(overrides)), mission, 120.0)


def station(sc: Scenario, controller: str = "adaptive") -> tuple[dict[str, np.ndarray], list[str]]:
    frame = fly_supervised(sc, controller, LiveSettings(), FlightRecorder(with_truth=True)).recorder.frame()
    return {name: frame[name].to_numpy() for name in frame.columns if name != "mode"}, list(frame["mode"])


def assert_same_flight(sc: Scenario, controller: str = "adaptive") -> None:
    cols, modes = station(sc, controller)
    a = run_flight(FlightSpec(sc, controller, station=True))
    assert a.modes is not None and a.leg is not None and a.mission is not None
    assert list(a.modes) == modes  # tick for tick, the same end
    assert np.array_equal(a.leg, cols["leg"])
    assert np.max(np.abs(a.t - cols["t"])) <= 1e-12
    state = np.column_stack([cols[name] for name in STATE_COLUMNS])
    assert np.max(np.abs(np.hstack([a.q, a.dq]) - state)) <= 1e-9
    force = np.column_stack([cols[name] for name in FORCE_COLUMNS])
    assert np.max(np.abs(a.force - force)) <= 1e-7  # N: the law amplifies the state's last bits
    assert np.max(np.abs(a.target - np.column_stack([cols[c] for c in ("x_d", "y_d", "z_d")]))) <= 1e-9
    # Every phase flown, floor to floor, and the mission done.
    assert {"ground", "takeoff", "lift", "track", "setdown", "offset", "landing"} <= set(modes)
    assert a.mission["done"] is True and modes[-1] == "ground"
    # The per-leg metrics are core.metrics.leg_metrics of the station's log; the whole flight's its metrics.
    legs = leg_metrics(cols)
    flown = a.mission["legs_flown"]
    assert isinstance(flown, list) and [e["leg"] for e in flown] == [e["leg"] for e in legs]
    for got, want in zip(flown, legs, strict=True):
        for axis in AXES:
            for key in ("T_a", "sigma_d", "M_r"):
                w, g = want["axes"][axis][key], got["axes"][axis][key]
                assert (w is None and g is None) or abs(g - w) <= 1e-9 * max(1.0, abs(w)), (axis, key)
    ref = compute_metrics(cols, t0=sc.t0)
    for axis in AXES:
        w, g = ref["axes"][axis]["T_a"], a.summary[f"T_a.{axis}"]
        assert (w is None and g is None) or abs(g - w) <= 1e-9 * max(1.0, abs(w)), axis  # type: ignore[operator]


def test_the_floor_mission_flies_as_the_station_flies_it() -> None:
    assert_same_flight(FLOOR)


def test_a_mission_with_gain_changes_and_a_moving_leg_on_the_attitude_plant_in_wind() -> None:
    sc = short(
        FLOOR,
        **{"scenario.plant_model": "attitude", "scenario.wind": "0.4,0.2,0", "scenario.turbulence": "light"},
    )
    assert_same_flight(sc)


def test_the_lqr_flies_a_mission_as_the_station_does() -> None:
    assert_same_flight(short(FLOOR), "lqr")


def test_a_batch_of_missions_equals_its_single_flights_and_plain_rows_stay_plain() -> None:
    specs = [
        FlightSpec(FLOOR, "adaptive", station=True),
        FlightSpec(short(FLOOR), "adaptive", seed=2, station=True),
        FlightSpec(short(FLOOR, **{"scenario.wind": "0.5,0,0"}), "adaptive", seed=3, station=True),
        FlightSpec(
            apply_overrides(NAMED_CASES["slack"], {"scenario.duration": 5.0}), "adaptive", station=True
        ),
    ]
    one, two = run_batch(specs, threads=1), run_batch(specs, threads=2)
    for name, col in one.columns.items():
        np.testing.assert_array_equal(col, two.columns[name], err_msg=name)
    for i, spec in enumerate(specs):
        alone = run_batch([spec])
        for name, col in alone.columns.items():
            np.testing.assert_array_equal(one.columns[name][i], col[0], err_msg=f"{name} flight {i}")
    # The batch's leg columns are the single flight's outcome.
    for i in range(3):
        flight = run_flight(specs[i])
        assert flight.mission is not None
        assert bool(one.columns["mission.done"][i]) is flight.mission["done"] is True
        assert one.columns["mission.failsafes"][i] == flight.mission["failsafes"] == 0.0
        for entry in flight.mission["legs_flown"]:  # type: ignore[union-attr]
            for axis in ("gamma_x", "gamma_y"):
                got = one.columns[f"leg{entry['leg']}.T_a.{axis}"][i]
                want = entry["axes"][axis]["T_a"]
                assert (want is None and np.isnan(got)) or got == want
    assert np.isnan(one.columns["leg1.T_a.gamma_x"][3]) and not one.columns["mission.done"][3]
    # Without a mission in the batch, no mission columns.
    plain = run_batch([specs[3]])
    assert not any(name.startswith(("mission.", "leg")) for name in plain.columns)


def test_sweep_and_tune_fly_a_mission_file_through_the_cli(tmp_path: Path) -> None:
    mission = tmp_path / "m.toml"
    mission.write_text(MISSION_FILE)
    out = tmp_path / "sweep"
    r = run_cli(
        "sweep", "--case", "floor", "--mission", str(mission), "--vary", "gains.k_dgx=0.5,1.0",
        "--out", str(out), "--no-report", cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    table = pq.read_table(out / "sweep.parquet").to_pydict()
    assert table["mission.done"] == [True, True]
    assert all(v is not None for v in table["leg1.T_a.x"])
    assert json.loads((out / "sweep.json").read_text())["mission"]["legs"][0]["hold_s"] == 6.0
    tune_out = tmp_path / "tune"
    r = run_cli(
        "tune", "--case", "floor", "--mission", str(mission), "--samples", "1", "--trials", "8",
        "--popsize", "4", "--out", str(tune_out), cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    info = json.loads((tune_out / "tune.json").read_text())
    assert info["mission"]["name"] == "m" and set(info["mission_legs"]) == {"paper", "tuned"}
    assert (tune_out / "tuned.toml").exists()


@pytest.mark.parametrize("bad", ["scenario.limits=paper"])
def test_a_mission_needs_the_station(bad: str) -> None:
    from core.params import ParameterError

    key, value = bad.split("=")
    with pytest.raises(ParameterError, match="limits=vehicle"):
        run_flight(FlightSpec(apply_overrides(FLOOR, {key: value}), "adaptive"))
