"""``swingfree sweep`` end to end through the real CLI: the table, the specification, the report, re-flying a
row as a logged flight, Ctrl-C, bad specs."""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from app.batch.sweep import METRIC_COLUMNS, metric_value
from app.cli import main
from tests.cli_process import CLI_AS_IN_A_TERMINAL, run_cli, run_cli_in_process

ROOT = Path(__file__).resolve().parents[1]
GRID = [
    "--set",
    "scenario.limits=paper",
    "--duration",
    "3",
    "--vary",
    "gains.k_dgx=0.5:2:3",
    "--vary",
    "gains.k_px=2,4.9",
]


def assert_metrics_are_the_rows(
    metrics: dict[str, Any], row: dict[str, Any], also: tuple[str, ...] = ()
) -> set[str]:
    """Assert that every metric of a re-flown flight's ``metrics.json`` equals its sweep row's (1e-9; null
    where the row has null), the per-axis columns and ``also`` (the engine's extras are not in metrics.json);
    return the columns compared with a value."""
    compared = set()
    for column in METRIC_COLUMNS:
        if "." not in column and column not in also:
            continue
        want, got = row[column], metric_value(metrics, column)
        if want is None:
            assert got is None, column
        else:
            assert got == pytest.approx(want, rel=1e-9, abs=1e-9), column
            compared.add(column)
    return compared


@pytest.fixture(scope="module")
def grid_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "grid"
    r = run_cli("sweep", "--case", "3", *GRID, "--out", str(out), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return out


def test_grid_table_has_one_row_per_flight_with_the_varied_names_then_the_metrics(grid_sweep: Path) -> None:
    table = pq.read_table(grid_sweep / "sweep.parquet")
    assert table.column_names[:3] == ["flight", "gains.k_dgx", "gains.k_px"]
    assert tuple(table.column_names[3:]) == METRIC_COLUMNS
    assert table.column_names[-1] == "ok"
    for c in (
        "T_a.x",
        "T_a.gamma_y",
        "sigma_d.z",
        "M_r.gamma_x",
        "tail.sigma_d.y",
        "tail.M_r.x",
        "mp_hat_final",
        "max_swing_deg",
        "max_tilt_deg",
    ):
        assert c in table.column_names
    d = table.to_pandas()
    assert d["flight"].tolist() == list(range(6))
    assert d["gains.k_dgx"].tolist() == [0.5, 0.5, 1.25, 1.25, 2.0, 2.0]
    assert d["gains.k_px"].tolist() == [2.0, 4.9] * 3
    assert d["ok"].all()
    # case 3 starts with a 13.5 deg swing: in 3 s gamma_y cannot settle to 3.5 deg -> null, not NaN, not 0
    assert table.column("T_a.gamma_y").null_count == 6
    assert (d["max_swing_deg"] >= 13.4).all()


def test_spec_json_holds_the_whole_specification(grid_sweep: Path) -> None:
    info = json.loads((grid_sweep / "sweep.json").read_text())
    assert info["case"] == 3 and info["controller"] == "adaptive" and info["seed"] == 0
    assert info["vary"] == [
        {"name": "gains.k_dgx", "values": [0.5, 1.25, 2.0]},
        {"name": "gains.k_px", "values": [2.0, 4.9]},
    ]
    assert info["random"] == [] and info["samples"] == 1 and info["partial"] is False
    assert info["base_overrides"] == {"scenario.limits": "paper", "scenario.duration": 3.0}
    assert info["gains"]["k_px"] == 4.9 and info["plant"]["m_p"] == 0.0761 and info["duration"] == 3.0
    assert info["engine"]["name"] == "local"
    assert {"python", "numpy", "numba", "swingfree"} <= set(info["versions"])


def test_report_is_self_contained_with_a_heat_map_ranked_rows_and_the_base(grid_sweep: Path) -> None:
    text = (grid_sweep / "sweep.html").read_text()
    assert "Heat maps" in text and text.count("data:image/png;base64,") >= 2
    assert "Best rows" in text and "Worst rows" in text and "Base configuration" in text
    assert "http://" not in text and "https://" not in text


@pytest.mark.parametrize("limits", ["paper", "vehicle"])
def test_from_sweep_reflies_a_row_as_a_logged_flight_with_the_rows_metrics(
    limits: str, tmp_path: Path
) -> None:
    sweep = tmp_path / "sweep"
    r = run_cli(
        "sweep",
        "--set",
        f"scenario.limits={limits}",
        "--duration",
        "15",
        "--vary",
        "gains.k_dgx=0.7,3",
        "--vary",
        "gains.k_px=2,4.9",
        "--no-report",
        "--out",
        str(sweep),
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    row = pq.read_table(sweep / "sweep.parquet").to_pylist()[2]
    out = tmp_path / "refly"
    r = run_cli("fly", "--from-sweep", str(sweep), "--row", "2", "--out", str(out), "--no-report", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    meta = pq.read_schema(out / "flight.parquet").metadata
    assert meta is not None
    logged = json.loads(meta[b"swingfree"])
    assert (
        logged["gains"]["k_dgx"] == 3.0 and logged["gains"]["k_px"] == 2.0 and logged["scenario"] == "case1"
    )
    metrics = json.loads((out / "metrics.json").read_text())
    compared = assert_metrics_are_the_rows(metrics, row, also=("mp_hat_final",))
    assert {"T_a.x", "T_a.gamma_x", "sigma_d.x", "M_r.gamma_x", "tail.sigma_d.y", "mp_hat_final"} <= compared


def test_from_sweep_needs_a_row_that_exists(grid_sweep: Path, tmp_path: Path) -> None:
    r = run_cli("fly", "--from-sweep", str(grid_sweep), "--row", "99", "--out", str(tmp_path / "f"), cwd=ROOT)
    assert r.returncode == 2 and "no row 99" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_cli_in_process(  # the real process of a bad --from-sweep: the line above
        "fly", "--from-sweep", str(tmp_path), "--row", "0", "--out", str(tmp_path / "f"), cwd=ROOT
    )
    assert r.returncode == 2 and "not a sweep folder" in r.stderr


def test_monte_carlo_same_seed_same_table_other_seed_other_draws(tmp_path: Path) -> None:
    args = [
        "--duration",
        "2",
        "--random",
        "plant.m_p=U(0.05,0.2)",
        "--random",
        "plant.l=LogU(0.8,1.2)",
        "--samples",
        "3",
        "--vary",
        "gains.k_dgx=0.7,2",
        "--no-report",
    ]
    tables = []
    for name, seed in (("a", "5"), ("b", "5"), ("c", "6")):
        assert main(["sweep", *args, "--seed", seed, "--out", str(tmp_path / name)]) == 0
        tables.append(pq.read_table(tmp_path / name / "sweep.parquet").to_pandas())
    a, b, c = tables
    assert len(a) == 6 and a.columns[:4].tolist() == ["flight", "gains.k_dgx", "plant.m_p", "plant.l"]
    assert a.equals(b)
    assert not np.allclose(a["plant.m_p"], c["plant.m_p"])
    assert a["plant.m_p"].between(0.05, 0.2).all() and a["plant.l"].between(0.8, 1.2).all()
    # a heavier payload is a different flight: the metrics follow the draws
    assert a["mp_hat_final"].nunique() == 6


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--vary", "gains.k_dgx=0.5:2"], "A:B:N"),
        (["--vary", "gains.k_zz=1,2"], "k_zz"),
        (["--random", "plant.m_p=U(1,0)"], "lo < hi"),
        (["--vary", "gains.k_px=-1,2"], "safe range"),
        (["--samples", "3"], "--random"),
        (["--engine", "cloud"], "engine"),
        (["--engine", "dask"], "--scheduler"),
        (["--controller", "pid"], "controller"),
    ],
)
def test_bad_specs_give_one_line_and_exit_2(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sweep", *args, "--out", str(tmp_path / "x")]) == 2  # the CLI's own entry point, in process
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in err
    assert not (tmp_path / "x" / "sweep.parquet").exists()


def test_ctrl_c_keeps_the_finished_rows_and_marks_the_sweep_partial(tmp_path: Path) -> None:
    out = tmp_path / "big"
    proc = subprocess.Popen(
        [
            *CLI_AS_IN_A_TERMINAL,
            "sweep",
            "--vary",
            "gains.k_dgx=0.5:2:60",
            "--vary",
            "gains.k_px=1:5:100",
            "--no-report",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()  # the progress line after the first finished chunk
        assert "flights" in first and "flights/s" in first and "ETA" in first, first
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "partial" in err
    info = json.loads((out / "sweep.json").read_text())
    table = pq.read_table(out / "sweep.parquet")
    assert info["partial"] is True and info["flights"] == 6000
    assert 0 < table.num_rows == info["flights_done"] < 6000
    d = table.to_pandas()
    assert d["T_a.x"].notna().all() and d["ok"].all()  # finished rows are whole flights of 30 s
    assert d["flight"].is_monotonic_increasing


def test_a_sweep_draws_mocap_faults_and_a_row_reflies_with_its_own_noise(tmp_path: Path) -> None:
    sweep = tmp_path / "faults"
    config = tmp_path / "live.toml"
    config.write_text('[live]\nresume = "confirm"\n')  # no operator in a sweep: a hold stays a hold
    r = run_cli(
        "sweep",
        "--config",
        str(config),
        "--set",
        "scenario.limits=vehicle",
        "--duration",
        "4",
        "--random",
        "scenario.mocap_noise=U(0.002,0.01)",
        "--random",
        "scenario.mocap_latency=U(0,0.03)",
        "--set",
        "scenario.mocap_loss=2:0.3",
        "--samples",
        "4",
        "--no-report",
        "--out",
        str(sweep),
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(sweep / "sweep.parquet").to_pylist()
    assert len({row["tail.sigma_d.x"] for row in rows}) == 4  # the draws (and each row's own noise) differ
    out = tmp_path / "refly"
    r = run_cli("fly", "--from-sweep", str(sweep), "--row", "3", "--out", str(out), "--no-report", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    frame = pq.read_table(out / "flight.parquet").to_pandas()
    assert json.loads((sweep / "sweep.json").read_text())["live"] == {"resume": "confirm"}
    # The 0.3 s mocap loss, flown through the station's failsafes under the sweep's [live] settings.
    assert frame["mode"].iloc[-1] == "hold" and "track" in set(frame["mode"])
    assert (
        float((frame["x"] - frame["true_x"]).abs().max()) > 1e-4
    )  # the log holds the estimate and the truth
    metrics = json.loads((out / "metrics.json").read_text())
    compared = assert_metrics_are_the_rows(metrics, rows[3])
    assert {"tail.sigma_d.x", "tail.M_r.gamma_y", "tail.mean.z"} <= compared
    # Replay re-flies it as it was: the row's own noise (flight_seed) under the sweep's settings.
    r = run_cli(
        "replay", str(out / "flight.parquet"), "--out", str(tmp_path / "replay"), "--no-report", cwd=ROOT
    )
    assert r.returncode == 0, r.stderr
    again = json.loads((tmp_path / "replay" / "metrics.json").read_text())
    for column in compared:
        assert metric_value(again, column) == pytest.approx(metric_value(metrics, column), rel=1e-6, abs=1e-9)


def test_a_vehicle_sweep_flies_the_stations_failsafes_and_a_row_reflies_with_them(tmp_path: Path) -> None:
    """Under vehicle limits a sweep flies each row as the station would: a start beyond the swing limit
    (65 deg against 60) holds. Re-flown, the row's log shows the hold with the station's reason, and its
    metrics are the row's."""
    sweep = tmp_path / "swing"
    r = run_cli(
        "sweep",
        "--duration",
        "6",
        "--vary",
        "scenario.gamma_x0=10,65",
        "--no-report",
        "--out",
        str(sweep),
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(sweep / "sweep.parquet").to_pylist()
    assert [row["scenario.gamma_x0"] for row in rows] == [10.0, 65.0]
    out = tmp_path / "refly"
    r = run_cli("fly", "--from-sweep", str(sweep), "--row", "1", "--out", str(out), "--no-report", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    frame = pq.read_table(out / "flight.parquet").to_pandas()
    assert "hold" in set(frame["mode"])
    meta = json.loads(pq.read_schema(out / "flight.parquet").metadata[b"swingfree"])
    reasons = [e["details"]["reason"] for e in meta["events"] if e["kind"] == "failsafe"]
    assert any("swing" in reason for reason in reasons), reasons
    metrics = json.loads((out / "metrics.json").read_text())
    compared = assert_metrics_are_the_rows(metrics, rows[1])
    assert {"tail.sigma_d.x", "tail.M_r.gamma_x", "tail.mean.z"} <= compared
