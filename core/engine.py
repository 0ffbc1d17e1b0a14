"""The compiled flight engine: many simulated flights at once, each with its own scenario and controller.

``run_batch(specs)`` flies every ``FlightSpec`` in compiled code, in parallel over the cores, and returns one
summary row per flight (the metrics of docs/interfaces.md 3.2 and more, computed in one pass without storing
trajectories). ``run_flight(spec)`` flies one and returns every control tick as arrays, for writing a log.
Both fly exactly what the step-by-step simulator (``app.sim.headless.fly_sim``) flies: the same kernels in the
same order. A flight's result depends on nothing but its own spec, so not on how a batch is split or on
the thread count.

The per-flight inputs are flat float64 records (``core.kernels.layout``): the set-up (``S_*``), the plant
(``P_*``), the gains (``G_*``) and the LQR gain. ``scenario.limits``: ``paper`` flies the unlimited force
of the paper's model; ``vehicle`` sends the force through the live command path's tilt and thrust limits
(``scenario.max_tilt_deg``, and the thrust of a vehicle that hovers at half throttle).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.attitude import AttitudeLimits
from core.cable import cable_model, floor_start, is_richer, mocap_seed, scenario_wind, wind_seed
from core.controllers.adaptive import AdaptiveController
from core.controllers.lqr import LQRController
from core.estimation import EstimatorConfig, GateConfig, estimation_record
from core.flight_arrays import BatchSummary, FlightArrays
from core.kernels import layout as lay
from core.kernels import supervision as sv
from core.kernels.flight import flight_ticks, fly_batch
from core.kernels.flight_state import flight_wind
from core.kernels.jit import thread_count
from core.kernels.mission_tick import mission_out_width
from core.kernels.station_batch import fly_batch_supervised, fly_flight, start_state
from core.kernels.wind import N_WIND
from core.loop import LoopConfig
from core.metrics import AXES, THRESHOLDS
from core.mission_record import mission_columns, mission_outcome, mission_record, mission_width
from core.params import ParameterError
from core.phases import PhaseConfig
from core.plant_attitude import default_limits
from core.safety import SafetyConfig
from core.scenarios import Scenario, validate
from core.wind import wind_record

Array = NDArray[np.float64]
CONTROLLERS: tuple[str, ...] = ("adaptive", "lqr")
MODE_NAMES = np.asarray(sv.MODE_NAMES, dtype=object)  # indexed by a record's mode column in one call


@dataclass(frozen=True, slots=True)
class Supervision:
    """How the station supervises a flight with mocap faults (the ``[live]`` settings of ``app.station`` hold
    one, ``LiveSettings.supervision``): the failsafe thresholds, the estimator and the gate
    (``core.estimation``), the command limits (normalised ``hover_thrust``, ``max_tilt_rad`` rad), the open-loop
    ``land_fraction``, the closed-loop land's ``ground_z`` (m, world z) and ``land_speed`` (m/s), the
    heading ``yaw`` (rad), ``wait_for_mocap_s`` (s) for the first sample, and a mission's ``climb_mps`` (m/s)
    and ``lift_swing_rad`` (rad)."""

    safety: SafetyConfig = SafetyConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    gate: GateConfig = GateConfig()
    hover_thrust: float = 0.5
    max_tilt_rad: float = math.radians(35.0)
    land_fraction: float = 0.9
    yaw: float = 0.0
    ground_z: float = -2.0
    land_speed: float = 0.3
    wait_for_mocap_s: float = 10.0
    climb_mps: float = 0.5
    lift_swing_rad: float = math.radians(5.0)

    def loop_config(self, sc: Scenario) -> LoopConfig:
        """The supervision of ``core.loop`` for scenario ``sc`` (its plant is what the controller knows).

        A scenario with a floor (``ground_z``) lands on it; one with a mission flies its phases, with the
        climb and descent speeds and the lift's swing limit of these settings."""
        p = sc.plant
        ground_z = sc.ground_z if sc.ground_z is not None else self.ground_z
        phases = None
        if sc.mission is not None:
            phases = PhaseConfig(
                ground_z=ground_z,
                cable_length=p.l,
                m_q=p.m_q,
                m_p=p.m_p,
                g=p.g,
                climb_mps=self.climb_mps,
                descend_mps=self.land_speed,
                lift_swing_rad=self.lift_swing_rad,
            )
        return LoopConfig.for_plant(
            p.m_q,
            p.m_p,
            p.g,
            safety=self.safety,
            hover_thrust=self.hover_thrust,
            max_tilt_rad=self.max_tilt_rad,
            land_fraction=self.land_fraction,
            yaw=self.yaw,
            m_p_max=max(5.0 * p.m_p, 0.5),
            ground_z=ground_z,
            land_speed=self.land_speed,
            cable_length=p.l,
            mission=sc.mission,
            phases=phases,
        )


@dataclass(frozen=True, slots=True)
class FlightSpec:
    """One flight: the scenario (gains, plant, start, target, duration, disturbance, ``t0``, limits...), the
    controller (``adaptive`` or ``lqr``), a per-flight seed (derived by the caller from
    ``numpy.random.SeedSequence``; mixed with ``scenario.seed`` for the wind and the mocap noise) and, for a
    flight with mocap faults, how the station supervises it (``Supervision()``: the default settings).
    ``station``: a flight under ``scenario.limits=vehicle`` without faults is flown as the station flies it
    too (its modes, failsafes and command limits on the true state: what ``fly``, sweeps and tune ask for);
    otherwise it is the engine's plain limited flight (the law under the tilt and thrust limits, no modes,
    about 14 % faster). A scenario with a mission (``scenario.mission``) is always flown as the station
    flies it, through its phases (``scenario.limits=vehicle``). ``estimates``: the adaptive law's estimates
    at ``t = 0`` (``m_p_hat`` kg, ``c_x_hat, c_y_hat, c_z_hat`` N s/m) for a flight that continues a live one
    from its state (``core.gain_guard``); None: zeros, the paper's start."""

    scenario: Scenario
    controller: str
    seed: int = 0
    supervision: Supervision = Supervision()
    station: bool = False
    estimates: tuple[float, float, float, float] | None = None


SUMMARY_COLUMNS: tuple[str, ...] = (
    *(f"T_a.{a}" for a in AXES),
    *(f"sigma_d.{a}" for a in AXES),
    *(f"M_r.{a}" for a in AXES),
    *(f"mean.{a}" for a in AXES),
    *(f"tail.sigma_d.{a}" for a in AXES),
    *(f"tail.M_r.{a}" for a in AXES),
    *(f"tail.mean.{a}" for a in AXES),
    "mp_hat_final",
    "max_swing_deg",
    "max_tilt_deg",
    "limit_fraction",
    "ok",
    "slack_fraction",
    "diverged_at",
)
"""Summary columns, in order. ``T_a`` in s; ``sigma_d``, ``M_r``, ``mean`` over ``t >= t_s`` in m (x, y, z)
or degrees (swing), NaN when the axis did not settle; ``tail.*`` the same over the last 10 s;
``mp_hat_final`` the last payload-mass estimate in kg (NaN for the LQR); ``max_swing_deg`` the largest
``max(|gamma_x|, |gamma_y|)``; ``max_tilt_deg`` the largest tilt of the commanded thrust direction;
``limit_fraction`` the fraction of ticks at which a tilt or thrust limit acted; ``ok`` (bool) finite
throughout, swing below 89 deg and, with vehicle limits, the force within them; ``slack_fraction`` the
fraction of ticks with the cable slack (``scenario.cable=hybrid``) or, rigid, with a negative tension (a
real cable would have gone slack); ``diverged_at`` (s) when the state left the model (not finite, or a swing
past 89 deg; NaN if it never did); a diverged flight's ``T_a``, ``sigma_d``, ``M_r`` and ``mean`` (whole and
``tail.*``) are NaN, and its ``ok`` is false."""

# The summary record holds the table columns, then what only the station log needs (R_SANITIZED).
assert len(SUMMARY_COLUMNS) == lay.R_SANITIZED and SUMMARY_COLUMNS[lay.R_OK] == "ok"
assert (
    SUMMARY_COLUMNS[lay.R_TAIL_MEAN] == "tail.mean.x" and SUMMARY_COLUMNS[lay.R_DIVERGED_AT] == "diverged_at"
)


def controller_for(sc: Scenario, name: str) -> AdaptiveController | LQRController:
    """The controller called ``name`` for scenario ``sc`` (the quadrotor mass and g are known to it)."""
    if name == "adaptive":
        return AdaptiveController(
            m_q=sc.plant.m_q,
            g=sc.plant.g,
            barrier="literal" if sc.barrier == "literal" else "error",
            barrier_in_z=sc.barrier_in_z,
        )
    if name == "lqr":
        return LQRController(m_q=sc.plant.m_q, g=sc.plant.g)
    raise ParameterError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")


def vehicle_limits(sc: Scenario) -> AttitudeLimits:
    """The limits of ``scenario.limits=vehicle``: tilt at most ``sc.max_tilt_deg``, thrust at most that of a
    vehicle hovering at half throttle, ``2 (m_q + m_p) g`` N (the live loop's defaults).
    ``ParameterError`` for a tilt outside (0, 89) deg."""
    return default_limits(sc.plant, math.radians(sc.max_tilt_deg))


def setup_record(sc: Scenario, controller: str, flight_seed: int = 0) -> Array:
    """The set-up record (``S_*``) of a flight of ``sc`` with ``controller``; its wind seeded by
    ``scenario.seed`` and the batch's ``flight_seed`` (``core.cable.wind_seed``)."""
    law = controller_for(sc, controller)
    s = np.zeros(lay.N_SETUP)
    s[lay.S_Q0 : lay.S_Q0 + 5] = sc.q0
    s[lay.S_DQ0 : lay.S_DQ0 + 5] = sc.dq0
    s[lay.S_TARGET : lay.S_TARGET + 3] = sc.target
    s[lay.S_DURATION] = sc.duration
    s[lay.S_T0] = sc.t0
    s[lay.S_CONTROL_RATE] = sc.control_rate
    s[lay.S_PHYSICS_RATE] = sc.physics_rate
    s[lay.S_LAW_M_Q] = law.m_q
    s[lay.S_LAW_G] = law.g
    if isinstance(law, LQRController):
        s[lay.S_CONTROLLER] = lay.CONTROLLER_LQR
        s[lay.S_LQR_WEIGHT] = law.weight
    else:
        s[lay.S_CONTROLLER] = lay.CONTROLLER_ADAPTIVE
        s[lay.S_LITERAL_BARRIER] = 1.0 if law.barrier == "literal" else 0.0
        s[lay.S_BARRIER_IN_Z] = 1.0 if law.barrier_in_z else 0.0
    if sc.disturbance is not None:
        s[lay.S_DIST_ON] = 1.0
        s[lay.S_DIST_T] = sc.disturbance.t
        s[lay.S_DIST_DGX] = sc.disturbance.dgamma_x
        s[lay.S_DIST_DGY] = sc.disturbance.dgamma_y
    vehicle = vehicle_limits(sc)
    on = sc.limits == "vehicle"
    s[lay.S_VEHICLE_LIMITS] = 1.0 if on else 0.0
    s[lay.S_TILT_MAX] = vehicle.tilt_max
    s[lay.S_THRUST_MAX] = vehicle.thrust_max
    s[lay.S_PLANT_MODEL] = lay.PLANT_ATTITUDE if sc.plant_model == "attitude" else lay.PLANT_POINT
    s[lay.S_ATTITUDE_TAU] = sc.attitude_tau
    plant_limits = vehicle if on else default_limits(sc.plant)
    s[lay.S_PLANT_TILT_MAX] = plant_limits.tilt_max
    s[lay.S_PLANT_THRUST_MAX] = plant_limits.thrust_max
    s[lay.S_YAW] = 0.0
    if is_richer(sc):  # on either plant model: the attitude lag drives the richer plant too
        s[lay.S_RICH] = 1.0
        s[lay.S_HYBRID] = 1.0 if cable_model(sc) == "hybrid" else 0.0
        s[lay.S_WIND : lay.S_WIND + N_WIND] = wind_record(scenario_wind(sc))
        if sc.ground_z is not None:  # the plant starts as core.cable.CablePlant.initial_state does
            s[lay.S_XH0_ON] = 1.0
            s[lay.S_XH0 : lay.S_XH0 + lay.N_XH0] = floor_start(
                sc.plant, sc.q0, sc.dq0, sc.ground_z, sc.payload_start
            )
    s[lay.S_SEED] = wind_seed(sc.seed, flight_seed)
    if sc.thrust_cut is not None:
        s[lay.S_CUT_ON], s[lay.S_CUT_T], s[lay.S_CUT_D] = 1.0, *sc.thrust_cut
    return s


def supervised(sc: Scenario) -> bool:
    """The engine flies ``sc`` as the station does with mocap faults: through mocap frames, the gate, the
    estimator and the failsafes (``core.kernels.station_flight``). As in ``swingfree fly``, that is a
    flight with faults, which need ``scenario.limits=vehicle`` (``ParameterError`` otherwise)."""
    if not sc.faults.any:
        return False
    if sc.limits != "vehicle":
        raise ParameterError(
            "scenario.mocap_* and payload_loss faults need the simulated plant with scenario.limits=vehicle"
        )
    return True


def supervision_record(
    sc: Scenario, supervision: Supervision, scenario_seed: int, flight_seed: int, station: bool = False
) -> Array:
    """The supervision record (``core.kernels.supervision.V_*``) of a flight of ``sc``: its faults, the noise
    seed and the settings of ``supervision``; all zeros (off) for a flight without faults unless ``station``
    (``FlightSpec.station``) asks for a vehicle flight on the true state (``V_TRUTH``)."""
    v = np.zeros(sv.N_SUPERVISION)
    faults = supervised(sc)
    if sc.mission is not None:
        if sc.limits != "vehicle":
            raise ParameterError("a mission is flown by the station: it needs scenario.limits=vehicle")
        station = True
    if not faults and not (station and sc.limits == "vehicle"):
        return v
    f, s, e, g = sc.faults, supervision.safety, supervision.estimator, supervision.gate
    loop = supervision.loop_config(sc)
    v[sv.V_ON] = 1.0
    v[sv.V_TRUTH] = 0.0 if faults else 1.0
    if f.mocap_loss is not None:
        v[sv.V_LOSS_ON], v[sv.V_LOSS_T], v[sv.V_LOSS_D] = 1.0, *f.mocap_loss
    if f.payload_loss is not None:
        v[sv.V_PLOSS_ON], v[sv.V_PLOSS_T], v[sv.V_PLOSS_D] = 1.0, *f.payload_loss
    v[sv.V_NOISE], v[sv.V_LATENCY] = f.mocap_noise, f.mocap_latency
    v[sv.V_NOISE_SEED] = mocap_seed(scenario_seed, flight_seed)
    v[sv.V_WAIT_FOR_MOCAP] = supervision.wait_for_mocap_s
    estimation_record(g, e, out=v)
    v[sv.V_STALE_HOLD], v[sv.V_STALE_LAND], v[sv.V_PAYLOAD_STALE] = (
        s.stale_hold_s,
        s.stale_land_s,
        s.payload_stale_s,
    )
    v[sv.V_SWING_LIMIT], v[sv.V_SWING_CLEAR] = s.swing_limit_rad, s.swing_clear_rad
    v[sv.V_GEO_MIN : sv.V_GEO_MIN + 3] = s.geofence_min
    v[sv.V_GEO_MAX : sv.V_GEO_MAX + 3] = s.geofence_max
    v[sv.V_VIOLATION_LAND] = s.violation_land_s
    v[sv.V_RESUME_AUTO], v[sv.V_RESUME_AFTER] = 1.0 if s.resume == "auto" else 0.0, s.resume_after_s
    v[sv.V_M_Q], v[sv.V_G], v[sv.V_M_P_NOMINAL], v[sv.V_M_P_MAX] = (
        loop.m_q,
        loop.g,
        loop.m_p_nominal,
        loop.m_p_max,
    )
    v[sv.V_LAND_FRACTION], v[sv.V_GROUND_Z], v[sv.V_LAND_SPEED] = (
        loop.land_fraction,
        loop.ground_z,
        loop.land_speed,
    )
    v[sv.V_HOLD_KP], v[sv.V_HOLD_KD], v[sv.V_SWING_DAMPING] = loop.hold_kp, loop.hold_kd, loop.swing_damping
    v[sv.V_CABLE_LENGTH] = loop.cable_length
    lim = loop.limits
    v[sv.V_TOTAL_MASS], v[sv.V_CMD_TILT_MAX], v[sv.V_CMD_FORCE_MAX] = (
        lim.total_mass,
        lim.max_tilt_rad,
        lim.max_force,
    )
    return v


@dataclass(frozen=True, slots=True)
class FlightRecords:
    """The flat records of N flights, one row each (``core.kernels.layout``; ``supervision``:
    ``core.kernels.supervision``)."""

    setup: Array
    plant: Array
    gains: Array
    lqr_gain: Array
    supervision: Array
    mission: Array
    n_legs: int = 0


def flight_records(specs: Sequence[FlightSpec]) -> FlightRecords:
    """Validate every spec and pack it into the records the kernels fly (``ParameterError`` if one is bad)."""
    n = len(specs)
    setup = np.zeros((n, lay.N_SETUP))
    plant = np.zeros((n, lay.N_PLANT))
    gains = np.zeros((n, lay.N_GAINS))
    lqr_gain = np.zeros((n, lay.N_LQR_K))
    sup = np.zeros((n, sv.N_SUPERVISION))
    width = max((mission_width(s.scenario.mission) for s in specs), default=0)
    mission = np.zeros((n, width))
    n_legs = max((len(s.scenario.mission.legs) for s in specs if s.scenario.mission is not None), default=0)
    lqr_flat: tuple[float, ...] | None = None
    for i, spec in enumerate(specs):
        sc = spec.scenario
        validate(sc)
        setup[i] = setup_record(sc, spec.controller, spec.seed)
        if spec.estimates is not None:
            setup[i, lay.S_EST0 : lay.S_EST0 + 4] = spec.estimates
        plant[i] = lay.plant_record(sc.plant, sc.ground_z)
        gains[i] = lay.gain_record(sc.gains)
        sup[i] = supervision_record(sc, spec.supervision, sc.seed, spec.seed, spec.station)
        if sc.mission is not None:
            phases = spec.supervision.loop_config(sc).phases
            assert phases is not None
            m = mission_record(sc.mission, phases, sc.gains)
            mission[i, : m.size] = m
        if spec.controller == "lqr":
            if lqr_flat is None:  # the same default K for every flight (linearised at the nominal payload)
                lqr_flat = LQRController().k_flat
            lqr_gain[i] = lqr_flat
    return FlightRecords(setup, plant, gains, lqr_gain, sup, mission, n_legs)


def metric_bands() -> Array:
    """The settling bands per axis in ``AXES`` order: m for x, y, z; degrees for the swing angles."""
    return np.array([THRESHOLDS[a] for a in AXES], dtype=np.float64)


def _columns(summary: Array) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {
        name: np.ascontiguousarray(summary[:, j]) for j, name in enumerate(SUMMARY_COLUMNS)
    }
    cols["ok"] = summary[:, lay.R_OK] != 0.0
    return cols


def run_batch(specs: Sequence[FlightSpec], threads: int | None = None) -> BatchSummary:
    """Fly every spec in compiled code over ``threads`` cores (default: all of numba's); one summary row per
    flight, in the order of ``specs``. ``ParameterError`` if a spec is invalid (``validate``)."""
    if threads is not None and threads < 1:
        raise ParameterError(f"threads must be at least 1, got {threads}")
    rec = flight_records(specs)
    summary = np.zeros((len(specs), lay.N_SUMMARY))
    width = mission_out_width(rec.n_legs) if rec.mission.shape[1] else 0
    mission_out = np.zeros((len(specs), width))
    if len(specs):
        with thread_count(threads):
            if rec.supervision[:, sv.V_ON].any():
                fly_batch_supervised(
                    rec.setup, rec.plant, rec.gains, rec.lqr_gain, rec.supervision, metric_bands(), summary,
                    rec.mission, mission_out,
                )  # fmt: skip
            else:
                fly_batch(rec.setup, rec.plant, rec.gains, rec.lqr_gain, metric_bands(), summary)
    columns = _columns(summary)
    if width:  # missions: their outcome and every leg's metrics (``core.mission_record``)
        flies = np.array([s.scenario.mission is not None for s in specs])
        columns.update(mission_columns(mission_out, flies, rec.n_legs))
    return BatchSummary(columns=columns)


def summary_row(summary: BatchSummary, i: int) -> dict[str, float | bool | None]:
    """Row ``i`` as plain Python values: floats, ``None`` for NaN (not settled, no estimate), ``ok`` a bool."""
    row: dict[str, float | bool | None] = {}
    for name in SUMMARY_COLUMNS:
        v = summary.columns[name][i]
        if name == "ok":
            row[name] = bool(v)
        else:
            f = float(v)
            row[name] = f if math.isfinite(f) else None
    return row


def _sanitized(summary: Array, supervised: bool) -> int:
    v = summary[lay.R_SANITIZED]
    return int(v) if supervised and math.isfinite(v) else 0


def run_flight(spec: FlightSpec) -> FlightArrays:
    """Fly one spec in compiled code and return every control tick (``ParameterError`` if invalid); in
    bounded memory, chunk by chunk: ``core.compiled_flight.CompiledFlight``."""
    rec = flight_records([spec])
    sc = spec.scenario
    ticks = np.zeros((flight_ticks(sc.duration, sc.control_rate) + 1, lay.N_RECORD))  # room for every tick
    summary = np.zeros((1, lay.N_SUMMARY))
    mission_out = np.zeros(mission_out_width(rec.n_legs) if sc.mission is not None else 0)
    s, g, sup, m = rec.setup[0], rec.gains[0], rec.supervision[0], rec.mission[0]
    rows = fly_flight(
        s, rec.plant[0], g, rec.lqr_gain[0], sup, metric_bands(), flight_wind(s), start_state(s, g, sup, m),
        summary[0], ticks, m, mission_out,
    )  # fmt: skip
    return flight_arrays(ticks[:rows], spec, bool(sup[sv.V_ON] != 0.0), summary, mission_out, rec.n_legs)


def flight_arrays(
    ticks: Array, spec: FlightSpec, on: bool, summary: Array | None, mission_out: Array, n_legs: int
) -> FlightArrays:
    """The record rows ``ticks`` (``C_*``) of a flight of ``spec`` (``on``: supervised) as ``FlightArrays``,
    with the flight's summary record (a row of ``R_*``; None: not flown to its end yet, an empty summary)
    and, for a mission, its outcome from ``mission_out``."""
    sc = spec.scenario
    flies = sc.mission is not None
    row = summary_row(BatchSummary(columns=_columns(summary)), 0) if summary is not None else {}
    return FlightArrays(
        t=ticks[:, lay.C_T].copy(),
        q=ticks[:, lay.C_Q : lay.C_Q + 5].copy(),
        dq=ticks[:, lay.C_DQ : lay.C_DQ + 5].copy(),
        target=ticks[:, lay.C_TARGET : lay.C_TARGET + 3].copy(),
        force=ticks[:, lay.C_FORCE : lay.C_FORCE + 3].copy(),
        estimates=ticks[:, lay.C_EST : lay.C_EST + 4].copy(),
        tilt=ticks[:, lay.C_TILT].copy(),
        at_limit=ticks[:, lay.C_AT_LIMIT] != 0.0,
        mode="track",
        modes=tuple(MODE_NAMES[ticks[:, lay.C_MODE].astype(np.int64)].tolist()) if on else None,
        true_q=ticks[:, lay.C_TRUE : lay.C_TRUE + 5].copy() if on else None,
        true_dq=ticks[:, lay.C_TRUE + 5 : lay.C_TRUE + 10].copy() if on else None,
        gains=sc.gains,
        summary=row,
        tension=ticks[:, lay.C_TENSION].copy(),
        slack=ticks[:, lay.C_SLACK] != 0.0,
        sanitized_ticks=_sanitized(summary[0], on) if summary is not None else 0,
        leg=ticks[:, lay.C_LEG].astype(np.int64) if flies else None,
        mission=mission_outcome(mission_out, n_legs) if flies and summary is not None else None,
    )
