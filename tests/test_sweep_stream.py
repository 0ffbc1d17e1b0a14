"""Sweeps of any count in bounded memory (issue 27): specs built a chunk at a time, rows streamed to
``sweep.parquet`` in row groups as chunks finish, and ``sweep.html`` gathered from the file a batch of rows at
a time. What the stream writes must be what the whole batch gives."""

from __future__ import annotations

import itertools
import math
import tomllib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from app.batch import sweep_summary
from app.batch.engines import LocalEngine, dealt
from app.batch.spec import (
    SweepSpec,
    parse_random,
    parse_vary,
    random_draws,
    scenario_builder,
    scenario_of,
    value_chunks,
)
from app.batch.sweep import METRIC_COLUMNS, TABLE, read_sweep, row_flight, run_sweep
from app.batch.sweep_report import render_sweep_report
from core.engine import run_batch
from core.params import ParameterError

ROOT = Path(__file__).resolve().parents[1]
TUNED = {
    f"gains.{k}": v
    for k, v in tomllib.loads((ROOT / "docs" / "tuned-gains.toml").read_text())["gains"].items()
}


def small_spec(**changes: object) -> SweepSpec:
    """A grid of two gains times draws of two names (one normal): 2 x 3 points x 4 samples = 24 flights."""
    fields: dict[str, object] = {
        "case": 1,
        "controller": "adaptive",
        "base": {"scenario.duration": 12.0},
        "vary": (parse_vary("gains.k_dgx=0.5,1.5"), parse_vary("gains.k_px=2:5:3")),
        "random": (parse_random("plant.m_p=U(0.05,0.3)"), parse_random("gains.k_dy=N(4,0.3)")),
        "samples": 4,
        "seed": 5,
    }
    fields.update(changes)
    return SweepSpec(**fields)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def streamed(tmp_path_factory: pytest.TempPathFactory) -> tuple[SweepSpec, Path]:
    spec = small_spec()
    out = tmp_path_factory.mktemp("stream") / "sw"
    run_sweep(spec, LocalEngine(chunk=5), out, row_group=8)  # chunks of 5 gathered into row groups of >= 8
    return spec, out


def test_the_name_columns_come_a_chunk_at_a_time_as_the_whole_draw() -> None:
    spec = small_spec()
    grid = [p for p in itertools.product(*(v.values for v in spec.vary)) for _ in range(spec.samples)]
    draws = random_draws(spec)  # every name's draws at once, one name after the other
    for size in (1, 5, 7, 24, 100):
        got: dict[str, list[object]] = {name: [] for name in spec.names}
        flights: list[int] = []
        for chunk, values in value_chunks(spec, size):
            flights += list(chunk)
            assert all(len(v) == len(chunk) <= size for v in values.values())
            for name, v in values.items():
                got[name] += v
        assert flights == list(range(24))
        assert got["gains.k_dgx"] == [p[0] for p in grid] and got["gains.k_px"] == [p[1] for p in grid]
        assert got["plant.m_p"] == draws["plant.m_p"].tolist()
        assert got["gains.k_dy"] == draws["gains.k_dy"].tolist()


def test_a_streamed_sweep_holds_the_rows_of_the_whole_batch_in_several_row_groups(
    streamed: tuple[SweepSpec, Path],
) -> None:
    spec, out = streamed
    file = pq.ParquetFile(out / TABLE)
    assert file.metadata.num_row_groups == 3  # 10 + 10 + 4 rows
    assert [file.metadata.row_group(k).num_rows for k in range(3)] == [10, 10, 4]
    table = pq.read_table(out / TABLE)
    assert table.column_names == ["flight", *spec.names, *METRIC_COLUMNS]
    assert table.schema.field("flight").type == pa.int64() and table.schema.field("ok").type == pa.bool_()
    assert table.column("flight").to_pylist() == list(range(24))
    # The same flights rebuilt one by one (as fly --from-sweep does) and flown in one batch of all 24.
    specs = [row_flight(out, i)[0] for i in range(24)]
    whole = run_batch(specs)
    rows = table.to_pydict()
    for column in METRIC_COLUMNS:
        want = np.asarray(whole.columns[column])
        got = rows[column]
        for i in range(24):
            if column == "ok":
                assert got[i] is bool(want[i]), (column, i)
            elif math.isfinite(float(want[i])):
                assert got[i] == float(want[i]), (column, i)  # bit for bit: the same compiled flights
            else:
                assert got[i] is None, (column, i)  # not settled, undefined: null
    assert sum(v is not None for v in rows["T_a.x"]) >= 12 and all(rows["ok"])  # settled, compared


def test_one_row_is_read_alone_and_a_missing_one_is_named(streamed: tuple[SweepSpec, Path]) -> None:
    _, out = streamed
    info, record = read_sweep(out, 17)
    assert record["flight"] == 17 and info["flights"] == 24
    with pytest.raises(ValueError, match=r"has no row 99 \(flights 0-23\)"):
        read_sweep(out, 99)


def test_the_report_gathered_in_small_batches_is_the_report_of_the_whole_table(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Two numeric names (heat maps), draws (histograms), and k_py = 100 on the tuned gains: diverged rows.
    spec = small_spec(
        case=1,
        base={**TUNED, "scenario.duration": 30.0},
        vary=(parse_vary("gains.k_py=1.5,100"), parse_vary("gains.k_dgx=0.5,1.5")),
        random=(parse_random("plant.m_p=U(0.05,0.1)"),),
        samples=3,
    )
    out = tmp_path / "sw"
    run_sweep(spec, LocalEngine(chunk=4), out, report=False)
    info, _ = read_sweep(out, 0)
    table = pq.read_table(out / TABLE)
    assert 0 < sum(v is not None for v in table.column("diverged_at").to_pylist()) < table.num_rows
    whole = render_sweep_report(table, info)  # one batch of every row
    monkeypatch.setattr(sweep_summary, "READ_ROWS", 5)
    assert render_sweep_report(out / TABLE, info) == whole  # 3 batches from the file: the same page
    summary = sweep_summary.summarise(out / TABLE, info)
    assert summary.rows == 12 and summary.diverged == 6
    assert summary.hist["max_swing_deg"].finite == 6  # diverged rows left out of the distributions
    assert "diverged at" in whole  # the worst rows are marked
    assert "diverged (the state left the model; no metrics): 6" in whole


def test_flights_are_dealt_to_the_threads_in_turn_and_every_flight_once() -> None:
    assert dealt(5, 2).tolist() == [0, 2, 4, 1, 3]  # thread 0's block: 0, 2, 4; thread 1's: 1, 3
    for n, threads in ((0, 2), (1, 2), (7, 3), (256, 2), (10, 16)):
        assert sorted(dealt(n, threads).tolist()) == list(range(n))


def test_a_flight_the_engine_refuses_keeps_the_rows_before_it_or_leaves_nothing(tmp_path: Path) -> None:
    # eq 17: eps_x must exceed |e_x(0)| = 1 m on case 1; the engine refuses such a flight when its chunk flies.
    late = small_spec(
        vary=(parse_vary("gains.eps_x=3,0.5"),), random=(parse_random("plant.m_p=U(0.05,0.3)"),)
    )
    with pytest.raises(
        ParameterError, match=r"must exceed .* \(the 4 rows before it are kept in .*sweep\.parquet\)"
    ):
        run_sweep(late, LocalEngine(chunk=4), tmp_path / "late", report=False)
    assert pq.read_table(tmp_path / "late" / TABLE).column("flight").to_pylist() == [0, 1, 2, 3]
    info, _ = read_sweep(tmp_path / "late", 0)
    assert info["partial"] is True and info["flights_done"] == 4
    first = small_spec(
        vary=(parse_vary("gains.eps_x=0.5,3"),), random=(parse_random("plant.m_p=U(0.05,0.3)"),)
    )
    with pytest.raises(ParameterError, match="must exceed") as refused:
        run_sweep(first, LocalEngine(chunk=4), tmp_path / "first", report=False)
    assert "kept" not in str(refused.value) and not (tmp_path / "first").exists()


def test_the_fast_scenario_of_a_flight_is_the_scenario_of_its_values() -> None:
    base = {
        "scenario.duration": 7.0,
        "scenario.limits": "vehicle",
        "gains.k_px": "3.5",
        "scenario.wind": "0.5,0,0",
    }
    for spec in (
        small_spec(base=base),  # gains and plant names: the fast path
        small_spec(base=base, random=()),  # gains only, shared by a grid point's flights
        small_spec(vary=(parse_vary("scenario.gamma_x0=0,5"),)),  # a scenario name: scenario_of itself
    ):
        build = scenario_builder(spec)
        for _, values in value_chunks(spec, 7):
            for k in range(len(next(iter(values.values())))):
                one = {name: column[k] for name, column in values.items()}
                assert build(one) == scenario_of(spec, one)
