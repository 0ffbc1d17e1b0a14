"""Diverged is diverged (issue 27): a flight whose state leaves the model (not finite, or a swing past 89 deg)
is not ok, says when (``diverged_at``), has no metrics, and the sweep report leaves it out of its
distributions and marks it in its tables; so does the tune report, for candidates and for the cases flown."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from cli_process import run_cli

from app.batch.engines import LocalEngine
from app.batch.tune import Trial, TuneRun, TuneSetup, evaluate_generation, search_box
from app.batch.tune_report import (
    convergence_figure,
    evaluate_cases,
    render_tune_report,
    target_rows,
    trials_table,
)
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


def tune_setup() -> TuneSetup:
    sc = tuned()
    names = ("k_px", "k_py")
    return TuneSetup(flights=(sc,), base_gains=sc.gains, names=names, box=search_box(names, (sc,)))


def test_a_candidate_whose_flight_diverged_is_counted_and_ranks_after_any_without() -> None:
    setup = tune_setup()
    good = {"k_px": setup.base_gains.k_px, "k_py": setup.base_gains.k_py}
    results = evaluate_generation(setup, LocalEngine(), [good, {**good, "k_py": 100.0}])
    assert [r.diverged for r in results] == [0, 1]
    assert math.isfinite(results[1].objective)  # scored as unsettled, so the search can still compare it
    kept = Trial(
        0, 0, good, objective=50.0, mean_score=50.0, worst_score=50.0, passes_conditions=None, wall_s=0
    )
    gone = dataclasses.replace(kept, number=1, objective=10.0, diverged=1)
    assert kept.ranks_before(gone) and not gone.ranks_before(kept)
    assert gone.ranks_before(dataclasses.replace(gone, objective=20.0))  # among diverged: the objective


def test_the_tune_report_leaves_diverged_candidates_out_and_marks_diverged_flights() -> None:
    setup = tune_setup()
    bad = with_values(setup.base_gains, {"k_py": 100.0})
    cases = {1: setup.flights[0]}
    results = evaluate_cases(cases, setup.base_gains, bad, LocalEngine())  # the "tuned" gains diverge
    assert math.isfinite(results[1]["tuned"]["diverged_at"]) and not results[1]["tuned"]["ok"]
    good = {"k_px": setup.base_gains.k_px, "k_py": setup.base_gains.k_py}
    trials = [
        Trial(i, 0, good, objective=40.0 - i, mean_score=40.0, worst_score=40.0, passes_conditions=None,
              wall_s=0.1, diverged=int(i == 1))
        for i in range(3)
    ]  # fmt: skip
    run = TuneRun(trials=trials, best=trials[2], wall_s=1.0, flights_flown=3)
    fig = convergence_figure(run)
    ax = fig.axes[0]
    assert ax.collections[0].get_offsets().shape[0] == 2  # the scatter: the two without a diverged flight
    assert ax.get_title() == "1 candidates with a diverged flight left out"
    info = {"sampler": "cmaes", "objective": "mean", "samples": 1, "limits": "vehicle", "seed": 0}
    page = render_tune_report(setup, run, cases, results, info)
    assert "Candidates with a diverged flight" in page and ": 1 of 3." in page
    assert "Case 1 (1 of 3 flights diverged)" in page
    assert f"tuned: diverged at {results[1]['tuned']['diverged_at']:.2f} s" in page
    assert page.count('<span class="bad">diverged</span>') == 3 * 5  # T_a, sigma_d, M_r of every axis
    targets = target_rows(results)
    assert all(r["diverged_at"] == results[1]["tuned"]["diverged_at"] and not r["met"] for r in targets)
    assert page.count("diverged at") >= 1 + len(targets)  # the note and each target row
    assert trials_table(run, setup.names).column("diverged").to_pylist() == [0, 1, 0]
