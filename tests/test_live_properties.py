"""Property tests (hypothesis): whatever the state, the estimate or the mocap stream, the command is finite and
within its limits (issue 5: "no cmd ever carries a NaN or infinite number")."""

from __future__ import annotations

import dataclasses
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.station.station import command_of
from core.controllers.adaptive import AdaptiveController, AdaptiveState
from core.controllers.base import Controller, Measurement
from core.controllers.lqr import LQRController
from core.estimation import (
    EstimatorState,
    GateState,
    MocapSample,
    estimator_restart,
    estimator_update,
    gate_sample,
    measurement,
)
from core.log_schema import MODES
from core.loop import LoopConfig, LoopInput, LoopOutput, LoopState, initial_loop_state, loop_step
from core.params import GAIN_NAMES, Gains, field_meta
from core.safety import SafetyConfig
from transports.codec import decode_cmd, encode_cmd

ADAPTIVE = AdaptiveController()
LQR = LQRController()
LCFG = LoopConfig.for_plant(1.0082, 0.0761, 9.81, safety=SafetyConfig(resume_after_s=0.0))
ANY = st.floats(allow_nan=True, allow_infinity=True)
WIDE = st.floats(min_value=-1e6, max_value=1e6)


def _gain(name: str) -> st.SearchStrategy[float]:
    meta = field_meta(Gains, name)
    lo, hi = meta["min"], meta["max"]
    return st.floats(min_value=lo, max_value=hi, exclude_min=bool(meta["min_open"]))


GAINS = st.builds(Gains, **{name: _gain(name) for name in GAIN_NAMES})
VEC5 = st.tuples(ANY, ANY, ANY, ANY, ANY)
ADAPTIVE_STATES = st.builds(AdaptiveState, m_p_hat=ANY, c_x_hat=ANY, c_y_hat=ANY, c_z_hat=ANY)
AGES = st.one_of(ANY, st.floats(min_value=0.0, max_value=0.09))


def assert_command_ok(out: LoopOutput, cfg: LoopConfig) -> None:
    f, q, thrust = out.force, out.attitude, out.thrust
    assert q is not None and thrust is not None
    values = (*f, *q, thrust)
    assert all(math.isfinite(v) for v in values), values
    lim = cfg.limits
    assert f[2] >= 0.0
    assert math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2) <= lim.max_force * (1 + 1e-9)
    assert math.hypot(f[0], f[1]) <= f[2] * math.tan(lim.max_tilt_rad) * (1 + 1e-9) + 1e-12
    assert 0.0 <= thrust <= lim.max_thrust
    assert abs(math.sqrt(sum(v * v for v in q)) - 1.0) < 1e-9
    up = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)  # body z axis . world z
    assert up >= math.cos(lim.max_tilt_rad) - 1e-9
    assert out.mode in MODES
    if out.mode in ("kill", "idle"):
        assert thrust == 0.0
    # And it always encodes (JSON with no NaN) and decodes back.
    cmd = command_of(out, 1.0, 3, 7)
    assert decode_cmd(encode_cmd(cmd)) == cmd


def _state(controller: Controller[object], gains: Gains, cstate: object, mode_ticks: int) -> LoopState:
    s = initial_loop_state(controller, gains, (0.5, -1.0, -1.7), config=LCFG)
    return dataclasses.replace(s, controller_state=cstate if cstate is not None else s.controller_state)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    gains=GAINS,
    cstate=ADAPTIVE_STATES,
    q=VEC5,
    dq=VEC5,
    target=st.tuples(WIDE, WIDE, WIDE),
    ages=st.lists(st.tuples(AGES, AGES, st.booleans(), st.booleans()), min_size=1, max_size=6),
    dt=ANY,
)
def test_adaptive_command_is_finite_and_within_limits_for_arbitrary_states(
    gains: Gains,
    cstate: AdaptiveState,
    q: tuple[float, ...],
    dq: tuple[float, ...],
    target: tuple[float, float, float],
    ages: list[tuple[float, float, bool, bool]],
    dt: float,
) -> None:
    state = dataclasses.replace(_state(ADAPTIVE, gains, cstate, 0), target=target)
    meas = Measurement(q=q, dq=dq)  # type: ignore[arg-type]
    for i, (age, page, kill, confirm) in enumerate(ages):
        inp = LoopInput(t=0.01 * i, meas=meas, mocap_age=age, payload_age=page, kill=kill, confirm=confirm)
        out, state = loop_step(ADAPTIVE, state, inp, dt)
        assert_command_ok(out, LCFG)


@settings(max_examples=200, deadline=None)
@given(q=VEC5, dq=VEC5, ages=st.tuples(AGES, AGES), dt=ANY)
def test_lqr_command_is_finite_and_within_limits_for_arbitrary_states(
    q: tuple[float, ...], dq: tuple[float, ...], ages: tuple[float, float], dt: float
) -> None:
    state = _state(LQR, Gains(), None, 0)
    meas = Measurement(q=q, dq=dq)  # type: ignore[arg-type]
    for i in range(3):
        out, state = loop_step(LQR, state, LoopInput(0.01 * i, meas, ages[0], ages[1]), dt)
        assert_command_ok(out, LCFG)


_POS = st.floats(min_value=-50.0, max_value=50.0)
_SAMPLE = st.tuples(
    st.floats(min_value=1e-5, max_value=0.3),  # sender time step, s
    st.integers(min_value=-3, max_value=40),  # seq step (duplicates and going back included)
    st.tuples(_POS, _POS, _POS),
    st.tuples(_POS, _POS, _POS),
    st.booleans(),
    st.booleans(),
    st.floats(min_value=0.0, max_value=0.3),  # receiver time step, s
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=st.lists(_SAMPLE, min_size=1, max_size=60), gains=GAINS)
def test_any_mocap_stream_through_gate_estimator_and_loop_gives_valid_commands(
    stream: list[tuple[float, int, tuple[float, ...], tuple[float, ...], bool, bool, float]], gains: Gains
) -> None:
    """The whole live pipeline on arbitrary (finite, as the codec guarantees) mocap: the estimate stays
    finite and every command is finite and within its limits."""
    gate, est = GateState(), EstimatorState()
    state = _state(ADAPTIVE, gains, None, 0)
    t_send, seq, now = 0.0, 0, 0.0
    last_quad = last_payload = -math.inf
    for dts, dseq, quad, payload, qv, pv, dnow in stream:
        t_send += dts
        seq += dseq
        now += dnow
        sample = MocapSample(
            t=t_send,
            seq=seq,
            quad_p=quad,  # type: ignore[arg-type]
            quad_valid=qv,
            payload_p=payload,  # type: ignore[arg-type]
            payload_valid=pv,
        )
        result, gate = gate_sample(gate, sample, now)
        if result.reason is None:
            est = estimator_update(est, result.sample, 1.085)
            if result.sample.quad_valid:
                last_quad = now
            if est.t_swing == result.sample.t:
                last_payload = now
        m = measurement(est, ahead=now - last_quad if last_quad > -math.inf else 0.0)
        if m is not None:
            assert all(math.isfinite(v) for v in (*m.q, *m.dq))
        meas = m if m is not None else Measurement((0.0,) * 5, (0.0,) * 5)  # type: ignore[arg-type]
        inp = LoopInput(t=now, meas=meas, mocap_age=now - last_quad, payload_age=now - last_payload)
        out, state = loop_step(ADAPTIVE, state, inp, min(max(dnow, 0.0), 0.1))
        assert_command_ok(out, LCFG)


_STEP = st.one_of(st.floats(min_value=-0.05, max_value=0.05), st.floats(min_value=-3.0, max_value=3.0))
_FRAME = st.tuples(
    st.floats(min_value=0.0, max_value=0.05),  # sender time step, s (0: not increasing)
    st.sampled_from([1, 1, 1, 2, 0, -1]),  # seq step
    st.tuples(_STEP, _STEP, _STEP),  # quadrotor step, m (small, or a jump)
    st.tuples(_STEP, _STEP, _STEP),  # payload offset step, m
    st.booleans(),
    st.booleans(),
    st.sampled_from([1 / 240, 1 / 240, 0.02, 1.5]),  # receiver time step, s (1.5: the stream restarts)
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=st.lists(_FRAME, min_size=1, max_size=80))
def test_the_stations_compiled_feed_gates_and_estimates_as_the_reference(
    stream: list[tuple[float, int, tuple[float, ...], tuple[float, ...], bool, bool, float]],
) -> None:
    """``MocapFeed`` (the compiled gate and estimator) against ``core.estimation`` on streams with jumps,
    re-anchoring runs, restarts, untracked bodies and seq or time going back: the same verdicts and notes,
    and the same estimate to 1e-12."""
    from app.station.feed import MocapFeed
    from app.station.settings import LiveSettings

    settings_ = LiveSettings()
    feed = MocapFeed(1.085, settings_)
    gate, est = GateState(), EstimatorState()
    t_send, seq, now = 0.0, 0, 0.0
    quad, offset = [0.0, 0.0, 1.5], [0.0, 0.0, -1.085]
    last_quad = -math.inf
    for dts, dseq, dq, dp, qv, pv, dnow in stream:
        t_send, seq, now = t_send + dts, seq + dseq, now + dnow
        quad = [a + b for a, b in zip(quad, dq, strict=True)]
        offset = [a + 0.1 * b for a, b in zip(offset, dp, strict=True)]
        payload = [a + b for a, b in zip(quad, offset, strict=True)]
        nan3 = (math.nan,) * 3
        sample = MocapSample(
            t=t_send,
            seq=seq,
            quad_p=tuple(quad) if qv else nan3,  # type: ignore[arg-type]
            quad_valid=qv,
            payload_p=tuple(payload) if pv else nan3,  # type: ignore[arg-type]
            payload_valid=pv,
        )
        offer = feed.offer_sample(now, sample)
        result, gate = gate_sample(gate, sample, now, settings_.supervision.gate)
        assert offer.reason == result.reason
        if result.reason is not None:
            continue
        assert offer.notes == result.notes
        if "reanchored" in result.notes or "payload_reanchored" in result.notes:
            est = estimator_restart(est, quad="reanchored" in result.notes)
        est = estimator_update(est, result.sample, 1.085, settings_.supervision.estimator)
        if result.sample.quad_valid:
            last_quad = now
        got = feed.estimate
        assert (got.quad is None) == (est.quad is None) and (got.swing is None) == (est.swing is None)
        assert (got.length_ok, got.slack) == (est.length_ok, est.slack)
        assert math.isclose(got.length, est.length, abs_tol=1e-12) or (
            math.isnan(got.length) and math.isnan(est.length)
        )
        ref = measurement(est, ahead=0.01)
        m = feed.measurement(last_quad + 0.01)
        assert (m is None) == (ref is None)
        if m is not None and ref is not None:
            for a, b in zip((*m.q, *m.dq), (*ref.q, *ref.dq), strict=True):
                assert abs(a - b) <= 1e-12 * max(1.0, abs(b))


def test_the_compiled_feed_reanchors_on_a_run_of_consistent_jumps() -> None:
    """A marker swap moves the quadrotor 5 m for good: four samples are dropped as jumps, the fifth is taken
    with the ``reanchored`` note, and the filters restart there: no rate made of the 5 m step."""
    from app.station.feed import MocapFeed
    from app.station.settings import LiveSettings

    feed = MocapFeed(1.085, LiveSettings())
    reasons, notes = [], []
    for k in range(12):
        x = 0.0 if k < 6 else 5.0
        sample = MocapSample(t=k / 240, seq=k, quad_p=(x, 0.0, 1.5), quad_valid=True)
        offer = feed.offer_sample(k / 240, sample)
        reasons.append(offer.reason)
        notes.append(offer.notes)
    assert reasons == [None] * 6 + ["jump"] * 4 + [None, None]
    assert notes[10] == ("reanchored",) and notes[11] == ()
    m = feed.measurement(11 / 240)
    assert m is not None and abs(m.q[0] - 5.0) < 1e-3 and abs(m.dq[0]) < 1e-3


def test_the_compiled_feed_reanchors_the_payload_and_restarts_the_swing_filters() -> None:
    """The payload marker moves 3 m for good: four frames keep the quadrotor and mark the payload untracked
    (``payload_jump``), the fifth takes it (``payload_reanchored``) and the swing filters restart there."""
    from app.station.feed import MocapFeed
    from app.station.settings import LiveSettings

    feed = MocapFeed(1.085, LiveSettings())
    notes = []
    for k in range(12):
        payload = (0.0, 0.0, 0.415) if k < 6 else (3.0, 0.0, 0.415)
        sample = MocapSample(
            t=k / 240, seq=k, quad_p=(0.0, 0.0, 1.5), quad_valid=True, payload_p=payload, payload_valid=True
        )
        offer = feed.offer_sample(k / 240, sample)
        assert offer.reason is None
        notes.append(offer.notes)
    assert notes[6:10] == [("payload_jump",)] * 4 and notes[10] == ("payload_reanchored",) and notes[11] == ()
    m = feed.measurement(11 / 240)
    assert m is not None and abs(m.q[3] - math.atan2(3.0, 1.085)) < 1e-3 and abs(m.dq[3]) < 1e-3
