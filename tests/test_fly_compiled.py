"""``swingfree fly`` on the simulated plant under vehicle limits (the default) hands the flight to the
compiled station (``core.kernels.station_flight`` on the true state) and writes the log the Python station
writes: the same ticks, modes, true state, events and counters. Where the supervision acts (a failsafe), only
the station can give its reasons, and it flies the flight itself."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from app.cli import main
from app.station.settings import LiveSettings
from app.station.sim_port import fly_supervised, fly_supervised_compiled
from core.scenarios import Disturbance, Scenario, apply_overrides, case

CASES = {
    "case1/adaptive": (apply_overrides(case(1), {"scenario.duration": 6.0}), "adaptive"),
    "case4/lqr": (apply_overrides(case(4), {"scenario.duration": 21.0}), "lqr"),
    "case2-lag-wind/adaptive": (
        apply_overrides(
            case(2),
            {
                "scenario.duration": 4.0,
                "scenario.plant_model": "attitude",
                "scenario.wind": "1.5,0,0",
                "scenario.turbulence": "light",
                "scenario.seed": 7,
            },
        ),
        "adaptive",
    ),
    "slack/adaptive": (
        apply_overrides(case("slack"), {"scenario.duration": 3.0, "scenario.limits": "vehicle"}),
        "adaptive",
    ),
}


def _station(sc: Scenario, controller: str) -> tuple[Any, dict[str, Any]]:
    result = fly_supervised(sc, controller, LiveSettings())
    return result.recorder, result.metadata


@pytest.mark.parametrize("name", list(CASES))
def test_the_compiled_station_writes_the_stations_log(name: str) -> None:
    sc, controller = CASES[name]
    assert sc.limits == "vehicle"
    compiled = fly_supervised_compiled(sc, controller, LiveSettings())
    assert compiled is not None
    rec, meta = _station(sc, controller)
    frame = rec.frame()
    columns = compiled.columns()
    assert len(frame) == len(columns["t"]) == round(sc.duration * sc.control_rate) + 1
    worst = 0.0
    for col, values in columns.items():
        ours, theirs = np.asarray(values, dtype=float), frame[col].to_numpy(dtype=float)
        assert np.array_equal(np.isnan(ours), np.isnan(theirs)), col
        finite = ~np.isnan(theirs)
        worst = max(worst, float(np.max(np.abs(ours[finite] - theirs[finite]), initial=0.0)))
    assert worst <= 1e-9, worst
    assert list(compiled.arrays.modes or ()) == list(frame["mode"])
    assert compiled.events == rec.events
    assert compiled.metadata["live"] == meta["live"]
    assert {k: v for k, v in compiled.metadata.items() if k not in ("started_at", "live")} == {
        k: v for k, v in meta.items() if k not in ("started_at", "live")
    }
    print(
        f"{name}: {len(frame)} ticks, largest difference {worst:.1e}, events {[e['kind'] for e in rec.events]}"
    )


def test_a_flight_the_supervision_acts_on_is_left_to_the_station() -> None:
    # A 6 rad/s kick swings the payload past the 60 deg swing limit: hold, then land, with the reasons.
    sc = dataclasses.replace(
        apply_overrides(case(1), {"scenario.duration": 5.0}), disturbance=Disturbance(2.0, 6.0, 0.0)
    )
    assert fly_supervised_compiled(sc, "adaptive", LiveSettings()) is None
    assert (
        fly_supervised_compiled(
            apply_overrides(sc, {"scenario.mocap_noise": 0.001}), "adaptive", LiveSettings()
        )
        is None
    )
    rec, _ = _station(sc, "adaptive")
    reasons = [e["details"]["reason"] for e in rec.events if e["kind"] == "failsafe"]
    assert any("swing" in r for r in reasons), reasons


def _log(folder: Path) -> tuple[Any, dict[str, Any]]:
    table = pq.read_table(folder / "flight.parquet")
    return table, json.loads(table.schema.metadata[b"swingfree"])


def test_fly_writes_the_same_log_through_the_compiled_station_and_falls_back_when_a_failsafe_acts(
    tmp_path: Path,
) -> None:
    args = ["fly", "--case", "4", "--controller", "lqr", "--duration", "21", "--no-report"]
    assert main([*args, "--out", str(tmp_path / "compiled")]) == 0
    table, meta = _log(tmp_path / "compiled")
    sc, _ = CASES["case4/lqr"]
    rec, station_meta = _station(sc, "lqr")
    station = rec.table()
    assert table.num_rows == station.num_rows == 21001
    for col in station.column_names:
        ours, theirs = table[col].to_numpy(zero_copy_only=False), station[col].to_numpy(zero_copy_only=False)
        if ours.dtype.kind == "f":
            assert np.allclose(ours, theirs, rtol=0.0, atol=1e-9, equal_nan=True), col
        else:
            assert (ours == theirs).all(), col
    assert [e["kind"] for e in meta["events"]] == ["start", "failsafe", "disturbance"]
    assert meta["events"] == rec.events and meta["live"] == station_meta["live"]
    assert json.loads((tmp_path / "compiled" / "metrics.json").read_text())["controller"] == "lqr"
    # Past the swing limit from the start: the station flies it, and its log gives the reasons.
    swung = ["fly", "--duration", "3", "--no-report", "--set", "scenario.gamma_x0=65"]
    assert main([*swung, "--out", str(tmp_path / "station")]) == 0
    table, meta = _log(tmp_path / "station")
    assert "hold" in set(table["mode"].to_pylist())
    failsafes = [e for e in meta["events"] if e["kind"] == "failsafe"]
    assert any("swing" in e["details"]["reason"] for e in failsafes), failsafes
    assert meta["live"]["counters"]["cmd_sent"] == table.num_rows
