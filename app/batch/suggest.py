"""``swingfree suggest``: gains proposed from the flight itself (issue 25, section 3).

1. The plant is identified from the flights (``app.replay.identified_lag.identify_with_lag``: ``m_p``, ``l``,
   the drag coefficients and, for flights with an attitude, the lag ``attitude_tau``, each with its 95 %
   interval).
2. The last flight's scenario (start, target, duration, disturbance, limits, plant model, wind, faults,
   seeds: its ``scenario_record``, rebuilt as ``swingfree replay`` does; a live flight from its first tracked
   state) is put on the identified plant, or given the mission of ``mission``. The tuning flights are that
   scenario on the identified plant and on ``samples - 1`` plants drawn inside the intervals (uniform in
   each identifiable parameter's interval; a parameter the flights do not identify is drawn with
   ``tune``'s spread around its logged value: ``m_p`` x LogU[0.5, 2], ``l`` x U[0.9, 1.1], drag x
   LogU[0.5, 2]). ``app.batch.tune`` searches the adaptive gains on them (CMA-ES from the current gains,
   every generation one engine batch, each flight flown as the station flies it), scored as ``tune``
   scores: the mean over the plants of the sum of the five ``T_a`` in s (unsettled: the duration; the
   slack penalty), or on a mission the sum over legs of every axis's ``T_a`` with its failsafe penalty.
3. The current gains (the last flight's metadata ``gains``) are evaluated on the same plants by the same
   function, so they are a candidate like any other: a suggestion is made only when the best candidate's
   objective is strictly below theirs. Otherwise nothing is proposed and the message says so.
4. Both gain sets are flown on the identified plant alone (what ``swingfree fly`` would do on it): their
   predicted metrics, side by side, go into ``suggest.json`` and ``report.md``; the proposed gains into
   ``suggested.toml`` (a ``[gains]`` table, loadable with ``swingfree fly --config``).

``suggest`` holds no global state and prints nothing; it reports through ``progress(fraction, line)``. The
compiled batches it runs take the engines' batch lock (``app.batch.engines.run_chunk``), so a dashboard may
call it from a worker thread.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.batch.engines import LocalEngine, LocalJob, run_chunk
from app.batch.score import flight_score, mission_score
from app.batch.suggest_report import report_markdown
from app.batch.tune import (
    DRAG_FACTORS,
    DRAG_NAMES,
    LENGTH_FACTORS,
    MASS_FACTORS,
    TuneRun,
    TuneSetup,
    candidate_gains,
    evaluate_generation,
    gains_toml,
    search_box,
    tune,
)
from app.config import load_mission, with_mission
from app.errors import LogError
from app.recording.logfile import FlightLog, read_log
from app.replay.closed_loop import recorded_flight_seed, recorded_settings, replay_scenario
from app.replay.identified import identification_json, identified_plant
from app.replay.identified_lag import identify_with_lag, lag_json
from app.station.settings import LiveSettings, check_mission
from core.engine import BatchSummary, FlightSpec, Supervision
from core.identify import Identification
from core.identify_lag import LAG_NAME
from core.metrics import AXES, compute_metrics
from core.params import Gains, ParameterError, PlantParams, as_dict, field_meta, with_values
from core.scenarios import Scenario

#: The gains searched (``swingfree tune``'s default set): k_p, k_d, k_dg per axis, alpha and kappa.
GAINS_SEARCHED: tuple[str, ...] = (
    "k_px",
    "k_py",
    "k_pz",
    "k_dx",
    "k_dy",
    "k_dz",
    "k_dgx",
    "k_dgy",
    "alpha",
    "kappa_x",
    "kappa_y",
    "kappa_z",
)
#: What the search leaves of the time limit for the predictions and the files after it: this many times the
#: time the current gains' evaluation took (measured, not guessed), and at least ``RESERVE_MIN_S`` s.
RESERVE_EVALUATIONS = 3.0
RESERVE_MIN_S = 1.0
#: Objectives closer than this (s) count as equal: "strictly better" is beyond floating-point noise.
OBJECTIVE_TOL = 1e-9
MAX_TRIALS = 1_000_000
DEFAULT_TIME_LIMIT_S = 60.0
DEFAULT_SAMPLES = 4

Progress = Callable[[float, str], None]


@dataclass(frozen=True, slots=True)
class SuggestResult:
    """What ``suggest`` found.

    ``proposed``: the suggestion is strictly better than the current gains on the predicted objective.
    ``message``: one line saying what was found. ``gains``: the full suggested gain set (``core.params.Gains``
    names, their units) or None. ``current_gains``: the full current set. ``predicted``: ``{"current":
    M, "suggested": M | None}`` on the identified plant, each ``M`` as in ``predicted_metrics``.
    ``plant``: the identified plant, ``{name: {"value", "ci": [lo, hi], "identifiable", "unit"}}`` (kg, m,
    N s/m, N m s/rad; ``attitude_tau`` s when fitted). ``flown``: the last flight's recorded ``T_a`` per axis
    (s, None: not settled; empty with ``mission``, another scenario than the one flown). ``scenario``: the
    scenario's name; ``objective``: what the objective is, in words. ``trials``: candidates evaluated (the
    current gains included); ``wall_s``: the whole run (s); ``files``: the files written, by name
    (``suggested.toml`` only when proposed)."""

    proposed: bool
    message: str
    gains: dict[str, float] | None
    current_gains: dict[str, float]
    predicted: dict[str, Any]
    plant: dict[str, Any]
    flown: dict[str, float | None]
    scenario: str
    objective: str
    trials: int
    wall_s: float
    files: dict[str, Path]


@dataclass
class _LockedEngine(LocalEngine):
    """The local engine through ``run_chunk``: one compiled batch at a time in the process (numba's threading
    layer is not reentrant), on this process's CPUs."""

    def completed(self, jobs: Sequence[LocalJob]) -> Iterator[tuple[LocalJob, BatchSummary]]:
        for job in jobs:
            yield job, run_chunk(job.specs)


def _quiet(fraction: float, line: str) -> None:
    del fraction, line


def _check_options(time_limit_s: float, samples: int, popsize: int | None) -> None:
    if not (isinstance(time_limit_s, int | float) and math.isfinite(time_limit_s) and time_limit_s > 0):
        raise ParameterError(f"--time-limit must be a positive number of seconds, got {time_limit_s:g}")
    if samples < 1:
        raise ParameterError(f"--samples must be at least 1, got {samples}")
    if popsize is not None and popsize < 4:
        raise ParameterError(f"--popsize must be at least 4 (CMA-ES), got {popsize}")


def read_flights(flights: Sequence[str | Path]) -> list[FlightLog]:
    """The flights' logs (folders or ``flight.parquet`` files); ``LogError`` for anything that is not one."""
    if not flights:
        raise LogError("no flight given")
    return [read_log(f) for f in flights]


def check_adaptive(log: FlightLog) -> None:
    """``ParameterError`` unless ``log`` flew the adaptive law (the one whose gains are tuned)."""
    law = log.metadata.get("controller", "adaptive")
    if law != "adaptive":
        raise ParameterError(f"{log.path}: flown with the {law} law; suggest tunes the adaptive law's gains")


def current_gains(log: FlightLog, sc: Scenario) -> Gains:
    """The gains of the log's metadata (``gains``) over the scenario's, as a full set."""
    check_adaptive(log)
    gains = log.metadata.get("gains")
    if not isinstance(gains, dict):
        raise LogError(f"{log.path}: the log's metadata has no gains")
    try:
        return with_values(sc.gains, gains)
    except ParameterError as exc:
        raise LogError(f"{log.path}: the log's gains: {exc}") from None


def plant_overrides(ident: Identification) -> dict[str, object]:
    """Dotted overrides that put a scenario on the identified plant (``plant.*``; with an identified lag
    ``scenario.plant_model = attitude`` and ``scenario.attitude_tau``, clipped to [0, 5] s)."""
    out: dict[str, object] = {f"plant.{k}": v for k, v in identified_plant(ident).items()}
    lag = ident.lag
    if lag is not None and lag.identifiable and lag.value is not None:
        out["scenario.plant_model"] = "attitude"
        out[f"scenario.{LAG_NAME}"] = min(max(lag.value, 0.0), 5.0)
    return out


def _inside(name: str, value: float) -> float:
    """``value`` clipped into the admissible range of plant parameter ``name`` (an open minimum: just above)."""
    meta = field_meta(PlantParams, name)
    lo, hi = float(meta["min"]), float(meta["max"])
    if meta.get("min_open") and value <= lo:
        return lo + 1e-6 * max(abs(hi - lo), 1.0)
    return min(max(value, lo), hi)


def plant_draws(sc: Scenario, ident: Identification, samples: int, seed: int) -> list[Scenario]:
    """``sc`` (on the identified plant) first, then ``samples - 1`` plants drawn inside the intervals (module
    docstring): an identifiable parameter uniform in its 95 % interval, the others with ``tune``'s spread."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5A66]))
    out = [sc]
    spread = {"m_p": ("log", MASS_FACTORS), "l": ("lin", LENGTH_FACTORS)}
    spread.update({name: ("log", DRAG_FACTORS) for name in DRAG_NAMES})
    lag = ident.lag
    for _ in range(samples - 1):
        changes: dict[str, object] = {}
        for e in ident.estimates:
            nominal = float(getattr(sc.plant, e.name))
            if e.identifiable and e.ci is not None:
                value = float(rng.uniform(e.ci[0], e.ci[1]))
            elif e.name in spread:
                kind, (lo, hi) = spread[e.name]
                factor = (
                    math.exp(rng.uniform(math.log(lo), math.log(hi)))
                    if kind == "log"
                    else rng.uniform(lo, hi)
                )
                value = nominal * float(factor)
            else:
                continue
            changes[e.name] = _inside(e.name, value)
        drawn = dataclasses.replace(sc, plant=with_values(sc.plant, changes))
        if lag is not None and lag.identifiable and lag.ci is not None and sc.plant_model == "attitude":
            tau = min(max(float(rng.uniform(lag.ci[0], lag.ci[1])), 0.0), 5.0)
            drawn = dataclasses.replace(drawn, attitude_tau=tau)
        out.append(drawn)
    return out


def _value(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def predicted_metrics(
    columns: Mapping[str, np.ndarray], i: int, sc: Scenario, objective: float
) -> dict[str, Any]:
    """Row ``i`` of a batch on the identified plant, as reported: ``T_a``, ``sigma_d``, ``M_r`` per axis (s;
    m or deg; None: not settled), ``max_swing_deg`` and ``max_tilt_deg`` (deg), ``ok``, ``score_s`` (this
    flight's score, s, as the tuner scores it) and ``objective_s`` (the objective over every tuning plant,
    s); on a mission also ``legs`` (``{leg: {axis: T_a s or None}}``), ``mission_done`` and ``failsafes``."""
    row: dict[str, Any] = {
        key: {a: _value(columns[f"{key}.{a}"][i]) for a in AXES} for key in ("T_a", "sigma_d", "M_r")
    }
    row["max_swing_deg"] = _value(columns["max_swing_deg"][i])
    row["max_tilt_deg"] = _value(columns["max_tilt_deg"][i])
    row["ok"] = bool(columns["ok"][i])
    one = {c: np.asarray(columns[c])[i : i + 1] for c in columns}
    if sc.mission is not None:
        holds = tuple(leg.hold_s for leg in sc.mission.legs)
        row["score_s"] = float(mission_score(one, holds)[0])
        row["legs"] = {
            str(k): {a: _value(columns[f"leg{k}.T_a.{a}"][i]) for a in AXES} for k in range(1, len(holds) + 1)
        }
        row["mission_done"] = bool(columns["mission.done"][i])
        row["failsafes"] = _value(columns["mission.failsafes"][i])
    else:
        row["score_s"] = float(flight_score(one, np.array([sc.duration]))[0])
    row["objective_s"] = float(objective)
    return row


def _predict(
    sc: Scenario, gains: Sequence[Gains], supervision: Supervision, seed: int, objectives: Sequence[float]
) -> list[dict[str, Any]]:
    """Each gain set flown on ``sc`` (the identified plant) as the station flies it: ``predicted_metrics``."""
    specs = [
        FlightSpec(dataclasses.replace(sc, gains=g), "adaptive", seed, supervision, station=True)
        for g in gains
    ]
    columns = dict(run_chunk(specs).columns)
    return [predicted_metrics(columns, i, sc, obj) for i, obj in enumerate(objectives)]


def flown_t_a(log: FlightLog) -> dict[str, float | None]:
    """The recorded flight's ``T_a`` per axis (s; None: not settled), counted as ``swingfree metrics`` does."""
    m = compute_metrics(log.measured, t0=float(log.metadata.get("t0", 0.0) or 0.0))
    return {a: m["axes"][a]["T_a"] for a in AXES}


def describe_plant(ident: Identification) -> dict[str, Any]:
    """The identified plant with intervals and units (``SuggestResult.plant``)."""
    out: dict[str, Any] = {}
    for name, entry in (identification_json(ident) | lag_json(ident)).items():
        unit = "s" if name == LAG_NAME else str(field_meta(PlantParams, name)["unit"])
        out[name] = {**entry, "unit": unit}
    return out


def _secs(v: float | None) -> str:
    return "not settled" if v is None else f"{v:.3f} s"


def suggest(
    flights: Sequence[str | Path],
    out: str | Path,
    *,
    mission: str | Path | None = None,
    time_limit_s: float = DEFAULT_TIME_LIMIT_S,
    seed: int = 0,
    samples: int = DEFAULT_SAMPLES,
    popsize: int | None = None,
    progress: Progress | None = None,
) -> SuggestResult:
    """Identify the plant from ``flights``, tune on it, write ``out/suggest.json``, ``out/report.md`` and, when
    a strictly better set is found, ``out/suggested.toml`` (module docstring).

    ``mission``: a mission file (TOML) flown instead of the last flight's own scenario; ``time_limit_s``:
    the whole run's wall time (s, the search stops early enough to finish within it, after at least one
    generation); ``seed``: the plant draws and the search; ``samples``: tuning plants (the identified one
    first); ``popsize``: CMA-ES's candidates per generation (default its own); ``progress(fraction, line)``:
    called at each stage and after each generation, ``fraction`` in [0, 1].

    ``LogError`` (not a flight, no flown samples), ``ConfigError`` (a mission file that cannot be read) and
    ``ParameterError`` (bad options, a mission that cannot be flown, a flight of the LQR) for bad input.
    """
    began = time.monotonic()
    report = progress or _quiet
    _check_options(time_limit_s, samples, popsize)
    paths = [Path(f) for f in flights]
    report(0.0, f"reading {len(paths)} flight(s)")
    logs = read_flights(paths)
    legs = load_mission(Path(mission)) if mission is not None else None
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    last = logs[-1]

    report(0.05, "identifying the plant")
    ident = identify_with_lag(logs)

    report(0.15, "rebuilding the flight's scenario on the identified plant")
    sc, _ = replay_scenario(last, plant_overrides(ident), "logged")
    gains_now = current_gains(last, sc)
    sc = dataclasses.replace(sc, gains=gains_now)
    settings = recorded_settings(last.metadata)
    if legs is not None:
        sc = with_mission(sc, legs, None)
        if sc.limits != "vehicle":
            raise ParameterError(
                "a mission flies through the station: the flight needs scenario.limits=vehicle"
            )
        check_mission(sc, settings or LiveSettings())
    supervision = settings.supervision if settings is not None else Supervision()
    holds = tuple(leg.hold_s for leg in sc.mission.legs) if sc.mission is not None else None
    plants = plant_draws(sc, ident, samples, seed)
    setup = TuneSetup(
        flights=tuple(plants),
        base_gains=gains_now,
        names=GAINS_SEARCHED,
        box=search_box(GAINS_SEARCHED, plants),
        seed=seed,
        supervision=supervision,
        mission_holds=holds,
    )
    engine = _LockedEngine()
    objective_text = (
        f"mean over {samples} plant(s) of the sum over legs of every axis's T_a (s), failsafes penalised"
        if holds is not None
        else f"mean over {samples} plant(s) of the sum of the five T_a (s; unsettled: the {sc.duration:g} s duration)"
    )

    report(0.2, "scoring the current gains")
    eval_start = time.monotonic()
    current_values = {n: float(getattr(gains_now, n)) for n in GAINS_SEARCHED}
    current_obj = evaluate_generation(setup, engine, [current_values])[0][0]
    eval_s = time.monotonic() - eval_start
    reserve = max(RESERVE_MIN_S, RESERVE_EVALUATIONS * eval_s)
    search_limit = max(0.1, time_limit_s - (time.monotonic() - began) - reserve)

    def on_generation(run: TuneRun) -> None:
        best = run.best.objective if run.best is not None else math.nan
        report(
            0.2 + 0.7 * min(1.0, run.wall_s / search_limit),
            f"tuning: {len(run.trials)} candidates, best objective {best:.3f} s "
            f"(current gains {current_obj:.3f} s)",
        )

    run = tune(setup, engine, "cmaes", MAX_TRIALS, search_limit, popsize, on_generation)
    if run.interrupted:  # Ctrl-C in the search: stop, as the command line expects (no files)
        raise KeyboardInterrupt
    best = run.best
    proposed = best is not None and best.objective < current_obj - OBJECTIVE_TOL
    suggested = candidate_gains(setup, best.gains) if proposed and best is not None else None

    report(0.92, "predicting the current and the suggested gains on the identified plant")
    seed_flown = recorded_flight_seed(last.metadata)
    sets = [gains_now] + ([suggested] if suggested is not None else [])
    objectives = [current_obj] + ([best.objective] if suggested is not None and best is not None else [])
    rows = _predict(sc, sets, supervision, seed_flown, objectives)
    predicted: dict[str, Any] = {"current": rows[0], "suggested": rows[1] if suggested is not None else None}

    if suggested is not None and best is not None:
        sw, now = rows[1]["T_a"], rows[0]["T_a"]
        message = (
            f"suggested gains: predicted objective {best.objective:.3f} s against {current_obj:.3f} s for the "
            f"current gains; swing T_a gamma_x {_secs(sw['gamma_x'])}, gamma_y {_secs(sw['gamma_y'])} "
            f"(current {_secs(now['gamma_x'])}, {_secs(now['gamma_y'])})"
        )
    else:
        message = (
            f"the current gains are already as good: none of {len(run.trials)} candidates beat their predicted "
            f"objective {current_obj:.3f} s; nothing proposed"
        )

    report(0.97, "writing the files")
    files = {"suggest.json": out_dir / "suggest.json", "report.md": out_dir / "report.md"}
    toml_path = out_dir / "suggested.toml"
    if suggested is not None:
        stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        comment = [
            f"swingfree suggest, {stamp}: from {', '.join(str(p) for p in paths)} ({sc.name}), "
            f"on the identified plant and {samples - 1} draw(s) inside its intervals, seed {seed}.",
            f"Predicted objective {best.objective if best else math.nan!r} s against {current_obj!r} s for the "
            "current gains. Load with: swingfree fly --config THIS_FILE",
        ]
        toml_path.write_text(gains_toml(suggested, comment), encoding="utf-8")
        files["suggested.toml"] = toml_path
    elif toml_path.exists():
        toml_path.unlink()  # an older suggestion in the same folder would read as this run's
    result = SuggestResult(
        proposed=suggested is not None,
        message=message,
        gains=as_dict(suggested) if suggested is not None else None,
        current_gains=as_dict(gains_now),
        predicted=predicted,
        plant=describe_plant(ident),
        flown=flown_t_a(last) if mission is None else {},
        scenario=sc.name,
        objective=objective_text,
        trials=len(run.trials) + 1,
        wall_s=0.0,
        files=files,
    )
    result = dataclasses.replace(result, wall_s=round(time.monotonic() - began, 3))
    doc = result_json(result, paths, ident, sc, seed, samples) | {"time_limit_s": time_limit_s}
    files["suggest.json"].write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    files["report.md"].write_text(report_markdown(doc), encoding="utf-8")
    report(1.0, message)
    return result


def result_json(
    result: SuggestResult,
    flights: Sequence[Path],
    ident: Identification,
    sc: Scenario,
    seed: int,
    samples: int,
) -> dict[str, Any]:
    """``suggest.json`` (docs/interfaces.md): the finding, the identified plant, the predictions."""
    return {
        "proposed": result.proposed,
        "message": result.message,
        "flights": [str(f) for f in flights],
        "scenario": result.scenario,
        "mission": sc.mission.name if sc.mission is not None else None,
        "plant_model": sc.plant_model,
        "plant": result.plant,
        "identification": {"samples": ident.samples, "residual_rms": ident.residual_rms},
        "objective": result.objective,
        "samples": samples,
        "seed": seed,
        "trials": result.trials,
        "wall_s": result.wall_s,
        "current_gains": result.current_gains,
        "suggested_gains": result.gains,
        "flown": {"T_a": result.flown},
        "predicted": result.predicted,
    }
