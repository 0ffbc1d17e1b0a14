"""``swingfree tune``: search adaptive gains that settle cases 1-4 fastest (``app.batch.tune``)."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import time
from pathlib import Path
from typing import Any

from app.batch.engines import ENGINES
from app.config import load_config, overrides_from
from core.params import ParameterError

NAME = "tune"
HELP = "tune the adaptive gains over cases 1-4 on sampled plants (CMA-ES or TPE, through the engine)"

DEFAULT_GAINS = "k_px,k_py,k_pz,k_dx,k_dy,k_dz,k_dgx,k_dgy,alpha,kappa_x,kappa_y,kappa_z"
#: Overrides under every tuning flight unless the config or ``--set`` say otherwise.
TUNE_DEFAULTS: dict[str, object] = {"scenario.limits": "vehicle"}
LINE_INTERVAL = 5.0
#: What a mission's tune keeps of ``--time-limit`` for the process's start-up and its final flights (s).
MISSION_RESERVE_S = 15.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", default="1,2,3,4", help="cases to fly, comma-separated (default 1,2,3,4)")
    p.add_argument(
        "--case",
        default=None,
        help="tune on one case's mission instead (floor: floor to floor; with --mission any case)",
    )
    p.add_argument(
        "--mission",
        default=None,
        metavar="FILE",
        help="tune on a mission file (TOML): the swing T_a of every leg, failsafes penalised",
    )
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="K=V")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="seconds flown after each case's t0 (default: each case's duration)",
    )
    p.add_argument(
        "--samples", type=int, default=4, help="plants per case, the configured one first (default 4)"
    )
    p.add_argument("--objective", default="mean", help="mean (default), worst or cvar:Q over the flights")
    p.add_argument(
        "--require-conditions", action="store_true", help="only gains that pass the paper's conditions"
    )
    p.add_argument("--sampler", default="cmaes", help="cmaes (CMA-ES, default) or tpe (optuna)")
    p.add_argument("--trials", type=int, default=3000, help="candidates to evaluate at most (default 3000)")
    p.add_argument("--time-limit", type=float, default=None, metavar="S", help="stop before S s of wall time")
    p.add_argument("--popsize", type=int, default=None, help="candidates per generation (default: CMA-ES's)")
    p.add_argument("--gains", default=DEFAULT_GAINS, help=f"gains to search (default {DEFAULT_GAINS})")
    p.add_argument("--seed", type=int, default=0, help="seed of the plants and of the search (default 0)")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default tunes/<UTC time>)")
    p.add_argument("--engine", default="local", help="local (default) or dask")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler, tcp://HOST:8786")


def _cases(text: str) -> list[int]:
    try:
        numbers = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ParameterError(f"--cases must be case numbers like 1,2,3,4, got {text!r}") from None
    if not numbers or any(n not in (1, 2, 3, 4) for n in numbers) or len(set(numbers)) != len(numbers):
        raise ParameterError(f"--cases must be distinct case numbers 1-4, got {text!r}")
    return numbers


def _check(args: argparse.Namespace) -> None:
    from app.batch.tune import SAMPLERS, parse_objective

    if args.samples < 1:
        raise ParameterError(f"--samples must be at least 1, got {args.samples}")
    if args.trials < 1:
        raise ParameterError(f"--trials must be at least 1, got {args.trials}")
    if args.time_limit is not None and not args.time_limit > 0:
        raise ParameterError(f"--time-limit must be positive, got {args.time_limit:g}")
    if args.duration is not None and not args.duration > 0:
        raise ParameterError(f"--duration must be positive, got {args.duration:g}")
    if args.popsize is not None and args.popsize < 2:
        raise ParameterError(f"--popsize must be at least 2, got {args.popsize}")
    if args.sampler not in SAMPLERS:
        raise ParameterError(f"unknown sampler {args.sampler!r} (known: {', '.join(SAMPLERS)})")
    if args.engine not in ENGINES:
        raise ParameterError(f"unknown engine {args.engine!r} (known: {', '.join(ENGINES)})")
    parse_objective(args.objective)


class GenerationLines:
    """One line per generation on a terminal (rewritten), every few seconds otherwise."""

    def __init__(self, trials: int) -> None:
        self.trials = trials
        self.tty = sys.stderr.isatty()
        self.last = -1e9

    def __call__(self, run: Any) -> None:
        now = time.monotonic()
        if not self.tty and now - self.last < LINE_INTERVAL:
            return
        self.last = now
        rate = run.flights_flown / run.wall_s if run.wall_s > 0 else 0.0
        text = (
            f"trial {len(run.trials)}/{self.trials}, best objective {run.best.objective:.3f} s, "
            f"{rate:.0f} flights/s, {run.wall_s:.0f} s"
        )
        sys.stderr.write(("\r" + text + "\x1b[K") if self.tty else text + "\n")
        sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    _check(args)
    if args.case is not None or args.mission is not None:
        return run_mission(args)
    import numpy as np

    from app.batch.diverged import label
    from app.batch.engines import make_engine
    from app.batch.tune import (
        TuneSetup,
        best_gains,
        parse_objective,
        sampled_plants,
        search_box,
        tune,
    )
    from app.batch.tune_report import (
        evaluate_cases,
        render_tune_report,
        target_rows,
    )
    from app.station.settings import live_settings_from_config
    from core.scenarios import apply_overrides, case

    numbers = _cases(args.cases)
    config = load_config(args.config, args.assignments)
    overrides = {**TUNE_DEFAULTS, **overrides_from(config, args.assignments)}
    cases = {n: apply_overrides(case(n), overrides) for n in numbers}
    if args.duration is not None:  # seconds after each case's t0 (case 4: after its kick)
        cases = {
            n: apply_overrides(sc, {"scenario.duration": sc.t0 + args.duration}) for n, sc in cases.items()
        }
    rng = np.random.default_rng(np.random.SeedSequence([args.seed, 0x91A]))
    flights = tuple(sc for n in numbers for sc in sampled_plants(cases[n], args.samples, rng))
    names = tuple(s.strip() for s in args.gains.split(",") if s.strip())
    base = cases[numbers[0]].gains
    setup = TuneSetup(
        flights=flights,
        base_gains=base,
        names=names,
        box=search_box(names, flights),
        objective=parse_objective(args.objective),
        require_conditions=args.require_conditions,
        seed=args.seed,
        supervision=live_settings_from_config(config).supervision,
    )
    out = Path(args.out) if args.out else Path("tunes") / dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    out.mkdir(parents=True, exist_ok=True)
    engine = make_engine(args.engine, args.scheduler)
    try:
        result = tune(
            setup,
            engine,
            args.sampler,
            args.trials,
            args.time_limit,
            args.popsize,
            GenerationLines(args.trials),
        )
        if sys.stderr.isatty():
            sys.stderr.write("\n")
        tuned = best_gains(setup, result)
        results = evaluate_cases(cases, base, tuned, engine, setup.supervision)
        info = {
            "cases": numbers,
            "samples": args.samples,
            "objective": args.objective,
            "sampler": args.sampler,
            "seed": args.seed,
            "limits": str(overrides.get("scenario.limits")),
            "overrides": {k: v for k, v in overrides.items()},
            "gains_searched": list(names),
            "box": {n: list(b) for n, b in setup.box.items()},
            "require_conditions": args.require_conditions,
            "engine": engine.describe(),
            "trials": len(result.trials),
            "wall_s": round(result.wall_s, 2),
            "flights": result.flights_flown,
            "interrupted": result.interrupted,
            "best_objective": result.best.objective if result.best else None,
            "targets": target_rows(results),
            "cases_flown": {str(n): r for n, r in results.items()},
        }
    finally:
        engine.close()
    stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    comment = [
        f"swingfree tune, {stamp}: objective {args.objective} over cases {args.cases}, {args.samples} plants each, "
        f"limits {info['limits']}, {len(result.trials)} candidates ({args.sampler}), seed {args.seed}.",
        f"Best objective {info['best_objective']} s. Load with: swingfree fly --config THIS_FILE",
    ]
    write_outputs(
        out, tuned, comment, result, names, info, render_tune_report(setup, result, cases, results, info)
    )
    met = [r for r in info["targets"] if r["met"]]
    print(
        f"{len(result.trials)} candidates in {result.wall_s:.1f} s ({result.flights_flown} flights); best objective "
        f"{info['best_objective']:.3f} s" + (" (interrupted)" if result.interrupted else "")
    )
    print(f"targets met: {len(met)} of {len(info['targets'])}")
    for r in info["targets"]:
        mark = "ok " if r["met"] else "MISS"
        tuned_t_a = label(r["diverged_at"]) or f"{r['tuned']:7.3f} s"
        print(
            f"  {mark} case {r['case']} {r['reference']:<14} {r['axis']:<8} tuned {tuned_t_a}  target {r['target']:7.3f} s"
        )
    print(f"gains: {out / 'tuned.toml'}")
    print(f"trials: {out / 'trials.parquet'}")
    print(f"report: {out / 'tune.html'}")
    return 130 if result.interrupted else 0


def run_mission(args: argparse.Namespace) -> int:
    """``tune`` on a mission (``app.batch.tune_mission``): the same search, scored on its legs' swing.
    ``--time-limit`` bounds the whole command: the search stops ``MISSION_RESERVE_S`` s early for the
    start-up before it and the paper's and the tuned flights and the files after it."""
    began = time.monotonic()
    import numpy as np

    from app.batch.engines import make_engine
    from app.batch.score import mission_penalty
    from app.batch.tune import (
        TuneSetup,
        best_gains,
        parse_objective,
        sampled_plants,
        search_box,
        tune,
    )
    from app.batch.tune_mission import beats_on_every_leg, mission_lines, mission_outcome, mission_report
    from app.config import load_mission, with_mission
    from app.station.settings import check_mission, live_settings_from_config
    from core.mission import describe_mission
    from core.scenarios import apply_overrides, case

    if args.require_conditions:
        raise ParameterError("--require-conditions does not apply to a mission (its legs start in flight)")
    config = load_config(args.config, args.assignments)
    overrides = {**TUNE_DEFAULTS, **overrides_from(config, args.assignments)}
    if args.duration is not None:
        overrides["scenario.duration"] = args.duration
    sc = apply_overrides(case(args.case if args.case is not None else "floor"), overrides)
    if args.mission is not None:
        sc = with_mission(sc, load_mission(Path(args.mission)), args.duration)
    if sc.mission is None:
        raise ParameterError(f"case {args.case} has no mission: give one with --mission FILE")
    settings = live_settings_from_config(config)
    check_mission(sc, settings)
    rng = np.random.default_rng(np.random.SeedSequence([args.seed, 0x91A]))
    flights = tuple(sampled_plants(sc, args.samples, rng))
    names = tuple(s.strip() for s in args.gains.split(",") if s.strip())
    holds = tuple(leg.hold_s for leg in sc.mission.legs)
    setup = TuneSetup(
        flights=flights,
        base_gains=sc.gains,
        names=names,
        box=search_box(names, flights),
        objective=parse_objective(args.objective),
        seed=args.seed,
        supervision=settings.supervision,
        mission_holds=holds,
    )
    out = Path(args.out) if args.out else Path("tunes") / dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    out.mkdir(parents=True, exist_ok=True)
    engine = make_engine(args.engine, args.scheduler)
    try:
        lines = GenerationLines(args.trials)
        limit = args.time_limit
        if limit is not None:
            limit = max(1.0, limit - (time.monotonic() - began) - MISSION_RESERVE_S)
        result = tune(setup, engine, args.sampler, args.trials, limit, args.popsize, lines)
        if sys.stderr.isatty():
            sys.stderr.write("\n")
        tuned = best_gains(setup, result)
        engine_info = engine.describe()
    finally:
        engine.close()
    results = {
        name: mission_outcome(sc, g, setup.supervision) for name, g in (("paper", sc.gains), ("tuned", tuned))
    }
    info: dict[str, Any] = {
        "case": args.case,
        "mission": describe_mission(sc.mission),
        "samples": args.samples,
        "objective": args.objective,
        "score": "sum over legs of T_a of x, y, z, gamma_x, gamma_y (app.batch.score.mission_score)",
        "failure_penalty_s": mission_penalty(holds),
        "sampler": args.sampler,
        "seed": args.seed,
        "overrides": dict(overrides),
        "gains_searched": list(names),
        "box": {n: list(b) for n, b in setup.box.items()},
        "engine": engine_info,
        "trials": len(result.trials),
        "wall_s": round(result.wall_s, 2),
        "flights": result.flights_flown,
        "interrupted": result.interrupted,
        "best_objective": result.best.objective if result.best else None,
        "mission_legs": results,
        "beats_paper_every_leg": beats_on_every_leg(results["paper"], results["tuned"]),
    }
    stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    comment = [
        f"swingfree tune, {stamp}: mission {sc.mission.name}, objective {args.objective} of the legs' T_a (x, y, z and the swing), "
        f"{args.samples} plants, {len(result.trials)} candidates ({args.sampler}), seed {args.seed}.",
        f"Best objective {info['best_objective']} s. Load with: swingfree fly --config THIS_FILE",
    ]
    write_outputs(out, tuned, comment, result, names, info, mission_report(info, names))
    best = info["best_objective"]
    print(
        f"{len(result.trials)} candidates in {result.wall_s:.1f} s ({result.flights_flown} flights); best objective "
        f"{best if best is None else format(best, '.3f')} s"
        + (" (interrupted)" if result.interrupted else "")
    )
    print("\n".join(mission_lines(results)))
    print(f"tuned beats the paper's gains on every leg: {info['beats_paper_every_leg']}")
    print(f"gains: {out / 'tuned.toml'}")
    print(f"trials: {out / 'trials.parquet'}")
    print(f"report: {out / 'tune.html'}")
    return 130 if result.interrupted else 0


def write_outputs(
    out: Path, tuned: Any, comment: list[str], result: Any, names: Any, info: dict[str, Any], report: str
) -> None:
    """A tune's files in ``out``: ``tuned.toml`` (the gains, ``comment`` on top), ``trials.parquet``,
    ``tune.json`` (``info``) and ``tune.html`` (``report``)."""
    from app.batch.tune import gains_toml
    from app.batch.tune_report import write_trials, write_tune_report

    (out / "tuned.toml").write_text(gains_toml(tuned, comment))
    write_trials(out / "trials.parquet", result, names)
    (out / "tune.json").write_text(json.dumps(info, indent=2, default=float) + "\n")
    write_tune_report(out / "tune.html", report)
