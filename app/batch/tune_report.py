"""What a tuning run found: the cases flown with the default and the tuned gains, against the targets.

``evaluate_cases`` flies each case on its configured plant with both sets of adaptive gains (and the LQR on
each case for reference) in one engine batch; ``tune.html`` shows the convergence, the gains side by side,
the metrics of every case for both, the target verdicts and the paper's gain-condition verdicts. A flight
whose state left the model (``app.batch.diverged``) is marked ``diverged`` in the tables and counted in the
titles, and a candidate with one is left out of the convergence plot (counted in its title).
"""

from __future__ import annotations

import dataclasses
import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from matplotlib.figure import Figure

from app.batch import diverged
from app.batch.engines import Engine, run_all
from app.batch.html_page import RawHtml, figure_html, fmt, page, table_html
from app.batch.tune import TuneRun, TuneSetup
from core.conditions import evaluate
from core.engine import SUMMARY_COLUMNS, FlightSpec, Supervision
from core.metrics import AXES
from core.params import GAIN_NAMES, Gains, as_dict
from core.scenarios import Scenario

#: The paper's published adaptive ``T_a`` (s), Tables 1-4, axes x, y, z, gamma_x, gamma_y.
PAPER_ADAPTIVE_T_A: dict[int, tuple[float, ...]] = {
    1: (4.785, 7.495, 4.192, 3.961, 9.019),
    2: (4.326, 7.519, 9.799, 3.560, 9.932),
    3: (8.973, 10.09, 3.215, 10.409, 12.792),
    4: (2.908, 2.709, 0.0, 4.490, 6.299),
}
#: Our LQR baseline's ``T_a`` (s) on case 1 (issue 9's target, as measured when it was filed).
OUR_LQR_CASE1_T_A: tuple[float, ...] = (3.89, 5.34, 0.71, 3.98, 7.04)
METRIC_ROWS = ("T_a", "sigma_d", "M_r")


def evaluate_cases(
    cases: Mapping[int, Scenario],
    default: Gains,
    tuned: Gains,
    engine: Engine,
    supervision: Supervision | None = None,
) -> dict[int, dict[str, dict[str, float]]]:
    """Per case: ``{"default"|"tuned"|"lqr": {"T_a.x": s, ..., "ok": 1.0}}`` on the case's configured plant,
    flown as ``swingfree fly`` flies it (under vehicle limits: the station, with ``supervision``, by default
    the default settings)."""
    used = supervision if supervision is not None else Supervision()
    keys = [(n, who) for n in cases for who in ("default", "tuned", "lqr")]
    specs = []
    for n, who in keys:
        sc = cases[n]
        gains = tuned if who == "tuned" else default
        specs.append(
            FlightSpec(
                dataclasses.replace(sc, gains=gains),
                "lqr" if who == "lqr" else "adaptive",
                0,
                used,
                station=True,
            )
        )
    out: dict[int, dict[str, dict[str, float]]] = {n: {} for n in cases}
    for indices, summary in run_all(engine, specs, chunk=len(specs)):
        for k, i in enumerate(indices):
            n, who = keys[i]
            out[n][who] = {c: float(np.asarray(summary.columns[c])[k]) for c in SUMMARY_COLUMNS}
    return out


def beats(value: float, target: float) -> bool:
    """Whether an adjusting time ``value`` (s, NaN = not settled) beats ``target`` (s); 0 is matched by 0."""
    if not np.isfinite(value):
        return False
    return value <= target if target == 0.0 else value < target


def target_rows(results: Mapping[int, Mapping[str, Mapping[str, float]]]) -> list[dict[str, Any]]:
    """One row per (case, reference, axis): tuned ``T_a`` against the paper's (every case) and our LQR (case 1)."""
    rows: list[dict[str, Any]] = []
    for n, res in results.items():
        refs = [("paper adaptive", PAPER_ADAPTIVE_T_A.get(n))]
        if n == 1:
            refs.append(("our LQR", OUR_LQR_CASE1_T_A))
        for ref_name, ref in refs:
            if ref is None:
                continue
            at = res["tuned"].get(diverged.COLUMN, math.nan)
            for axis, target in zip(AXES, ref, strict=True):
                v = res["tuned"][f"T_a.{axis}"]
                rows.append(
                    {
                        "case": n,
                        "reference": ref_name,
                        "axis": axis,
                        "target": target,
                        "tuned": v,
                        "margin": target - v if np.isfinite(v) else float("nan"),
                        "met": beats(v, target),
                        "diverged_at": float(at) if math.isfinite(at) else None,
                    }
                )
    return rows


def trials_table(run: TuneRun, names: Sequence[str]) -> pa.Table:
    """``trials.parquet``: one row per candidate (gains under ``gains.<name>``, objective in s)."""
    t = run.trials
    cols: dict[str, Any] = {
        "trial": pa.array([x.number for x in t], pa.int64()),
        "generation": pa.array([x.generation for x in t], pa.int64()),
    }
    for n in names:
        cols[f"gains.{n}"] = pa.array([x.gains[n] for x in t], pa.float64())
    cols["objective"] = pa.array([x.objective for x in t], pa.float64())
    cols["mean_score"] = pa.array([x.mean_score for x in t], pa.float64())
    cols["worst_score"] = pa.array([x.worst_score for x in t], pa.float64())
    cols["passes_conditions"] = pa.array([x.passes_conditions for x in t], pa.bool_())
    cols["diverged"] = pa.array([x.diverged for x in t], pa.int64())
    cols["wall_s"] = pa.array([x.wall_s for x in t], pa.float64())
    return pa.table(cols)


def write_trials(path: Path, run: TuneRun, names: Sequence[str]) -> None:
    pq.write_table(trials_table(run, names), path)


def convergence_figure(run: TuneRun) -> Figure:
    """The objective of each candidate and the best so far, over the candidates none of whose flights
    diverged (how many had one is in the title: their objective scores no real flight)."""
    obj = np.array([x.objective for x in run.trials])
    kept = np.array([x.diverged == 0 for x in run.trials], dtype=bool)
    fig = Figure(figsize=(7.5, 4.0))
    ax = fig.add_subplot()
    if kept.any():
        trial = np.arange(obj.size)
        ax.scatter(trial[kept], obj[kept], s=4, alpha=0.35, color="#7f7f7f", label="candidate")
        ax.plot(trial[kept], np.minimum.accumulate(obj[kept]), color="#1f4fd8", label="best so far")
        finite = obj[kept & np.isfinite(obj)]
        if finite.size:
            ax.set_ylim(0.9 * float(finite.min()), float(np.percentile(finite, 90)) * 1.1)
        ax.legend()
    note = diverged.left_out(int(np.sum(~kept)), "candidates with a diverged flight")
    if note:
        ax.set_title(note, fontsize=9)
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (s)")
    ax.grid(alpha=0.3)
    return fig


def _metric_value(res: Mapping[str, float], row: str, axis: str) -> float:
    return res[f"{row}.{axis}"]


def _diverged_at(res: Mapping[str, float]) -> str | None:
    """``diverged at T s`` for a flight whose state left the model, else None."""
    return diverged.label(res.get(diverged.COLUMN))


def _bad(text: str) -> RawHtml:
    return RawHtml(f'<span class="bad">{html.escape(text)}</span>')


def case_tables(results: Mapping[int, Mapping[str, Mapping[str, float]]]) -> str:
    parts = []
    for n, res in results.items():
        header = ["metric", "gains", *AXES]
        rows: list[list[Any]] = []
        for row in METRIC_ROWS:
            for who in ("default", "tuned", "lqr"):
                label = {"default": "adaptive, default", "tuned": "adaptive, tuned", "lqr": "LQR"}[who]
                gone = _diverged_at(res[who])
                cells: list[Any] = []
                for axis in AXES:
                    v = _metric_value(res[who], row, axis)
                    if gone is not None:  # no metric measures a flight that left the model
                        cells.append(_bad("diverged"))
                    elif row == "T_a" and who == "tuned" and n in PAPER_ADAPTIVE_T_A:
                        target = PAPER_ADAPTIVE_T_A[n][AXES.index(axis)]
                        cls = "good" if beats(v, target) else "bad"
                        cells.append(RawHtml(f'<span class="{cls}">{fmt(v)}</span>'))
                    else:
                        cells.append(v)
                rows.append([f"{row}", label, *cells])
        if n in PAPER_ADAPTIVE_T_A:
            rows.append(["T_a", "paper, adaptive", *PAPER_ADAPTIVE_T_A[n]])
        if n == 1:
            rows.append(["T_a", "our LQR (issue 9)", *OUR_LQR_CASE1_T_A])
        ok = " ".join(
            f"{w}: {_diverged_at(res[w]) or ('ok' if res[w]['ok'] else 'NOT ok')}"
            for w in ("default", "tuned", "lqr")
        )
        swing = (
            "the tuned flight diverged"
            if _diverged_at(res["tuned"])
            else f"max swing tuned {res['tuned']['max_swing_deg']:.3g} deg, max tilt {res['tuned']['max_tilt_deg']:.3g} deg"
        )
        n_gone = sum(_diverged_at(res[w]) is not None for w in ("default", "tuned", "lqr"))
        title = f"Case {n}" + (f" ({n_gone} of 3 flights diverged)" if n_gone else "")
        parts.append(
            f"<h3>{title}</h3>" + table_html(header, rows, left=2) + f'<p class="note">{ok}; {swing}.</p>'
        )
    return "".join(parts)


def conditions_section(cases: Mapping[int, Scenario], default: Gains, tuned: Gains) -> str:
    rows = []
    for n, sc in cases.items():
        for who, g in (("default", default), ("tuned", tuned)):
            gc = evaluate(g, sc.plant, initial_error=sc.initial_error())
            failed = ", ".join(c.name for c in gc.failed) or "none"
            rows.append(
                [
                    f"case {n}",
                    who,
                    "pass" if gc.all_passed else "fail",
                    len(gc.inequalities) - len(gc.failed),
                    len(gc.inequalities),
                    failed,
                ]
            )
    return (
        "<h2>The paper's gain conditions</h2>"
        + table_html(["case", "gains", "verdict", "passed", "of", "failed"], rows, left=2)
        + '<p class="note">Sufficient, not necessary (see <code>swingfree check-gains</code>).</p>'
    )


def render_tune_report(
    setup: TuneSetup,
    run: TuneRun,
    cases: Mapping[int, Scenario],
    results: Mapping[int, Mapping[str, Mapping[str, float]]],
    info: Mapping[str, Any],
) -> str:
    tuned = Gains(**{**as_dict(setup.base_gains), **(run.best.gains if run.best else {})})
    targets = target_rows(results)
    met = sum(r["met"] for r in targets)
    n_gone = sum(t.diverged > 0 for t in run.trials)
    body = [
        f"<p>{len(run.trials)} candidates ({html.escape(str(info['sampler']))}, objective "
        f"{html.escape(str(info['objective']))}) in {run.wall_s:.1f} s, {run.flights_flown} flights of "
        f"{len(setup.flights)} per candidate (cases {', '.join(map(str, cases))}, {info['samples']} plants each, "
        f"limits {html.escape(str(info['limits']))}), seed {info['seed']}"
        + (' <b class="bad">(interrupted)</b>' if run.interrupted else "")
        + ".</p>",
        f"<p>Candidates with a diverged flight (the state left the model; scored as unsettled, left out of the "
        f"plot): {n_gone} of {len(run.trials)}"
        + (f'; the best has <b class="bad">{run.best.diverged}</b>' if run.best and run.best.diverged else "")
        + ".</p>",
        f"<p>Best objective {fmt(run.best.objective if run.best else None)} s. Targets met: <b>{met} of {len(targets)}</b> "
        "(tuned T_a below the paper's adaptive T_a on every axis of each case, and below our LQR on case 1).</p>",
        figure_html(
            convergence_figure(run), "convergence", "objective of each candidate and the best so far"
        ),
        "<h2>Gains</h2>",
        table_html(
            ["gain", "default", "tuned", "searched from", "to"],
            [
                [n, getattr(setup.base_gains, n), getattr(tuned, n), *(setup.box.get(n, (None, None)))]
                for n in GAIN_NAMES
            ],
        ),
        "<h2>Cases 1-4 on their configured plants</h2>",
        case_tables(results),
        "<h2>Targets</h2>",
        table_html(
            ["case", "reference", "axis", "target T_a (s)", "tuned T_a (s)", "margin (s)", "met"],
            [
                [
                    r["case"],
                    r["reference"],
                    r["axis"],
                    r["target"],
                    r["tuned"] if r["diverged_at"] is None else _bad(str(diverged.label(r["diverged_at"]))),
                    r["margin"],
                    r["met"],
                ]
                for r in targets
            ],
            left=3,
        ),
        conditions_section(cases, setup.base_gains, tuned),
    ]
    return page("Tuning the adaptive gains", "".join(body))


def write_tune_report(path: Path, text: str) -> None:
    tmp = path.with_suffix(".html.tmp")
    tmp.write_text(text)
    tmp.replace(path)
