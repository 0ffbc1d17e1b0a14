"""Diverged is diverged (issue 27): a flight whose state leaves the model (not finite, or a swing past 89 deg)
is not ok, says when (``diverged_at``), has no metrics, and the sweep report leaves it out of its
distributions and marks it in its tables."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from cli_process import run_cli

from core.engine import FlightSpec, run_batch, run_flight, summary_row
from core.params import with_values
from core.scenarios import case

ROOT = Path(__file__).resolve().parents[1]
TUNED = tomllib.loads((ROOT / "docs" / "tuned-gains.toml").read_text())["gains"]


def tuned(**changes: float):
    sc = case(1)
    return dataclasses.replace(sc, gains=with_values(sc.gains, {**TUNED, **changes}))


@pytest.mark.parametrize("station", [False, True])
def test_a_flight_that_leaves_the_model_is_not_ok_and_has_no_metrics(station: bool) -> None:
    bad = run_flight(FlightSpec(tuned(k_py=100.0), "adaptive", station=station))
    row = bad.summary
    assert row["ok"] is False and row["diverged_at"] is not None
    t_div = float(row["diverged_at"])
    assert 0.0 < t_div < 30.0
    i = round(t_div * 1000.0)  # the first tick whose state is out of the model
    q = bad.true_q if bad.true_q is not None else bad.q
    swing = max(abs(q[i, 3]), abs(q[i, 4]))
    assert not math.isfinite(swing) or math.degrees(swing) >= 89.0
    assert all(math.isfinite(v) and math.degrees(v) < 89.0 for v in abs(q[: i - 1, 3:5]).max(axis=1))
    for name in ("T_a", "sigma_d", "M_r", "mean", "tail.sigma_d", "tail.M_r", "tail.mean"):
        for axis in ("x", "y", "z", "gamma_x", "gamma_y"):
            assert row[f"{name}.{axis}"] is None, (name, axis)
    good = run_flight(FlightSpec(tuned(), "adaptive", station=station)).summary
    assert good["ok"] is True and good["diverged_at"] is None and good["T_a.x"] is not None
    # the batch says the same
    batch = run_batch([FlightSpec(tuned(k_py=100.0), "adaptive", station=station)])
    assert summary_row(batch, 0)["diverged_at"] == pytest.approx(t_div)


def test_the_sweep_report_leaves_diverged_rows_out_and_marks_them(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    proc = run_cli(
        "sweep", "--case", "1", "--config", str(ROOT / "docs" / "tuned-gains.toml"),
        "--vary", "gains.k_py=1:100:3", "--out", str(out), cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    table = pq.read_table(out / "sweep.parquet").to_pydict()
    diverged = [d is not None for d in table["diverged_at"]]
    assert diverged.count(True) >= 1 and diverged.count(False) >= 1
    for k, d in enumerate(diverged):
        if d:
            assert table["ok"][k] is False and table["T_a.x"][k] is None
    page = (out / "sweep.html").read_text()
    assert f"diverged (the state left the model; no metrics): {diverged.count(True)}" in page
    assert "diverged at" in page
    json.loads((out / "sweep.json").read_text())
