"""``swingfree fly --case slack`` through the real CLI: the log's slack column, its tension, the report's marks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from app.recording.logfile import read_log
from app.recording.report.figures import prepare, slack_intervals
from tests.cli_process import run_cli


def test_fly_case_slack_logs_the_slack_interval_and_the_report_marks_it(tmp_path: Path) -> None:
    out = tmp_path / "slack"
    r = run_cli("fly", "--case", "slack", "--out", str(out), cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    table = pq.read_table(out / "flight.parquet")
    assert str(table.schema.field("slack").type) == "bool"
    frame = table.to_pandas()
    slack, t = frame["slack"].to_numpy(), frame["t"].to_numpy()
    # The thrust is cut at 0.3 s for 0.3 s: slack from the cut until the cable snaps taut after it.
    assert t[slack][0] == 0.3 and 0.6 <= t[slack][-1] < 0.8
    assert np.all(frame["tension"].to_numpy()[slack] == 0.0)
    assert frame["tension"].max() > 2.0 * 0.0761 * 9.81  # the snap
    assert slack_intervals(prepare([read_log(out / "flight.parquet")])[0]) == [(0.3, float(t[slack][-1]))]
    assert (out / "report.html").stat().st_size > 0


def test_fly_with_an_unknown_case_is_a_one_line_error(tmp_path: Path) -> None:
    r = run_cli("fly", "--case", "gale", "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "unknown case gale" in r.stderr


def test_a_supervised_flight_records_the_cable_too() -> None:
    """The station's path (``scenario.limits=vehicle``, what ``fly`` and the dashboard fly) logs the tension
    and the slack of the simulated plant as ``fly_sim`` does."""
    from app.sim.headless import fly_sim
    from app.station.settings import LiveSettings
    from app.station.sim_port import fly_supervised
    from core.scenarios import apply_overrides, case

    sc = apply_overrides(case("slack"), {"scenario.limits": "vehicle", "scenario.duration": 1.5})
    frame = fly_supervised(sc, "adaptive", LiveSettings()).recorder.frame()
    slack = frame["slack"].to_numpy()
    assert slack.any() and frame["t"].to_numpy()[slack][0] == 0.3
    assert not frame["tension"].isna().any()
    # The station's command path limits the force its own way (to ~1e-5 N of fly_sim's): the same cable.
    reference = fly_sim(sc, "adaptive").recorder.frame()
    np.testing.assert_allclose(
        frame["tension"].to_numpy(), reference["tension"].to_numpy(), rtol=1e-3, atol=1e-6
    )
    np.testing.assert_array_equal(slack, reference["slack"].to_numpy())
