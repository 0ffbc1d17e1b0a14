"""``swingfree fly`` on the paper's model computes in the compiled engine and writes the same log as the
step-by-step simulator: same rows, same metadata, metrics.json and report; ``--realtime`` still journals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from cli_process import run_cli

from app.sim.headless import fly_sim
from core.log_schema import METADATA_KEY, NUMERIC_COLUMNS, TRUE_COLUMNS
from core.metrics import compute_metrics
from core.scenarios import apply_overrides, case

ROOT = Path(__file__).resolve().parents[1]
PAPER = ("--set", "scenario.limits=paper")


def _read(folder: Path) -> tuple[dict[str, np.ndarray], list[str], dict[str, object]]:
    table = pq.read_table(folder / "flight.parquet")
    meta = json.loads(table.schema.metadata[METADATA_KEY.encode()])
    cols = {name: table.column(name).to_numpy() for name in table.column_names if name != "mode"}
    return cols, table.column("mode").to_pylist(), meta


def test_fly_writes_the_step_by_step_log_from_the_engine(tmp_path: Path) -> None:
    out = tmp_path / "c4"
    res = run_cli("fly", "--case", "4", "--duration", "21", *PAPER, "--out", str(out), cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "report:" in res.stdout and (out / "report.html").stat().st_size > 0
    assert sorted(p.name for p in out.iterdir()) == ["flight.parquet", "metrics.json", "report.html"]
    cols, modes, meta = _read(out)
    sc = apply_overrides(case(4), {"scenario.duration": 21.0, "scenario.limits": "paper"})
    ref = fly_sim(sc, "adaptive")
    frame = ref.recorder.frame()
    assert list(cols) == [c for c in frame.columns if c != "mode"]
    assert set(NUMERIC_COLUMNS) | set(TRUE_COLUMNS) <= set(cols)
    for name in cols:  # bit for bit
        assert np.array_equal(cols[name], frame[name].to_numpy(), equal_nan=True), name
    assert set(modes) == {"track"} and len(modes) == 21001
    # The metadata of a journaled flight, the disturbance among the events.
    expected = {
        **ref.metadata,
        "events": ref.recorder.events,
        "recovered": False,
        "rows": 21001,
        "t_end": 21.0,
    }
    for key in ("started_at",):
        expected.pop(key)
        assert isinstance(meta.pop(key), str)
    assert json.loads(json.dumps(expected)) == meta
    assert [e["kind"] for e in meta["events"]] == ["disturbance"]  # type: ignore[index, union-attr]
    written = json.loads((out / "metrics.json").read_text())
    recomputed = compute_metrics(cols, t0=19.5)
    for axis, entry in recomputed["axes"].items():
        assert written["axes"][axis] == json.loads(json.dumps(entry)), axis
    assert written["controller"] == "adaptive" and written["scenario"] == "case4"


def test_realtime_fly_still_journals_and_flies_the_same_rows(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    args = ("fly", "--case", "1", "--controller", "lqr", "--duration", "1.2", "--realtime", "--no-report")
    res = run_cli(*args, *PAPER, "--out", str(out), cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    cols, _, meta = _read(out)
    sc = apply_overrides(case(1), {"scenario.duration": 1.2, "scenario.limits": "paper"})
    frame = fly_sim(sc, "lqr").recorder.frame()
    assert all(np.array_equal(cols[n], frame[n].to_numpy(), equal_nan=True) for n in cols)
    assert meta["recovered"] is False and not (out / "journal.arrows").exists()
