"""`swingfree fly` and `swingfree metrics` as a user runs them: files written, contracts kept, errors short."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from cli_process import run_cli, run_cli_in_process

from app.cli import main
from app.sim.headless import fly_sim
from core.log_schema import REQUIRED_COLUMNS, TRUE_COLUMNS
from core.scenarios import apply_overrides, case

ROOT = Path(__file__).resolve().parents[1]


def _frame(folder: Path) -> pd.DataFrame:
    return pq.read_table(folder / "flight.parquet").to_pandas()


def _tilt_deg(df: pd.DataFrame) -> np.ndarray:
    """The tilt of the commanded force from the vertical, deg."""
    return np.degrees(np.arctan2(np.hypot(df["f_x"], df["f_y"]), df["f_z"]))


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fly") / "c4"
    assert main(["fly", "--case", "4", "--controller", "lqr", "--duration", "25", "--out", str(out)]) == 0
    return out


def test_fly_writes_the_log_of_interfaces_3_1(flight: Path) -> None:
    table = pq.read_table(flight / "flight.parquet")
    assert set(REQUIRED_COLUMNS) | set(TRUE_COLUMNS) <= set(table.column_names)
    meta = json.loads(table.schema.metadata[b"swingfree"])
    for key in (
        "version",
        "controller",
        "scenario",
        "plant",
        "gains",
        "thresholds",
        "t0",
        "source",
        "started_at",
    ):
        assert key in meta
    assert meta["controller"] == "lqr" and meta["scenario"] == "case4" and meta["t0"] == 19.5
    assert meta["source"] == "sim"
    df = table.to_pandas()
    assert df["t"].iloc[-1] == pytest.approx(25.0)
    assert len(df) == 25001  # one row per 1 kHz control tick, both ends included
    assert (df["mode"] == "track").all()
    assert df["true_m_p"].iloc[0] == 0.0761
    # The disturbance at 19.5 s shows in the true swing rate and in the event list.
    jump = df.loc[df["t"].between(19.499, 19.5011), "true_dgamma_x"].diff().abs().max()
    assert jump > 1.5
    # Supervised (scenario.limits = vehicle, the default): the station records the start and its mode
    # leaving idle at t = 0, then the disturbance.
    assert [e["kind"] for e in meta["events"]] == ["start", "failsafe", "disturbance"]
    assert meta["live"]["faults"]["mocap_loss"] is None


def test_metrics_json_equals_recomputation_from_the_log(
    flight: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    written = json.loads((flight / "metrics.json").read_text())
    capsys.readouterr()
    assert main(["metrics", str(flight / "flight.parquet"), "--json"]) == 0
    recomputed = json.loads(capsys.readouterr().out)
    assert recomputed == written
    assert written["t0"] == 19.5 and written["controller"] == "lqr" and written["scenario"] == "case4"
    assert set(written["axes"]) == {"x", "y", "z", "gamma_x", "gamma_y"}
    assert written["mp_hat_final"] is None  # the LQR has no estimates


def test_fly_prints_the_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fly", "--duration", "12", "--out", str(tmp_path / "f")]) == 0
    out = capsys.readouterr().out
    assert "T_a (s)" in out and "gamma_y" in out and "m_p_hat" in out


@pytest.mark.parametrize(
    "args",
    [
        ["fly", "--case", "9"],
        ["fly", "--controller", "pid"],
        ["fly", "--set", "gains.k_zz=1"],
        ["fly", "--set", "gains.k_px=fast"],
        ["fly", "--set", "gains.eps_x=0.2"],
        ["fly", "--set", "plant.m_p=-1"],
        ["fly", "--duration", "0"],
        ["metrics", "does-not-exist.parquet"],
    ],
)
def test_bad_input_gives_one_line_and_status_2(args: list[str], tmp_path: Path) -> None:
    # Each command once through a real process, the other bad inputs without an interpreter's start-up.
    run = (
        run_cli
        if args in (["fly", "--case", "9"], ["metrics", "does-not-exist.parquet"])
        else run_cli_in_process
    )
    res = run(*args, cwd=Path(__file__).resolve().parents[1])
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert not (tmp_path / "flights").exists()


def test_not_a_parquet_file_is_refused(tmp_path: Path) -> None:
    bogus = tmp_path / "flight.parquet"
    bogus.write_bytes(b"PAR1 this is not parquet")
    res = run_cli_in_process("metrics", str(bogus), cwd=tmp_path)  # metrics' real process: the test above
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_every_flight_is_supervised_unless_the_paper_model_is_asked_for(tmp_path: Path) -> None:
    # Case 1 starts with f_y = -16 N against 10.6 N of weight: a 56 deg tilt that only the paper's model flies.
    assert main(["fly", "--duration", "2", "--no-report", "--out", str(tmp_path / "v")]) == 0
    paper = ["--set", "scenario.limits=paper"]
    assert main(["fly", "--duration", "2", "--no-report", *paper, "--out", str(tmp_path / "p")]) == 0
    vehicle, unlimited = _frame(tmp_path / "v"), _frame(tmp_path / "p")
    assert _tilt_deg(vehicle).max() <= 35.0 + 1e-6
    assert _tilt_deg(unlimited)[0] > 50.0
    assert set(vehicle["mode"]) == {"track"}
    # The paper model flies exactly as fly_sim always did: same rows, bit for bit.
    sc = apply_overrides(case(1), {"scenario.duration": 2.0, "scenario.limits": "paper"})
    today = fly_sim(sc, "adaptive").recorder.frame()
    numeric = [c for c in today.select_dtypes(include="floating").columns if c in unlimited.columns]
    assert np.array_equal(unlimited[numeric].to_numpy(), today[numeric].to_numpy(), equal_nan=True)


def test_mocap_loss_on_the_simulated_plant_holds_then_lands_as_live(tmp_path: Path) -> None:
    out = tmp_path / "loss"
    res = run_cli(
        "fly", "--duration", "13", "--no-report", "--out", str(out), "--set", "scenario.mocap_loss=10:2", cwd=ROOT
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "mode track -> hold" in res.stderr and "mode hold -> land" in res.stderr
    df = _frame(out)
    t_hold = df.loc[df["mode"] == "hold", "t"].min()
    t_land = df.loc[df["mode"] == "land", "t"].min()
    assert 10.0 < t_hold <= 10.15 and 10.0 < t_land <= 11.2
    assert (df.loc[df["t"] < 10.0, "mode"] == "track").all()
    assert df["mode"].iloc[-1] == "track"  # mocap back at 12 s: the station resumes
    # Open loop, level, at the hover thrust of the configured payload (case 1's true one; the adaptive
    # estimate is still low at 10 s): the hold keeps its height, the land descends.
    held = df.loc[df["mode"] == "hold", "true_z"].to_numpy()
    landing = df.loc[df["mode"] == "land", "true_z"].to_numpy()
    assert abs(held - held[0]).max() < 0.02, abs(held - held[0]).max()
    assert landing[-1] < landing[0] - 0.2
    meta = json.loads(pq.read_schema(out / "flight.parquet").metadata[b"swingfree"])
    assert meta["live"]["faults"]["mocap_loss"] == [10.0, 2.0]
    kinds = [
        (e["details"].get("from"), e["details"].get("to")) for e in meta["events"] if e["kind"] == "failsafe"
    ]
    assert ("track", "hold") in kinds and ("hold", "land") in kinds
    # Each failsafe event carries the mocap age its tick judged: past the threshold (never early), and
    # the two ages apart by the events' own interval (no sample arrived between them).
    by_to = {e["details"]["to"]: e for e in meta["events"] if e["kind"] == "failsafe" and e["t"] > 9.0}
    hold, land = by_to["hold"], by_to["land"]
    assert 0.1 < hold["details"]["mocap_age"] <= 0.15 and 1.0 < land["details"]["mocap_age"] <= 1.2
    interval = land["t"] - hold["t"]
    assert land["details"]["mocap_age"] - hold["details"]["mocap_age"] == pytest.approx(interval, abs=1e-9)


@pytest.mark.parametrize(
    "assignment",
    [
        "scenario.mocap_loss=10",
        "scenario.payload_loss=3:0",
        "scenario.mocap_noise=-1",
        "scenario.mocap_latency=x",
    ],
)
def test_bad_faults_give_one_line_and_status_2(assignment: str) -> None:
    # In this process (the real-process path of a bad --set is test_faults_need_the_supervised_model's).
    res = run_cli_in_process("fly", "--duration", "1", "--set", assignment, cwd=ROOT)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_faults_need_the_supervised_model() -> None:
    res = run_cli("fly", "--set", "scenario.limits=paper", "--set", "scenario.mocap_loss=1:1", cwd=ROOT)
    assert res.returncode == 2 and "scenario.limits=vehicle" in res.stderr
