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
from core.estimation import EstimatorState, GateState, MocapSample, estimator_update, gate_sample, measurement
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
