"""``swingfree tune``: adaptive gains that minimise the adjusting time over a set of flights.

The flights: each case (1-4 by default, vehicle limits) on ``samples`` plants around its configured one,
sample 0 being the configured plant itself and the others drawn with ``m_p`` x LogU[0.5, 2], ``l`` x
U[0.9, 1.1] and every drag coefficient x LogU[0.5, 2] (one factor per plant). All candidates of a run face the
same plants. A flight's score is the sum of its five ``T_a`` in s (``app.batch.score``: an unsettled axis
counts as the duration); a candidate's objective is the ``mean``, the ``worst`` or ``cvar:Q`` (the mean of the
worst fraction Q) of its flights' scores. A flight whose state left the model (``diverged_at``) scores as
unsettled on every axis; a candidate with such a flight is the best only when every candidate has one.

The search runs over the log of each tuned gain, inside a box within the gain's safe range
(``core.params`` field metadata) and, for ``eps``, above the largest ``|e(0)|`` of the flights (eq 17). CMA-ES
(``cmaes``) by default, TPE (optuna) as an option; each generation of candidates is one engine batch.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from app.batch.diverged import diverged as diverged_flights
from app.batch.engines import Engine, run_all
from app.batch.score import flight_score, mission_penalty, mission_score
from core.conditions import evaluate
from core.engine import SUMMARY_COLUMNS, FlightSpec, Supervision
from core.mission_record import mission_column_names
from core.params import Gains, ParameterError, as_dict, field_meta, with_values
from core.scenarios import Scenario

#: The gains searched and the box of each, in their units (``core.params.Gains``); all within the safe range.
SEARCH_BOX: dict[str, tuple[float, float]] = {
    "k_px": (0.3, 40.0),
    "k_py": (0.3, 40.0),
    "k_pz": (2.0, 150.0),
    "k_dx": (0.3, 40.0),
    "k_dy": (0.3, 40.0),
    "k_dz": (0.5, 60.0),
    "k_dgx": (0.02, 20.0),
    "k_dgy": (0.02, 20.0),
    "alpha": (0.02, 20.0),
    "kappa_x": (1e-3, 50.0),
    "kappa_y": (1e-3, 50.0),
    "kappa_z": (1e-4, 10.0),
    "eps_x": (0.0, 10.0),  # lower end raised above |e_x(0)| per run
    "eps_y": (0.0, 10.0),
    "eps_z": (0.0, 2.0),
}
SAMPLERS = ("cmaes", "tpe")
#: Plant spread of the sampled plants: factors on the configured plant.
MASS_FACTORS = (0.5, 2.0)
LENGTH_FACTORS = (0.9, 1.1)
DRAG_FACTORS = (0.5, 2.0)
DRAG_NAMES = ("c_x", "c_y", "c_z", "c_gx", "c_gy")
EPS_MARGIN = 1.05  # eps at least 5 % beyond the largest initial error


def parse_objective(text: str) -> tuple[str, float]:
    """``mean`` / ``worst`` / ``cvar:Q`` (0 < Q <= 1) as ``(kind, Q)``; ``ParameterError`` otherwise."""
    if text in ("mean", "worst"):
        return text, 1.0
    kind, _, q_text = text.partition(":")
    try:
        q = float(q_text)
    except ValueError:
        q = math.nan
    if kind != "cvar" or not 0.0 < q <= 1.0:
        raise ParameterError(f"--objective must be mean, worst or cvar:Q with 0 < Q <= 1, got {text!r}")
    return kind, q


def aggregate(scores: np.ndarray, objective: tuple[str, float]) -> float:
    """One candidate's objective (s) from its flights' scores (s)."""
    kind, q = objective
    if kind == "mean":
        return float(np.mean(scores))
    if kind == "worst":
        return float(np.max(scores))
    k = max(1, math.ceil(q * scores.size))
    return float(np.mean(np.sort(scores)[::-1][:k]))


def sampled_plants(scenario: Scenario, samples: int, rng: np.random.Generator) -> list[Scenario]:
    """``scenario`` on ``samples`` plants: its own first, then drawn around it (module docstring)."""
    out = [scenario]
    p = scenario.plant
    for _ in range(samples - 1):
        mass = math.exp(rng.uniform(*np.log(MASS_FACTORS)))
        length = rng.uniform(*LENGTH_FACTORS)
        drag = math.exp(rng.uniform(*np.log(DRAG_FACTORS)))
        changes: dict[str, object] = {"m_p": p.m_p * mass, "l": p.l * length}
        changes.update({name: getattr(p, name) * drag for name in DRAG_NAMES})
        out.append(dataclasses.replace(scenario, plant=with_values(p, changes)))
    return out


def search_box(names: Sequence[str], flights: Sequence[Scenario]) -> dict[str, tuple[float, float]]:
    """The box of each searched gain: ``SEARCH_BOX`` inside the safe range, ``eps`` above every ``|e(0)|``."""
    box: dict[str, tuple[float, float]] = {}
    for name in names:
        if name not in SEARCH_BOX:
            raise ParameterError(f"gain {name!r} cannot be tuned (tunable: {', '.join(SEARCH_BOX)})")
        lo, hi = SEARCH_BOX[name]
        meta = field_meta(Gains, name)
        lo, hi = max(lo, float(meta["min"])), min(hi, float(meta["max"]))
        if name.startswith("eps_"):
            axis = "xyz".index(name[-1])
            lo = max(lo, EPS_MARGIN * max(abs(sc.initial_error()[axis]) for sc in flights))
        box[name] = (lo, hi)
    return box


@dataclass(frozen=True, slots=True)
class TuneSetup:
    """A tuning problem: the flights every candidate flies and how candidates are scored and searched."""

    flights: tuple[Scenario, ...]
    base_gains: Gains
    names: tuple[str, ...]
    box: dict[str, tuple[float, float]]
    objective: tuple[str, float] = ("mean", 1.0)
    require_conditions: bool = False
    seed: int = 0
    #: The station settings of flights with mocap faults (the config's ``[live]``).
    supervision: Supervision = Supervision()
    #: Flights of a mission: its legs' ``hold_s`` (s); scored by ``app.batch.score.mission_score`` (the
    #: swing's ``T_a`` of every leg, failsafes and unfinished missions penalised). None: cases.
    mission_holds: tuple[float, ...] | None = None


@dataclass
class Trial:
    """One evaluated candidate: its gains, objective (s) and what went into it."""

    number: int
    generation: int
    gains: dict[str, float]
    objective: float
    mean_score: float
    worst_score: float
    passes_conditions: bool | None
    wall_s: float
    #: Its flights whose state left the model (``app.batch.diverged``): scored as unsettled, but such a
    #: candidate is the best only when every candidate has one.
    diverged: int = 0

    def ranks_before(self, other: Trial) -> bool:
        """Whether this candidate is better than ``other``: no diverged flight first, then the objective."""
        return (self.diverged > 0, self.objective) < (other.diverged > 0, other.objective)


@dataclass
class TuneRun:
    trials: list[Trial] = field(default_factory=list)
    best: Trial | None = None
    interrupted: bool = False
    wall_s: float = 0.0
    flights_flown: int = 0


def candidate_gains(setup: TuneSetup, values: dict[str, float]) -> Gains:
    return with_values(setup.base_gains, dict(values))


def conditions_pass(setup: TuneSetup, gains: Gains) -> bool:
    """Whether ``gains`` pass the paper's conditions on every flight's nominal plant and start."""
    seen: set[tuple[Any, ...]] = set()
    for sc in setup.flights:
        key = (sc.plant, sc.initial_error())
        if key in seen:
            continue
        seen.add(key)
        if not evaluate(gains, sc.plant, initial_error=sc.initial_error()).all_passed:
            return False
    return True


def flight_seed(setup: TuneSetup, flight: int) -> int:
    return int(np.random.SeedSequence([setup.seed, 0x7E, flight]).generate_state(1, dtype=np.uint32)[0])


class Evaluation(NamedTuple):
    """One candidate's result: its objective, mean and worst flight score (s), whether it passes the
    paper's conditions (None: not asked) and how many of its flights diverged."""

    objective: float
    mean_score: float
    worst_score: float
    passes: bool | None
    diverged: int


def evaluate_generation(
    setup: TuneSetup, engine: Engine, candidates: Sequence[dict[str, float]]
) -> list[Evaluation]:
    """The ``Evaluation`` of each candidate: all flown in one engine batch."""
    passes: list[bool | None] = []
    gains_list: list[Gains] = []
    for cand in candidates:
        g = candidate_gains(setup, cand)
        gains_list.append(g)
        passes.append(conditions_pass(setup, g) if setup.require_conditions else None)
    fly = [i for i, ok in enumerate(passes) if ok is not False]
    specs = [
        FlightSpec(
            dataclasses.replace(sc, gains=gains_list[i]),
            "adaptive",
            flight_seed(setup, j),
            setup.supervision,
            station=True,  # what the station would do with these gains, failsafes included
        )
        for i in fly
        for j, sc in enumerate(setup.flights)
    ]
    n = len(setup.flights)
    durations = np.array([sc.duration for sc in setup.flights])
    holds = setup.mission_holds
    names = SUMMARY_COLUMNS + (mission_column_names(len(holds)) if holds is not None else ())
    columns = {c: np.empty(len(specs), dtype=bool if c in ("ok", "mission.done") else float) for c in names}
    for indices, summary in run_all(engine, specs, chunk=len(specs) if engine.name == "local" else None):
        for c in names:
            columns[c][np.asarray(indices)] = summary.columns[c]
    if not fly:
        scores = np.empty((0, n))
    elif holds is not None:
        scores = mission_score(columns, holds).reshape(len(fly), n)
    else:
        scores = flight_score(columns, np.tile(durations, len(fly))).reshape(len(fly), n)
    # worse than any flown candidate
    penalty = 5.0 * float(durations.max()) * 2.0 if holds is None else 2.0 * mission_penalty(holds)
    gone = diverged_flights(columns, len(specs)).reshape(len(fly), n) if fly else np.zeros((0, n), dtype=bool)
    out: list[Evaluation] = []
    row = 0
    for ok in passes:
        if ok is False:
            out.append(Evaluation(penalty, math.nan, math.nan, False, 0))
            continue
        s = scores[row]
        out.append(
            Evaluation(
                aggregate(s, setup.objective), float(np.mean(s)), float(np.max(s)), ok, int(gone[row].sum())
            )
        )
        row += 1
    return out


class Sampler:
    """Ask for a generation of candidates in log-gain space and tell their objectives (CMA-ES or TPE)."""

    def __init__(self, kind: str, setup: TuneSetup, popsize: int | None) -> None:
        self.kind = kind
        self.names = setup.names
        lo = np.array([math.log(setup.box[n][0]) for n in self.names])
        hi = np.array([math.log(setup.box[n][1]) for n in self.names])
        start = np.array([math.log(getattr(setup.base_gains, n)) for n in self.names])
        start = np.clip(start, lo + 1e-6, hi - 1e-6)
        if kind == "cmaes":
            from cmaes import CMA

            if len(self.names) < 2:
                raise ParameterError("CMA-ES searches at least two gains (--sampler tpe searches one)")
            if popsize is not None and popsize < 4:  # fewer leave CMA-ES no rank-mu update
                raise ParameterError(f"CMA-ES needs --popsize of at least 4, got {popsize}")

            self.cma = CMA(
                mean=start,
                sigma=float(np.median(hi - lo)) / 5.0,
                bounds=np.column_stack([lo, hi]),
                seed=setup.seed,
                population_size=popsize,
            )
            self.popsize = self.cma.population_size
        elif kind == "tpe":
            import optuna

            optuna.logging.set_verbosity(optuna.logging.WARNING)
            self.study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=setup.seed))
            self.dist: dict[str, optuna.distributions.BaseDistribution] = {
                n: optuna.distributions.FloatDistribution(setup.box[n][0], setup.box[n][1], log=True)
                for n in self.names
            }
            self.study.enqueue_trial({n: float(math.exp(v)) for n, v in zip(self.names, start, strict=True)})
            self.popsize = popsize or 8
        else:
            raise ParameterError(f"unknown sampler {kind!r} (known: {', '.join(SAMPLERS)})")
        self._pending: list[Any] = []

    def ask(self) -> list[dict[str, float]]:
        if self.kind == "cmaes":
            xs = [self.cma.ask() for _ in range(self.popsize)]
            self._pending = xs
            return [{n: float(math.exp(v)) for n, v in zip(self.names, x, strict=True)} for x in xs]
        trials = [self.study.ask(self.dist) for _ in range(self.popsize)]
        self._pending = trials
        return [{n: float(t.params[n]) for n in self.names} for t in trials]

    def tell(self, objectives: Sequence[float]) -> None:
        if self.kind == "cmaes":
            self.cma.tell(list(zip(self._pending, objectives, strict=True)))
        else:
            for t, v in zip(self._pending, objectives, strict=True):
                self.study.tell(t, v)


def tune(
    setup: TuneSetup,
    engine: Engine,
    sampler: str = "cmaes",
    trials: int = 3000,
    time_limit: float | None = None,
    popsize: int | None = None,
    on_generation: Callable[[TuneRun], None] | None = None,
) -> TuneRun:
    """Search until ``trials`` candidates are evaluated or ``time_limit`` s of wall time would be passed.

    Ctrl-C stops after the generation in flight; the run so far is returned with ``interrupted`` set.
    """
    search = Sampler(sampler, setup, popsize)
    run = TuneRun()
    start = time.monotonic()
    generation = 0
    last_gen_s = 0.0
    try:
        while len(run.trials) < trials:
            elapsed = time.monotonic() - start
            # a generation may take longer than the last one (a busy machine): keep a margin of half of one
            if time_limit is not None and generation > 0 and elapsed + 1.5 * last_gen_s > time_limit:
                break
            gen_start = time.monotonic()
            candidates = search.ask()
            results = evaluate_generation(setup, engine, candidates)
            search.tell([r.objective for r in results])
            last_gen_s = time.monotonic() - gen_start
            now = time.monotonic() - start
            for cand, r in zip(candidates, results, strict=True):
                trial = Trial(
                    len(run.trials), generation, cand, r.objective, r.mean_score, r.worst_score, r.passes,
                    round(now, 3), r.diverged,
                )  # fmt: skip
                run.trials.append(trial)
                if run.best is None or trial.ranks_before(run.best):
                    run.best = trial
            run.flights_flown += sum(1 for r in results if r.passes is not False) * len(setup.flights)
            generation += 1
            run.wall_s = now
            if on_generation is not None:
                on_generation(run)
    except KeyboardInterrupt:
        run.interrupted = True
    run.wall_s = time.monotonic() - start
    return run


def best_gains(setup: TuneSetup, run: TuneRun) -> Gains:
    """The best candidate's gains (the base gains when nothing was evaluated)."""
    return setup.base_gains if run.best is None else candidate_gains(setup, run.best.gains)


def gains_toml(gains: Gains, comment: Sequence[str]) -> str:
    """A config file with the ``[gains]`` table of ``gains`` (every gain, so the file stands alone)."""
    lines = [f"# {c}" for c in comment] + ["[gains]"]
    lines += [f"{name} = {value!r}" for name, value in as_dict(gains).items()]
    return "\n".join(lines) + "\n"
