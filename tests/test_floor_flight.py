"""Floor to floor: the built-in mission (``--case floor``) flown by the station on the simulated plant with a floor,
judged on the plant's true state: the phases in order, a calm lift-off, gentle touchdowns, the vehicle beside
the payload at the end, no failsafe; on the point plant the controller assumes, and on plants it does not (the
attitude lag, wind, mocap noise and latency through the estimator)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_process import run_cli

from app.config import with_mission
from app.recording.recorder import FlightRecorder
from app.station.settings import LiveSettings
from app.station.sim_port import SimStation
from core.mission import parse_mission
from core.scenarios import Scenario, apply_overrides, case

FLOOR = -3.2
L = 1.085
PHASE_ORDER = ["ground", "takeoff", "lift", "track", "setdown", "offset", "landing", "ground"]


@dataclasses.dataclass
class Flown:
    """One flight's ticks: modes, legs, the true quadrotor and payload positions (m) and velocities (m/s)."""

    t: np.ndarray
    modes: list[str]
    legs: np.ndarray
    quad: np.ndarray
    quad_v: np.ndarray
    payload: np.ndarray
    payload_v: np.ndarray
    events: list[dict[str, Any]]


def fly_floor(sc: Scenario, mocap: bool = False) -> Flown:
    """Fly ``sc`` through the station as ``fly_station`` does, reading the plant's true payload every tick."""
    rec = FlightRecorder(with_truth=True)
    sim = SimStation(sc, "adaptive", LiveSettings(), rec, mocap=mocap)
    dt = 1.0 / sc.control_rate
    rows: list[tuple[float, ...]] = []
    modes: list[str] = []
    legs: list[int] = []
    done_at = None
    for i in range(int(sc.duration * sc.control_rate)):
        tick = sim.measure_and_step(i * dt)
        truth = sim.port.truth()[0]
        rows.append((i * dt, *truth.q[:3], *truth.dq[:3], *sim.port.payload_truth()))
        modes.append(tick.output.mode if tick is not None else "idle")
        legs.append(tick.output.leg if tick is not None else 0)
        if sim.station.mission_done:
            done_at = i if done_at is None else done_at
            if i - done_at > 200:
                break
        sim.actuate(dt)
    a = np.array(rows)
    payload_v = np.zeros_like(a[:, 7:10])
    payload_v[1:] = np.diff(a[:, 7:10], axis=0) / dt  # over the tick that ends at each sample
    return Flown(
        a[:, 0], modes, np.array(legs), a[:, 1:4], a[:, 4:7], a[:, 7:10], payload_v, list(rec.events)
    )


def _runs(modes: list[str]) -> list[str]:
    out = [modes[0]]
    for m in modes[1:]:
        if m != out[-1]:
            out.append(m)
    return out


def _touchdown_speed(z: np.ndarray, vz: np.ndarray, start: int) -> float:
    """The vertical speed (m/s) over the tick that first reaches the floor at or after tick ``start``."""
    on = np.flatnonzero(z[start:] <= FLOOR + 1e-9) + start
    assert on.size, "never touched the floor"
    return float(max(abs(vz[on[0] - 1]), abs(vz[on[0]])))


def judge(f: Flown) -> dict[str, float]:
    runs = [m for m in _runs(f.modes) if m != "idle"]
    assert runs == PHASE_ORDER, runs
    failsafes = [e for e in f.events if e["kind"] == "failsafe" and e["details"]["from"] != "idle"]
    assert failsafes == []
    i_lift = next(i for i, m in enumerate(f.modes) if m == "lift")
    off = np.flatnonzero((f.payload[:, 2] > FLOOR + 1e-6) & (np.arange(len(f.t)) >= i_lift))[0]
    r = f.payload[off] - f.quad[off]
    swing = math.degrees(math.acos(min(1.0, -r[2] / np.linalg.norm(r))))
    assert swing <= 10.0
    i_setdown = next(i for i, m in enumerate(f.modes) if m == "setdown")
    payload_down = _touchdown_speed(f.payload[:, 2], f.payload_v[:, 2], i_setdown)
    i_landing = next(i for i, m in enumerate(f.modes) if m == "landing")
    quad_down = _touchdown_speed(f.quad[:, 2], f.quad_v[:, 2], i_landing)
    assert payload_down <= 0.3 and quad_down <= 0.3
    apart = float(np.hypot(*(f.quad[-1, :2] - f.payload[-1, :2])))
    assert apart >= 0.4
    assert f.payload[-1, 2] == pytest.approx(FLOOR) and f.quad[-1, 2] == pytest.approx(FLOOR)
    # the payload lies where it was to be set down (within the hover's settling, a few cm)
    assert np.hypot(f.payload[-1, 0] - 1.0, f.payload[-1, 1] - 1.5) < 0.1
    assert sorted(set(f.legs.tolist())) == [0, 1, 2]
    return {"lift_swing_deg": swing, "payload_down": payload_down, "quad_down": quad_down, "apart": apart}


def test_the_floor_mission_flies_floor_to_floor_on_the_point_plant() -> None:
    figures = judge(fly_floor(case("floor")))
    print(figures)


@pytest.mark.parametrize(
    "overrides",
    [
        {"scenario.plant_model": "attitude"},
        {"scenario.wind": "0.8,0.3,0"},
        {"scenario.mocap_noise": 0.002, "scenario.mocap_latency": 0.01},
    ],
    ids=["attitude-lag", "wind", "mocap-noise-latency"],
)
def test_the_floor_mission_flies_on_plants_the_controller_does_not_assume(
    overrides: dict[str, object],
) -> None:
    sc = apply_overrides(case("floor"), overrides)
    figures = judge(fly_floor(sc, mocap=bool(sc.faults.any)))
    print(overrides, figures)


def test_the_payload_lies_still_on_the_floor_until_the_lift() -> None:
    f = fly_floor(dataclasses.replace(case("floor"), duration=6.0))
    i_lift = next(i for i, m in enumerate(f.modes) if m == "lift")
    before = f.payload[:i_lift]
    assert np.ptp(before, axis=0).max() < 1e-9  # not dragged by the take-off: the cable stayed slack
    exempt = [e for e in f.events if e["kind"] == "swing_failsafe"]
    assert exempt and exempt[0]["details"]["judged"] is False


def test_fly_case_floor_writes_modes_legs_and_leg_metrics(tmp_path: Path) -> None:
    proc = run_cli(
        "fly", "--case", "floor", "--out", str(tmp_path / "f"), "--no-report", cwd=tmp_path, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    import pandas as pd

    df = pd.read_parquet(tmp_path / "f" / "flight.parquet")
    assert _runs(list(df["mode"])) == PHASE_ORDER
    assert sorted(set(df["leg"].tolist())) == [0, 1, 2]
    metrics = json.loads((tmp_path / "f" / "metrics.json").read_text())
    legs = metrics["legs"]
    assert [leg["leg"] for leg in legs] == [1, 2]
    first = df[df["leg"] == 1]
    assert legs[0]["t_start"] == pytest.approx(float(first["t"].iloc[0]))
    assert legs[0]["target"] == pytest.approx([0.5, -1.0, -1.7])
    assert legs[1]["target"] == pytest.approx([-0.5, -1.0, -1.7])
    for leg in legs:  # each leg's x step settles in its own hold, counted from its own start
        part = df[df["leg"] == leg["leg"]]
        t, dev = part["t"].to_numpy(), (part["x"] - part["x_d"]).to_numpy()
        outside = np.flatnonzero(np.abs(dev) > 0.08)
        assert outside.size and outside[-1] + 1 < len(t)
        assert leg["axes"]["x"]["T_a"] == pytest.approx(t[outside[-1] + 1] - leg["t_start"], abs=1e-9)
        assert 0.0 < leg["axes"]["x"]["T_a"] < leg["t_end"] - leg["t_start"]
        assert leg["gains"]["k_px"] == pytest.approx(4.9)
    assert "axes" in metrics and metrics["scenario"] == "floor"


def test_a_mission_file_without_a_floor_flies_its_legs_from_the_hover(tmp_path: Path) -> None:
    text = (
        "[[leg]]\ntarget = [0.5, -1.0, -1.7]\nhold_s = 6\n[[leg]]\ntarget = [0.5, -0.5, -1.7]\nhold_s = 6\n"
    )
    sc = with_mission(case(1), parse_mission(text), None)
    f = fly_floor(sc)
    assert _runs([m for m in f.modes if m != "idle"]) == ["track"]
    assert f.t[-1] == pytest.approx(12.0 + 0.2, abs=0.05)  # the legs, then the fifth of a second after done
    assert sorted(set(f.legs.tolist())) == [0, 1, 2]
    assert abs(f.quad[-1, 1] - (-0.5)) < 0.1  # the second leg's step was flown
