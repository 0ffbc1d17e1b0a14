"""Sweep specifications: ``--vary NAME=SPEC`` grids, ``--random NAME=DIST`` draws and per-flight seeds.

``SPEC`` is ``A:B:N`` (N values from A to B inclusive) or ``V1,V2,...``; ``DIST`` is ``U(lo,hi)``,
``LogU(lo,hi)`` or ``N(mu,sigma)``. Names are the dotted names of ``--set`` (``gains.k_dgx``, ``plant.m_p``,
``scenario.gamma_x0`` in degrees, ...), values in the units ``--set`` takes. The flights are the grid's points
in row-major order (the first ``--vary`` varies slowest), each repeated ``--samples`` times with fresh draws of
the random names when there are any. Everything is a function of the seed, so the same seed gives the same
table.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from app.config import with_mission
from core.mission import Mission, describe_mission, mission_from_table
from core.params import Gains, ParameterError
from core.scenarios import Scenario, apply_overrides, case

Value = float | str

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_DIST = re.compile(rf"^\s*(U|LogU|N)\s*\(\s*({_NUMBER})\s*,\s*({_NUMBER})\s*\)\s*$")
DIST_KINDS = ("U", "LogU", "N")
#: Draws made in one call when the draws are streamed (bounded memory whatever the number of flights).
DRAW_BLOCK = 65536
#: Gains objects ``scenario_builder`` keeps for the flights that share them.
GAINS_SHARED = 1024


@dataclass(frozen=True, slots=True)
class Vary:
    """One ``--vary`` name and the values it takes (floats, or strings for words like ``vehicle``)."""

    name: str
    values: tuple[Value, ...]


@dataclass(frozen=True, slots=True)
class RandomName:
    """One ``--random`` name drawn from ``kind(a, b)``: ``U`` uniform on [a, b], ``LogU`` log-uniform on
    [a, b] (a > 0), ``N`` normal with mean a and standard deviation b."""

    name: str
    kind: str
    a: float
    b: float

    @property
    def text(self) -> str:
        return f"{self.kind}({self.a:g},{self.b:g})"

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` values (float64) from this distribution."""
        if self.kind == "U":
            return rng.uniform(self.a, self.b, n)
        if self.kind == "LogU":
            return np.exp(rng.uniform(math.log(self.a), math.log(self.b), n))
        return rng.normal(self.a, self.b, n)


def _split_assignment(option: str, text: str) -> tuple[str, str]:
    name, sep, rhs = text.partition("=")
    name, rhs = name.strip(), rhs.strip()
    if not sep or not name or not rhs:
        raise ParameterError(f"{option} expects NAME=SPEC, got {text!r}")
    if "." not in name:
        raise ParameterError(f"{option} {name}: use a dotted name such as gains.k_dgx or plant.m_p")
    return name, rhs


def _value(text: str) -> Value:
    try:
        v = float(text)
    except ValueError:
        return text
    if not math.isfinite(v):
        raise ParameterError(f"value {text!r} must be finite")
    return v


def parse_vary(text: str) -> Vary:
    """``NAME=A:B:N`` or ``NAME=V1,V2,...``; ``ParameterError`` on a malformed spec."""
    name, rhs = _split_assignment("--vary", text)
    if ":" in rhs:
        parts = rhs.split(":")
        if len(parts) != 3:
            raise ParameterError(f"--vary {name}: range must be A:B:N, got {rhs!r}")
        try:
            a, b, n_text = float(parts[0]), float(parts[1]), parts[2].strip()
            n = int(n_text)
        except ValueError:
            raise ParameterError(
                f"--vary {name}: range must be A:B:N with numbers A, B and a count N, got {rhs!r}"
            ) from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ParameterError(f"--vary {name}: A and B must be finite, got {rhs!r}")
        if n < 1 or (n == 1 and a != b):
            raise ParameterError(f"--vary {name}: N must be at least 1 (2 when A != B), got {n_text}")
        return Vary(name, tuple(float(v) for v in np.linspace(a, b, n)))
    items = [s.strip() for s in rhs.split(",")]
    if any(not s for s in items):
        raise ParameterError(f"--vary {name}: empty value in {rhs!r}")
    values = tuple(_value(s) for s in items)
    if len({type(v) for v in values}) > 1:
        raise ParameterError(f"--vary {name}: mixes numbers and words in {rhs!r}")
    return Vary(name, values)


def parse_random(text: str) -> RandomName:
    """``NAME=U(lo,hi)``, ``NAME=LogU(lo,hi)`` or ``NAME=N(mu,sigma)``; ``ParameterError`` otherwise."""
    name, rhs = _split_assignment("--random", text)
    m = _DIST.match(rhs)
    if m is None:
        raise ParameterError(
            f"--random {name}: distribution must be U(lo,hi), LogU(lo,hi) or N(mu,sigma), got {rhs!r}"
        )
    kind, a, b = m.group(1), float(m.group(2)), float(m.group(3))
    if kind in ("U", "LogU") and not a < b:
        raise ParameterError(f"--random {name}: {kind} needs lo < hi, got {rhs!r}")
    if kind == "LogU" and a <= 0:
        raise ParameterError(f"--random {name}: LogU needs lo > 0, got {rhs!r}")
    if kind == "N" and not b > 0:
        raise ParameterError(f"--random {name}: N needs sigma > 0, got {rhs!r}")
    return RandomName(name, kind, a, b)


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """What a sweep flies: the base flight (case, controller, dotted overrides), the grid and the draws;
    ``live``: the config file's ``[live]`` table, the station settings its flights with mocap faults fly;
    ``mission``: a mission file's mission flown by every flight (None: the case's own, if it has one)."""

    case: int | str
    controller: str
    base: dict[str, object]
    vary: tuple[Vary, ...] = ()
    random: tuple[RandomName, ...] = ()
    samples: int = 1
    seed: int = 0
    live: dict[str, object] = field(default_factory=dict)
    mission: Mission | None = None

    @property
    def names(self) -> tuple[str, ...]:
        """The varied and random dotted names, in the order of their table columns."""
        return tuple(v.name for v in self.vary) + tuple(r.name for r in self.random)

    @property
    def n_grid(self) -> int:
        return math.prod(len(v.values) for v in self.vary)

    @property
    def n_flights(self) -> int:
        return self.n_grid * (self.samples if self.random else 1)


def check_spec(spec: SweepSpec) -> None:
    """``ParameterError`` (one line) when a name is unknown, repeated or a value out of range."""
    if spec.samples < 1:
        raise ParameterError(f"--samples must be at least 1, got {spec.samples}")
    seen: set[str] = set()
    for name in spec.names:
        if name in seen:
            raise ParameterError(f"{name} is varied twice")
        seen.add(name)
    for v in spec.vary:
        for value in v.values:  # every value of a grid must be admissible (one flight each)
            try:
                scenario_of(spec, {v.name: value})
            except ParameterError as exc:
                raise ParameterError(f"--vary {v.name}={value}: {exc}") from None
    for r in spec.random:  # the name must exist, and its smallest and largest draws must be admissible
        probe = r.a if r.kind == "N" else 0.5 * (r.a + r.b)
        try:
            scenario_of(spec, {r.name: probe})
        except ParameterError as exc:
            raise ParameterError(f"--random {r.name}: {exc}") from None
    # Up front, so that a bad draw is one line before any flight (a range is an interval: its ends suffice).
    for r, (lo, hi) in zip(spec.random, draw_ranges(spec), strict=True):
        for value in (lo, hi):
            try:
                scenario_of(spec, {r.name: value})
            except ParameterError as exc:
                raise ParameterError(f"--random {r.name}={r.text} drew {value:g}: {exc}") from None


def scenario_of(spec: SweepSpec, values: dict[str, Value]) -> Scenario:
    """The scenario of a flight with the varied ``values``: the case with the base overrides and ``values``
    applied, flying ``spec.mission`` if there is one (``app.config.with_mission``: started on the floor
    under its hover point; the flight's duration as set, else the mission's longest)."""
    sc = apply_overrides(case(spec.case), {**spec.base, **values})
    if spec.mission is None:
        return sc
    duration = spec.base.get("scenario.duration", values.get("scenario.duration"))
    return with_mission(sc, spec.mission, None if duration is None else float(duration))  # type: ignore[arg-type]


def scenario_builder(spec: SweepSpec) -> Callable[[dict[str, Value]], Scenario]:
    """``values -> scenario_of(spec, values)`` for the flights of a sweep whose ``check_spec`` passed, faster.

    When every varied and random name is a gain or a plant parameter and no mission file is flown, the case
    with its base overrides is built once, and a flight only replaces its own values: ``apply_overrides``
    sets gains and plant before anything else, and nothing else depends on them, so the scenario is the
    same. Nor are the values checked again: ``check_spec`` checked every grid value and each draw's extremes,
    and a safe range is an interval. The gains of a grid point's flights are built once. (53 us of 75 us
    per flight went to ``scenario_of``.)"""
    sections = {name.partition(".")[0] for name in spec.names}
    if spec.mission is not None or not sections <= {"gains", "plant"}:
        return lambda values: scenario_of(spec, values)
    base = scenario_of(spec, {})
    gain_names = [(name, name.partition(".")[2]) for name in spec.names if name.startswith("gains.")]
    plant_names = [(name, name.partition(".")[2]) for name in spec.names if name.startswith("plant.")]
    shared: dict[tuple[Value, ...], Gains] = {}

    def build(values: dict[str, Value]) -> Scenario:
        key = tuple(values[n] for n, _ in gain_names)
        gains = shared.get(key)
        if gains is None:
            if len(shared) > GAINS_SHARED:  # a grid point's flights are consecutive: old ones are done
                shared.clear()
            gains = dataclasses.replace(base.gains, **{short: float(values[n]) for n, short in gain_names})
            shared[key] = gains
        if not plant_names:
            return dataclasses.replace(base, gains=gains)
        plant = dataclasses.replace(base.plant, **{short: float(values[n]) for n, short in plant_names})
        return dataclasses.replace(base, gains=gains, plant=plant)

    return build


def mission_json(mission: Mission | None) -> dict[str, object] | None:
    """A mission as ``sweep.json`` records it (``core.mission.describe_mission``)."""
    return None if mission is None else describe_mission(mission)


def mission_from_json(obj: dict[str, object] | None) -> Mission | None:
    """The mission ``mission_json`` recorded."""
    if obj is None:
        return None
    legs = [{k: v for k, v in leg.items() if v is not None} for leg in obj["legs"]]  # type: ignore[attr-defined]
    table: dict[str, object] = {"name": obj["name"], "leg": legs}
    if obj.get("takeoff") is not None:
        table["takeoff"] = obj["takeoff"]
    if obj.get("setdown") is not None:
        table["setdown"] = obj["setdown"]
    return mission_from_table(table)


def flight_seed(seed: int, flight: int) -> int:
    """The seed of flight number ``flight`` of a sweep with seed ``seed`` (independent of chunking)."""
    return int(np.random.SeedSequence([seed, flight]).generate_state(1, dtype=np.uint32)[0])


def _generator(spec: SweepSpec) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([spec.seed, 0x5EED]))


def random_draws(spec: SweepSpec) -> dict[str, np.ndarray]:
    """Every random name's ``n_flights`` values (grid point-major), drawn from ``spec.seed``: one name's
    draws after the other's from one generator (``DrawStreams`` gives the same values a block at a time)."""
    if not spec.random:
        return {}
    rng = _generator(spec)
    return {r.name: r.draw(rng, spec.n_flights) for r in spec.random}


class DrawStreams:
    """The random names' draws, flight after flight, equal to ``random_draws`` without holding them all.

    Each name gets its own copy of the generator, advanced past the draws of the names before it (a
    generator's draws do not depend on how they are split into calls)."""

    def __init__(self, spec: SweepSpec) -> None:
        rng = _generator(spec)
        self.streams: list[tuple[RandomName, np.random.Generator]] = []
        for r in spec.random:
            self.streams.append((r, copy.deepcopy(rng)))
            for start in range(0, spec.n_flights, DRAW_BLOCK):  # skip this name's draws, a block at a time
                r.draw(rng, min(DRAW_BLOCK, spec.n_flights - start))

    def take(self, n: int) -> dict[str, np.ndarray]:
        """The next ``n`` draws of every random name."""
        return {r.name: r.draw(rng, n) for r, rng in self.streams}


def draw_ranges(spec: SweepSpec) -> list[tuple[float, float]]:
    """The smallest and largest draw of each random name over the whole sweep (one pass, a block at a time)."""
    streams = DrawStreams(spec)
    lo = np.full(len(spec.random), np.inf)
    hi = np.full(len(spec.random), -np.inf)
    for start in range(0, spec.n_flights, DRAW_BLOCK):
        block = streams.take(min(DRAW_BLOCK, spec.n_flights - start))
        for k, r in enumerate(spec.random):
            lo[k] = min(lo[k], float(block[r.name].min()))
            hi[k] = max(hi[k], float(block[r.name].max()))
    return [(float(a), float(b)) for a, b in zip(lo, hi, strict=True)]


def value_chunks(spec: SweepSpec, size: int) -> Iterator[tuple[range, dict[str, list[Value]]]]:
    """The flights in chunks of ``size``: each chunk's flight numbers and the value of every varied and
    random name for each of its flights (the table's name columns), in flight order. Only one chunk is
    held at a time, so any number of flights fits in memory."""
    per_point = spec.samples if spec.random else 1
    shape = tuple(len(v.values) for v in spec.vary)
    draws = DrawStreams(spec)
    for start in range(0, spec.n_flights, max(1, size)):
        flights = range(start, min(start + max(1, size), spec.n_flights))
        points = np.arange(flights.start, flights.stop) // per_point  # row-major: the first --vary slowest
        index = np.unravel_index(points, shape) if shape else ()
        out: dict[str, list[Value]] = {
            v.name: [v.values[k] for k in index[j].tolist()] for j, v in enumerate(spec.vary)
        }
        for name, block in draws.take(len(flights)).items():
            out[name] = block.tolist()
        yield flights, out


def flight_values(spec: SweepSpec) -> dict[str, list[Value]]:
    """The value of each varied and random name for every flight, in flight order (the table's columns)."""
    out: dict[str, list[Value]] = {name: [] for name in spec.names}
    for _, chunk in value_chunks(spec, DRAW_BLOCK):
        for name, values in chunk.items():
            out[name].extend(values)
    return out


def row_overrides(spec: SweepSpec, values: dict[str, Value]) -> dict[str, object]:
    """The dotted overrides of one flight: the base ones with that flight's varied values on top."""
    return {**spec.base, **values}
