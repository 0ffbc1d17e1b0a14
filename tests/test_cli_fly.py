"""`swingfree fly` and `swingfree metrics` as a user runs them: files written, contracts kept, errors short."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from cli_process import run_cli

from app.cli import main
from core.log_schema import REQUIRED_COLUMNS, TRUE_COLUMNS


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
    assert [e["kind"] for e in meta["events"]] == ["disturbance"]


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
    res = run_cli(*args, cwd=Path(__file__).resolve().parents[1])
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert not (tmp_path / "flights").exists()


def test_not_a_parquet_file_is_refused(tmp_path: Path) -> None:
    bogus = tmp_path / "flight.parquet"
    bogus.write_bytes(b"PAR1 this is not parquet")
    res = run_cli("metrics", str(bogus), cwd=tmp_path)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
