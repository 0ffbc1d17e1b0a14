"""The flight phases of a mission, floor to floor, as a pure state machine (no clock of its own).

Phases (each is a ``mode`` in the log and the ``state`` message), in order:

* ``ground``: on the floor, zero thrust; a take-off starts ``takeoff.at_s`` s after the phases' first tick
  (the first measurement the loop flies on: a MAVLink vehicle's after it is armed) or on the operator's
  *Take off*.
* ``takeoff``: the setpoint climbs at most ``climb_mps`` to ``clearance_fraction l`` above the payload's
  measured position (the cable stays slack: ``sqrt((0.7 l)^2 + (0.5 l)^2) < l``), then moves over the payload.
  The swing terms are off (the position law of ``phase_force``, without swing damping while the payload rests).
* ``lift``: the setpoint climbs at ``lift_mps`` until the payload leaves the floor (the measured
  quad-payload distance is at least ``taut_fraction l`` and the payload is ``lift_margin_m`` above the
  floor); the vehicle then hovers until the swing is below ``lift_swing_rad``, carries the payload to the
  take-off's ``hover`` point at ``climb_mps`` and settles there.
* ``track``: the legs, each a step (or a target moving at ``speed_mps``) flown by the paper's law.
* ``setdown``: over the set-down point, then a descent at ``descend_mps`` (``final_mps`` for the last
  ``final_height_m`` of the payload's height). The payload's touchdown: the cable slack (distance below
  ``taut_fraction l``) with the payload at the floor for ``rest_s``, or the thrust dropping below
  ``(m_q + m_p / 2) g`` with the payload within 10 cm of the floor (the second sign, as ArduPilot's
  ``NAV_PAYLOAD_PLACE`` uses).
* ``offset``: down to ``offset_fraction l`` above the floor (the cable slack), then ``offset_fraction l``
  sideways from the payload, towards where the vehicle started.
* ``landing``: the descent at ``descend_mps`` (``final_mps`` for the last ``final_height_m``); touchdown is a
  vertical speed (smoothed over ``speed_tau_s``) below ``touchdown_speed`` for ``touchdown_s`` within 10 cm
  of the floor (PX4's and ArduCopter's land detectors), then ``ground`` again.

While the payload rests on the floor on a slack cable (``payload_resting``) the swing angles are those of a
cable lying on the floor, not a swing: ``core.loop`` tells ``core.safety`` not to judge them then.
Positions in m (world frame, z up), velocities in m/s, angles in rad, forces in N, times in s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from core.mission import Leg, Mission

Vec3 = tuple[float, float, float]

#: The phases, in flight order.
PHASES: tuple[str, ...] = ("ground", "takeoff", "lift", "track", "setdown", "offset", "landing")
#: The phases flown by ``phase_force`` (the position law), not the paper's law.
POSITION_PHASES: tuple[str, ...] = ("takeoff", "lift", "setdown", "offset", "landing")
NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class PhaseConfig:
    """The limits of the phases (the ``[live]`` table): speeds in m/s, distances in m or as fractions of the
    cable length ``cable_length`` (m), angles in rad, times in s; ``ground_z`` (m, world z) the floor;
    ``m_q``, ``m_p`` (kg) and ``g`` (m/s^2) as the controller knows them; ``kp`` (1/s^2), ``kd`` (1/s) and
    ``swing_damping`` (1/s) the position law per unit of mass."""

    ground_z: float
    cable_length: float
    m_q: float
    m_p: float
    g: float = 9.81
    climb_mps: float = 0.5
    lift_mps: float = 0.15
    descend_mps: float = 0.3
    final_mps: float = 0.15
    final_height_m: float = 0.3
    lift_swing_rad: float = math.radians(5.0)
    taut_fraction: float = 0.97
    lift_margin_m: float = 0.05
    rest_m: float = 0.05
    rest_s: float = 0.1
    clearance_fraction: float = 0.5
    offset_fraction: float = 0.6
    touchdown_speed: float = 0.1
    touchdown_s: float = 1.0
    arrive_m: float = 0.05
    speed_tau_s: float = 0.3
    kp: float = 4.0
    kd: float = 4.0
    swing_damping: float = 0.5


@dataclass(frozen=True, slots=True)
class PhaseState:
    """Where the mission is: the phase, since when (s), its sub-step, the leg flown (1-based; 0: none) and
    since when, the moving setpoint (m) and the target it moves to, when a detector's condition began
    (s, None: not holding), the vehicle's start (m: where ``offset`` retreats towards), whether the mission
    is done (landed, or the last leg held without a set-down); ``force_z`` (N) the last commanded vertical
    force (the loop sets it after each tick: the set-down's thrust sign); ``vz_smooth`` (m/s) the vertical
    speed through a first-order low-pass of ``PhaseConfig.speed_tau_s`` (the land detector's: a mocap
    estimate's speed jitters by a tenth of a m/s on a vehicle standing still); ``legs``: the legs in force
    when the operator changed them (*Go to*, *Step test*; None: the mission's), ``setdown_point`` (x, y in
    m) where the operator's *Set down and land* puts the payload (None: the mission's set-down point)."""

    phase: str
    since: float = 0.0
    step: int = 0
    leg: int = 0
    leg_since: float = 0.0
    setpoint: Vec3 | None = None
    leg_from: Vec3 | None = None
    holding_since: float | None = None
    home: Vec3 | None = None
    done: bool = False
    force_z: float = math.nan
    vz_smooth: float = 0.0
    legs: tuple[Leg, ...] | None = None
    setdown_point: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class Observation:
    """What the phases look at: loop time ``t`` (s), the quadrotor's position (m) and velocity (m/s), the
    swing angles and rates (rad, rad/s), the payload's measured position (m; NaN when not tracked) and the
    last commanded vertical force ``force_z`` (N)."""

    t: float
    position: Vec3
    velocity: Vec3
    swing: tuple[float, float]
    swing_rate: tuple[float, float]
    payload: Vec3 = NAN3
    force_z: float = math.nan


@dataclass(frozen=True, slots=True)
class PhaseCommand:
    """What a phase asks of the loop this tick: the phase (a log mode), ``law`` (``zero``: no thrust;
    ``law``: the paper's law on ``setpoint`` as its target; ``position``: ``phase_force`` about
    ``setpoint`` with the feed-forward ``velocity``), the leg (1-based, 0: none) and whether it starts
    now, whether the payload hangs on the cable (``loaded``: the weight the position law carries), and the
    reason of a phase change (empty when the phase is unchanged)."""

    phase: str
    law: str
    setpoint: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    leg: int = 0
    leg_started: bool = False
    loaded: bool = True
    reason: str = ""


def initial_phase_state(mission: Mission) -> PhaseState:
    """On the floor before a take-off; otherwise flying the first leg from the first tick."""
    return PhaseState(phase="ground" if mission.takeoff is not None else "track")


def cable_distance(obs: Observation) -> float:
    """The measured quad-payload distance (m; NaN while the payload is not tracked)."""
    p, q = obs.payload, obs.position
    return math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)


def payload_resting(obs: Observation, cfg: PhaseConfig) -> bool:
    """The payload lies on the floor (within ``rest_m``) on a slack cable: its swing angles mean nothing."""
    d = cable_distance(obs)
    return (
        math.isfinite(d)
        and obs.payload[2] - cfg.ground_z <= cfg.rest_m
        and d < cfg.taut_fraction * cfg.cable_length
    )


def _toward(sp: Vec3, goal: Vec3, speed: float, dt: float) -> tuple[Vec3, Vec3, bool]:
    """``sp`` moved toward ``goal`` by at most ``speed dt``: the new setpoint, its velocity, and arrival."""
    dx, dy, dz = goal[0] - sp[0], goal[1] - sp[1], goal[2] - sp[2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    step = speed * dt
    if dist <= step or dist == 0.0:
        return goal, (0.0, 0.0, 0.0), True
    k = step / dist
    v = speed / dist
    return (sp[0] + k * dx, sp[1] + k * dy, sp[2] + k * dz), (v * dx, v * dy, v * dz), False


def _to_height(
    st: PhaseState, sp: Vec3, pos: Vec3, z: float, speed: float, dt: float, tol: float
) -> tuple[PhaseState, Vec3, Vec3]:
    """The setpoint moved vertically toward height ``z`` (m) at ``speed`` (m/s); the next step (1) once it is
    there and the vehicle within ``tol`` (m) of it. Returns the state, the setpoint and its velocity."""
    sp, v, arrived = _toward(sp, (sp[0], sp[1], z), speed, dt)
    return dataclasses.replace(st, setpoint=sp, step=1 if arrived and abs(pos[2] - z) < tol else 0), sp, v


def _near(a: Vec3, b: Vec3, tol: float) -> bool:
    return math.dist(a, b) <= tol


def _swing(obs: Observation) -> float:
    return max(abs(obs.swing[0]), abs(obs.swing[1]))


def _enter(st: PhaseState, phase: str, t: float, setpoint: Vec3, **kw: object) -> PhaseState:
    return dataclasses.replace(st, phase=phase, since=t, step=0, setpoint=setpoint, holding_since=None, **kw)  # type: ignore[arg-type]


def _held(st: PhaseState, condition: bool, t: float, needed_s: float) -> tuple[PhaseState, bool]:
    """Track how long ``condition`` has held; whether it has held ``needed_s``."""
    if not condition:
        return (dataclasses.replace(st, holding_since=None) if st.holding_since is not None else st), False
    since = st.holding_since if st.holding_since is not None else t
    return dataclasses.replace(st, holding_since=since), t - since >= needed_s - 1e-9


def phase_step(
    mission: Mission,
    cfg: PhaseConfig,
    st: PhaseState,
    obs: Observation,
    dt: float,
    *,
    takeoff: bool = False,
    resumed: bool = False,
    legs: tuple[Leg, ...] | None = None,
    setdown: bool = False,
) -> tuple[PhaseState, PhaseCommand]:
    """One tick of the phases at ``obs.t`` (``dt`` s since the last): the new state and what to fly.

    ``takeoff``: the operator asked for the take-off this tick; ``resumed``: the loop flew a failsafe's hold
    or land until this tick, so a moving setpoint starts again from where the vehicle is. While the legs fly
    (``track``), ``legs`` (the operator's *Go to* or *Step test*) replace the legs not yet flown and start
    now, the last one held until the next request; ``setdown`` (*Set down and land*) ends the legs: the
    payload is set down below where the vehicle is (or at the mission's set-down point), then it lands.
    """
    t, pos = obs.t, obs.position
    if st.home is None:  # the first tick: a take-off's at_s counts from here (a live vehicle's first sample)
        st = dataclasses.replace(st, home=pos, since=t)
    if st.phase == "landing":  # the land detector's smoothed vertical speed
        w = min(1.0, dt / cfg.speed_tau_s) if dt > 0.0 else 0.0
        st = dataclasses.replace(st, vz_smooth=st.vz_smooth + w * (obs.velocity[2] - st.vz_smooth))
    if resumed or st.setpoint is None:
        st = dataclasses.replace(st, setpoint=pos)
    sp = st.setpoint if st.setpoint is not None else pos
    l = cfg.cable_length
    payload_known = all(map(math.isfinite, obs.payload))
    d = cable_distance(obs)
    resting = payload_resting(obs, cfg)
    taut = math.isfinite(d) and d >= cfg.taut_fraction * l
    loaded = not resting or taut
    floor = cfg.ground_z

    if st.phase == "ground":
        wants = (
            mission.takeoff is not None
            and not st.done
            and (takeoff or t - st.since >= mission.takeoff.at_s - 1e-9)
        )
        if wants:
            st = _enter(st, "takeoff", t, pos)
            return st, PhaseCommand("takeoff", "position", pos, loaded=False, reason="take-off")
        return st, PhaseCommand("ground", "zero", pos, loaded=False)

    if st.phase == "takeoff":
        if not payload_known:  # nothing to take off to: hold the setpoint
            return st, PhaseCommand("takeoff", "position", sp, loaded=loaded)
        z_c = obs.payload[2] + cfg.clearance_fraction * l
        if st.step == 0:
            st, sp, v = _to_height(st, sp, pos, z_c, cfg.climb_mps, dt, cfg.arrive_m)
            return st, PhaseCommand("takeoff", "position", sp, v, loaded=loaded)
        goal = (obs.payload[0], obs.payload[1], z_c)
        sp, v, arrived = _toward(sp, goal, cfg.climb_mps, dt)
        over = math.hypot(pos[0] - obs.payload[0], pos[1] - obs.payload[1]) < cfg.arrive_m
        slow = math.hypot(obs.velocity[0], obs.velocity[1]) < 0.1
        if arrived and over and slow:
            st = _enter(st, "lift", t, sp)
            return st, PhaseCommand("lift", "position", sp, loaded=loaded, reason="over the payload")
        return dataclasses.replace(st, setpoint=sp), PhaseCommand("takeoff", "position", sp, v, loaded=loaded)

    if st.phase == "lift":
        hover = mission.takeoff.hover if mission.takeoff is not None else sp
        if st.step == 0:  # climb slowly until the payload leaves the floor
            lifted = taut and payload_known and obs.payload[2] - floor >= cfg.lift_margin_m
            if lifted:
                st = dataclasses.replace(st, step=1, setpoint=sp)
                why = f"lift-off: cable taut at {d:.3f} m, payload {obs.payload[2] - floor:.3f} m above the floor"
                return st, PhaseCommand("lift", "position", sp, reason=why)
            goal = (sp[0], sp[1], floor + 1.3 * l)  # beyond lift-off: a climb that ends there lifted nothing
            sp, v, _ = _toward(sp, goal, cfg.lift_mps, dt)
            return dataclasses.replace(st, setpoint=sp), PhaseCommand(
                "lift", "position", sp, v, loaded=loaded
            )
        if st.step == 1:  # hover until the swing settles
            if _swing(obs) < cfg.lift_swing_rad:
                st = dataclasses.replace(st, step=2)
            return st, PhaseCommand("lift", "position", sp)
        sp, v, arrived = _toward(sp, hover, cfg.climb_mps, dt)
        st = dataclasses.replace(st, setpoint=sp)
        if arrived and _near(pos, hover, 2.0 * cfg.arrive_m) and _swing(obs) < cfg.lift_swing_rad:
            return _start_leg(mission, st, t, 0, hover, "lifted and settled at the hover point")
        return st, PhaseCommand("lift", "position", sp, v)

    if st.phase == "track":
        if (
            st.leg == 0 and not st.done and _legs(mission, st)
        ):  # the first tick of a mission without a take-off
            return _start_leg(mission, st, t, 0, pos, "mission start")
        if setdown:
            point = mission.setdown.point if mission.setdown is not None else (pos[0], pos[1])
            st = _enter(st, "setdown", t, pos, leg=0, setdown_point=point, done=False)
            return st, PhaseCommand("setdown", "position", pos, reason="operator: set down and land")
        if legs:
            flown = _legs(mission, st)[: st.leg] if not st.done else _legs(mission, st)
            held = Leg(legs[-1].target, math.inf)  # the last request's target, until the next one
            st = dataclasses.replace(st, legs=(*flown, *legs, held), done=False)
            return _start_leg(mission, st, t, len(flown), sp, "operator")
        if st.done or st.leg == 0:  # past the legs, or none yet (an operator's): hold the setpoint
            return st, PhaseCommand("track", "law", sp, leg=0)
        leg = _legs(mission, st)[st.leg - 1]
        target: Vec3 = leg.target
        if leg.speed_mps is not None:
            start = st.leg_from if st.leg_from is not None else pos
            travelled = leg.speed_mps * (t - st.leg_since)
            target, _, _ = _toward(start, leg.target, 1.0, travelled)
        if t - st.leg_since >= leg.hold_s - 1e-9:
            if st.leg < len(_legs(mission, st)):
                return _start_leg(mission, st, t, st.leg, leg.target, f"leg {st.leg} held {leg.hold_s:g} s")
            if mission.setdown is not None:
                st = _enter(st, "setdown", t, pos, leg=0)
                return st, PhaseCommand("setdown", "position", pos, reason="legs done: set down")
            st = dataclasses.replace(st, done=True, leg=0, setpoint=leg.target)
            return st, PhaseCommand("track", "law", leg.target, reason="mission complete")
        return dataclasses.replace(st, setpoint=target), PhaseCommand("track", "law", target, leg=st.leg)

    if st.phase == "setdown":
        point = st.setdown_point or (
            mission.setdown.point if mission.setdown is not None else (pos[0], pos[1])
        )
        st = dataclasses.replace(st, setdown_point=point)
        if st.step == 0:  # over the set-down point at the present height
            goal = (point[0], point[1], sp[2])
            sp, v, arrived = _toward(sp, goal, cfg.climb_mps, dt)
            st = dataclasses.replace(st, setpoint=sp)
            if arrived and _near(pos, goal, 2.0 * cfg.arrive_m) and _swing(obs) < cfg.lift_swing_rad:
                st = dataclasses.replace(st, step=1)
            return st, PhaseCommand("setdown", "position", sp, v)
        height = obs.payload[2] - floor if payload_known else pos[2] - l - floor
        speed = cfg.final_mps if height < cfg.final_height_m else cfg.descend_mps
        goal = (point[0], point[1], floor - 0.1)
        sp, v, _ = _toward(sp, goal, speed, dt)
        st = dataclasses.replace(st, setpoint=sp)
        light = obs.force_z < (cfg.m_q + 0.5 * cfg.m_p) * cfg.g and payload_known and height < 0.1
        st, down = _held(st, resting or light, t, cfg.rest_s)
        if down:
            why = "payload on the floor: cable slack" if resting else "payload on the floor: thrust dropped"
            st = _enter(st, "offset", t, pos)
            return st, PhaseCommand("offset", "position", pos, loaded=False, reason=why)
        return st, PhaseCommand("setdown", "position", sp, v)

    if st.phase == "offset":
        ref = obs.payload if payload_known else (sp[0], sp[1], floor)
        z_off = floor + cfg.offset_fraction * l
        if st.step == 0:
            st, sp, v = _to_height(st, sp, pos, z_off, cfg.descend_mps, dt, cfg.arrive_m)
            return st, PhaseCommand("offset", "position", sp, v, loaded=loaded)
        home = st.home if st.home is not None else (ref[0] - 1.0, ref[1], floor)
        hx, hy = home[0] - ref[0], home[1] - ref[1]
        n = math.hypot(hx, hy)
        ux, uy = (hx / n, hy / n) if n > 0.1 else (-1.0, 0.0)
        r = cfg.offset_fraction * l
        goal = (ref[0] + r * ux, ref[1] + r * uy, z_off) if st.step == 1 else sp
        if st.step == 1:
            st = dataclasses.replace(st, step=2, leg_from=goal)  # the retreat point, fixed once
        goal = st.leg_from if st.leg_from is not None else goal
        sp, v, arrived = _toward(sp, goal, cfg.climb_mps, dt)
        st = dataclasses.replace(st, setpoint=sp)
        if arrived and _near(pos, goal, 2.0 * cfg.arrive_m):
            st = _enter(st, "landing", t, sp, leg_from=None)
            return st, PhaseCommand("landing", "position", sp, loaded=loaded, reason="clear of the payload")
        return st, PhaseCommand("offset", "position", sp, v, loaded=loaded)

    # landing: the setpoint goes on below the floor at the final speed, so that once the legs are down the
    # thrust falls steadily below the weight (ArduCopter's spool-down) and the vehicle stays down
    height = pos[2] - floor
    speed = cfg.final_mps if height < cfg.final_height_m else cfg.descend_mps
    goal = (sp[0], sp[1], floor - 0.5)
    sp, v, _ = _toward(sp, goal, speed, dt)
    st = dataclasses.replace(st, setpoint=sp)
    still = abs(st.vz_smooth) < cfg.touchdown_speed and height < 0.1
    st, down = _held(st, still, t, cfg.touchdown_s)
    if down:
        st = _enter(st, "ground", t, pos, done=True)
        why = f"touchdown: vertical speed below {cfg.touchdown_speed:g} m/s for {cfg.touchdown_s:g} s"
        return st, PhaseCommand("ground", "zero", pos, loaded=False, reason=why)
    return st, PhaseCommand("landing", "position", sp, v, loaded=loaded)


def _legs(mission: Mission, st: PhaseState) -> tuple[Leg, ...]:
    """The legs in force: the operator's, or the mission's."""
    return st.legs if st.legs is not None else mission.legs


def current_leg(mission: Mission, st: PhaseState) -> Leg | None:
    """The leg being flown (None outside the legs)."""
    legs = _legs(mission, st)
    return legs[st.leg - 1] if st.phase == "track" and 0 < st.leg <= len(legs) else None


def _start_leg(
    mission: Mission, st: PhaseState, t: float, index: int, start: Vec3, why: str
) -> tuple[PhaseState, PhaseCommand]:
    """Begin leg ``index`` (0-based) at ``t`` from ``start`` (m): a step to its target, or a moving target."""
    leg = _legs(mission, st)[index]
    target = leg.target if leg.speed_mps is None else start
    st = dataclasses.replace(
        st, phase="track", since=t if st.phase != "track" else st.since, step=0, leg=index + 1, leg_since=t,
        setpoint=target, leg_from=start, holding_since=None,
    )  # fmt: skip
    reason = f"{why}: leg {index + 1}"
    return st, PhaseCommand("track", "law", target, leg=index + 1, leg_started=True, reason=reason)


def phase_force(
    cfg: PhaseConfig, cmd: PhaseCommand, position: Vec3, velocity: Vec3, swing_rate: tuple[float, float]
) -> Vec3:
    """The force (N, world) of the position law about ``cmd.setpoint`` with its feed-forward velocity.

    ``m a = m (kp (p_sp - p) + kd (v_sp - v)) + m g`` with ``m = m_q`` while the payload rests on the floor
    (``cmd.loaded`` False) and ``m_q + m_p`` while it hangs; hanging, the swing damping of
    ``core.loop.hold_force`` (``a += c l dgamma``: the quadrotor follows the payload's swing, which takes
    energy out of it).
    """
    m = cfg.m_q + (cfg.m_p if cmd.loaded else 0.0)
    sp, vs = cmd.setpoint, cmd.velocity
    kp, kd = cfg.kp, cfg.kd
    c = cfg.swing_damping * cfg.cable_length if cmd.loaded else 0.0
    ax = kp * (sp[0] - position[0]) + kd * (vs[0] - velocity[0]) + c * swing_rate[0]
    ay = kp * (sp[1] - position[1]) + kd * (vs[1] - velocity[1]) + c * swing_rate[1]
    az = kp * (sp[2] - position[2]) + kd * (vs[2] - velocity[2])
    force = (m * ax, m * ay, m * (cfg.g + az))
    return force if all(map(math.isfinite, force)) else (0.0, 0.0, m * cfg.g)
