"""The post-flight report as a user sees it: real flights, real HTML in headless Chromium, real bad files."""

from __future__ import annotations

import dataclasses
import json
import math
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_process import run_cli, run_cli_in_process
from hypothesis import given, settings
from hypothesis import strategies as st

from app.commands.fly import start_recorder, write_flight
from app.recording.flight_result import flight_metadata
from app.recording.journal import recover
from app.recording.logfile import read_log
from app.recording.recorder import FlightRecorder
from app.recording.report import decimate_minmax, render_report, write_report
from app.sim.headless import fly_sim
from core.metrics import AXES, compute_metrics
from core.scenarios import case


def fly(folder: Path, number: int, controller: str, duration: float, rate: float = 500.0) -> Path:
    """A real simulated flight written like ``swingfree fly`` does (the report is rendered by the tests)."""
    sc = dataclasses.replace(case(number), duration=duration, control_rate=rate, physics_rate=rate)
    meta = flight_metadata(sc, controller, "sim")
    result = fly_sim(sc, controller, start_recorder(folder, meta))
    write_flight(folder, result, controller, report=False)
    return folder


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("flights")
    return {
        "adaptive": fly(root / "a", 1, "adaptive", 16.0),
        "lqr": fly(root / "l", 1, "lqr", 16.0),
        "kicked": fly(root / "k", 4, "adaptive", 23.0),  # swing kicked at 19.5 s: never settles by 23 s
    }


class Tables(HTMLParser):
    """Every ``<table>`` of a page as rows of cell texts (with the cell's class)."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[tuple[str, str]]]] = []
        self._cell: list[str] | None = None
        self._cls = ""

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table":
            self.tables.append([])
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell, self._cls = [], dict(attrs).get("class") or ""

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None and self.tables and self.tables[-1]:
            self.tables[-1][-1].append(("".join(self._cell).strip(), self._cls))
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def tables_of(page: str) -> list[list[list[tuple[str, str]]]]:
    parser = Tables()
    parser.feed(page)
    return parser.tables


def metrics_of(folder: Path) -> dict:
    log = read_log(folder)
    return compute_metrics(log.frame, t0=float(log.metadata["t0"]))


def test_report_of_one_flight_has_the_papers_figures_and_tables(flights: dict[str, Path]) -> None:
    out = write_report([flights["adaptive"]], flights["adaptive"] / "report.html")
    page = out.read_text()
    assert page.count("<img ") == 5 and page.count('src="data:image/png;base64,') == 5
    assert "http://" not in page and "https://" not in page and "<script" not in page and "<link" not in page
    metrics = metrics_of(flights["adaptive"])
    steady, tail = tables_of(page)[:2]
    assert [c for c, _ in steady[1]] == ["x", "y", "z", "γx", "γy"]
    t_a_row = [c for c, _ in steady[2]]
    assert t_a_row[0] == "Ta (s)"
    for axis, cell in zip(AXES, t_a_row[1:], strict=True):
        value = metrics["axes"][axis]["T_a"]
        assert cell == ("not settled" if value is None else f"{value:.4f}")
    sigma_tail = [c for c, _ in tail[2]]
    assert sigma_tail[1:] == [f"{metrics['axes'][a]['tail']['sigma_d']:.4f}" for a in AXES]
    # Plant, gains, scenario and the gain-condition verdict with both sides of every inequality.
    assert "Plant" in page and "k_px" in page and "case1" in page
    assert "Gain-condition verdict" in page and "sufficient, not necessary" in page
    cond = [t for t in tables_of(page) if t and t[0] and t[0][0][0] == "condition"]
    assert cond and all(row[6][0] in ("PASS", "FAIL") for row in cond[0][1:])


def test_a_flight_that_never_settled_says_not_settled_per_axis(flights: dict[str, Path]) -> None:
    page = render_report([read_log(flights["kicked"])])
    metrics = metrics_of(flights["kicked"])
    unsettled = [a for a in AXES if metrics["axes"][a]["T_a"] is None]
    assert {"gamma_x", "gamma_y"} <= set(unsettled)
    steady = tables_of(page)[0]
    t_a = [c for c, _ in steady[2]][1:]
    assert [a for a, c in zip(AXES, t_a, strict=True) if c == "not settled"] == unsettled
    assert "t0 = 19.5 s" in page or "19.5" in page
    assert "disturbance" in page  # the event is listed and marked


def test_comparison_marks_the_better_value_in_each_cell(flights: dict[str, Path]) -> None:
    logs = [read_log(flights["adaptive"]), read_log(flights["lqr"])]
    page = render_report(logs)
    m = [metrics_of(flights["adaptive"]), metrics_of(flights["lqr"])]
    steady = tables_of(page)[0]
    marked = 0
    for row, key in zip(steady[2:], ("T_a", "sigma_d", "M_r"), strict=False):
        cells = row[1:]
        assert len(cells) == 10  # two flights side by side, five axes each
        for k, axis in enumerate(AXES):
            values = [mi["axes"][axis][key] for mi in m]
            scores = [math.inf if v is None else v for v in values]
            for j in range(2):
                text, cls = cells[j * 5 + k]
                is_best = math.isfinite(scores[j]) and scores[j] == min(scores)
                assert (cls == "best") == is_best, (key, axis, values)
                assert text.startswith("★") == is_best
                marked += is_best
    assert marked >= 15  # every cell where either flight has a value


@pytest.mark.browser
def test_report_renders_in_headless_chromium(browser: Any, flights: dict[str, Path], tmp_path: Path) -> None:
    out = write_report([flights["adaptive"], flights["lqr"]], tmp_path / "comparison.html")
    requests: list[str] = []
    page = browser.new_page()
    try:
        page.on("request", lambda r: requests.append(r.url))
        page.goto(out.resolve().as_uri())
        page.wait_for_load_state("load")
        images = page.eval_on_selector_all(
            "img", "els => els.map(e => [e.complete, e.naturalWidth, e.naturalHeight, e.alt])"
        )
        n_tables = page.eval_on_selector_all("table", "els => els.length")
        metrics_cells = page.eval_on_selector_all("table.metrics td", "els => els.length")
        best = page.eval_on_selector_all("table.metrics td.best", "els => els.length")
        heading = page.inner_text("h1")
        page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
    finally:
        page.close()
    assert [alt for *_, alt in images] == [
        "positions",
        "swing angles",
        "control forces",
        "mass estimate",
        "paths",
    ]
    assert all(done and w > 500 and h > 200 for done, w, h, _ in images)
    assert n_tables >= 6  # steady and last-10-s metrics, scenario, plant, gains, events, conditions
    assert metrics_cells == 4 * 10 + 3 * 10 and best >= 15
    assert "adaptive / case1" in heading and "lqr / case1" in heading
    assert all(u.startswith(("file:", "data:")) for u in requests), requests
    assert (tmp_path / "report.png").stat().st_size > 50_000


def test_recovered_flight_is_marked_in_its_report(tmp_path: Path) -> None:
    sc = dataclasses.replace(case(1), duration=30.0, control_rate=250.0, physics_rate=250.0)
    rec = start_recorder(tmp_path, flight_metadata(sc, "adaptive", "sim"))
    # Fly only part of it, then stop as a crash would (the journal stays behind, unlocked).
    short = dataclasses.replace(sc, duration=6.0)
    fly_sim(short, "adaptive", rec)
    rec.abort()
    assert recover(tmp_path).action == "recovered"
    page = render_report([read_log(tmp_path)])
    assert "recovered flight" in page and "ends at t = 6.000 s" in page


def test_a_case4_flight_cut_before_its_disturbance_is_recovered_but_not_reported(tmp_path: Path) -> None:
    folder = tmp_path / "c4"
    sc = dataclasses.replace(case(4), control_rate=250.0, physics_rate=250.0)

    class CrashError(Exception):
        pass

    class CrashAt10s(FlightRecorder):
        def append(self, t, *args, **kwargs):  # type: ignore[no-untyped-def]
            if t > 10.0:  # the program dies before the disturbance (t0 = 19.5 s)
                raise CrashError
            super().append(t, *args, **kwargs)

    rec = CrashAt10s(with_truth=True, journal=folder, metadata=flight_metadata(sc, "adaptive", "sim"))
    with pytest.raises(CrashError):
        fly_sim(sc, "adaptive", rec)
    rec.abort()
    res = run_cli("recover", str(folder), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "recovered 2501 control ticks" in res.stdout and "no metrics or report" in res.stdout
    assert read_log(folder).metadata["recovered"] is True and not (folder / "metrics.json").exists()
    res = run_cli("report", str(folder), cwd=tmp_path)
    assert res.returncode == 2 and "too short to settle" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=5000),
    st.integers(1, 400),
)
def test_decimation_keeps_the_extremes_in_time_order(values: list[float], buckets: int) -> None:
    y = np.array(values)
    t = np.arange(y.size) * 0.01
    td, yd = decimate_minmax(t, y, buckets)
    assert td.size <= max(y.size, 2 * buckets + 4)
    assert yd.max() == y.max() and yd.min() == y.min()
    assert np.all(np.diff(td) >= 0) and td[0] == t[0] and td[-1] == t[-1]
    assert np.array_equal(yd, y[np.rint(td / 0.01).astype(int)])  # real samples, not interpolated


# ------------------------------------------------------------------------------------------- bad input


def bad_logs(src: Path, d: Path) -> dict[str, Path]:
    """Broken variants of the real log ``src``."""
    good = (src / "flight.parquet").read_bytes()
    table = pq.read_table(src / "flight.parquet")
    out: dict[str, Path] = {}
    out["truncated"] = d / "truncated.parquet"
    out["truncated"].write_bytes(good[: len(good) // 2])
    out["corrupt"] = d / "corrupt.parquet"
    out["corrupt"].write_bytes(b"PAR1" + bytes(range(256)) * 40 + b"PAR1")
    out["foreign"] = d / "foreign.parquet"
    pq.write_table(pa.table({"a": [1, 2, 3]}), out["foreign"])
    out["missing-columns"] = d / "missing.parquet"
    pq.write_table(table.drop_columns(["x", "gamma_y"]), out["missing-columns"])
    out["empty"] = d / "empty.parquet"
    pq.write_table(table.slice(0, 0), out["empty"])
    out["too-short"] = d / "short.parquet"
    pq.write_table(table.slice(0, 250), out["too-short"])  # 0.5 s at 500 Hz
    out["not-numbers"] = d / "strings.parquet"
    i = table.column_names.index("x")
    meta = table.schema.metadata
    pq.write_table(
        table.set_column(i, "x", pa.array(["a"] * table.num_rows)).replace_schema_metadata(meta),
        out["not-numbers"],
    )
    out["bad-metadata"] = d / "badmeta.parquet"
    pq.write_table(table.replace_schema_metadata({b"swingfree": b"{not json"}), out["bad-metadata"])
    out["no-such-file"] = d / "nothing-here.parquet"
    return out


def test_bad_files_give_one_line_and_status_2(flights: dict[str, Path], tmp_path: Path) -> None:
    cases = bad_logs(flights["adaptive"], tmp_path)
    messages = {
        "foreign": "not a swingfree flight log",
        "missing-columns": "missing columns x, gamma_y",
        "empty": "the flight is empty",
        "too-short": "too short to settle",
        "not-numbers": "not numbers",
        "no-such-file": "no such file",
    }
    for i, (name, path) in enumerate(cases.items()):
        run = run_cli if i == 0 else run_cli_in_process  # one real process; the rest without its start-up
        res = run("report", str(path), "--out", str(tmp_path / "r.html"), cwd=tmp_path)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2, (name, res.stderr)
        assert len(lines) == 1 and "Traceback" not in res.stderr, (name, res.stderr)
        assert lines[0].startswith("swingfree report: error: ") and path.name in lines[0], name
        assert messages.get(name, "") in lines[0], (name, lines[0])
        assert not (tmp_path / "r.html").exists()
    for i, name in enumerate(("truncated", "missing-columns", "not-numbers")):
        run = run_cli if i == 0 else run_cli_in_process
        res = run("export", str(cases[name]), "--format", "mcap", cwd=tmp_path)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, (name, res.stderr)


def test_report_cli_writes_next_to_the_log_and_compares(flights: dict[str, Path], tmp_path: Path) -> None:
    res = run_cli("report", str(flights["lqr"]), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (flights["lqr"] / "report.html").exists() and "report.html" in res.stdout
    res = run_cli_in_process(  # the comparison in this process (report's real process: the line above)
        "report", str(flights["adaptive"]), str(flights["lqr"] / "flight.parquet"), cwd=tmp_path
    )
    assert res.returncode == 0, res.stderr
    page = (tmp_path / "comparison.html").read_text()
    assert "adaptive / case1" in page and "lqr / case1" in page and 'class="best"' in page
    json.loads((flights["lqr"] / "metrics.json").read_text())
