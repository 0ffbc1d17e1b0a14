"""core.estimation: swing angles from positions, the mocap gate, the rate filter and the cable-length check."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.estimation import (
    EstimatorConfig,
    EstimatorState,
    GateConfig,
    GateState,
    MocapSample,
    axis_init,
    axis_update,
    estimator_update,
    gate_sample,
    measurement,
    swing_angles,
)
from core.model import payload_position, payload_velocity
from core.params import PlantParams
from core.plant import PayloadPlant

P = PlantParams()
NAN3 = (math.nan, math.nan, math.nan)


def _sample(seq: int, t: float, quad: tuple[float, float, float], payload=None) -> MocapSample:  # type: ignore[no-untyped-def]
    if payload is None:
        return MocapSample(t=t, seq=seq, quad_p=quad, quad_valid=True)
    return MocapSample(t=t, seq=seq, quad_p=quad, quad_valid=True, payload_p=payload, payload_valid=True)


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-5, 5),
    y=st.floats(-5, 5),
    z=st.floats(-5, 5),
    gx=st.floats(-1.5, 1.5),
    gy=st.floats(-1.5, 1.5),
    length=st.floats(0.1, 5.0),
)
def test_swing_angles_invert_the_model_payload_position(
    x: float, y: float, z: float, gx: float, gy: float, length: float
) -> None:
    p = dataclasses.replace(P, l=length)
    payload = payload_position((x, y, z, gx, gy), p)
    got = swing_angles((x, y, z), (float(payload[0]), float(payload[1]), float(payload[2])))
    assert got is not None
    assert got[0] == pytest.approx(gx, abs=1e-7)
    assert got[1] == pytest.approx(gy, abs=1e-7)
    assert got[2] == pytest.approx(length, rel=1e-9)


def test_swing_angle_signs_follow_paper_notes() -> None:
    # gamma_x moves the payload along +X, gamma_y along +Y.
    gx, gy, _ = swing_angles((0.0, 0.0, 0.0), (0.5, 0.0, -1.0)) or (0, 0, 0)
    assert gx > 0 and gy == pytest.approx(0.0)
    gx, gy, _ = swing_angles((0.0, 0.0, 0.0), (0.0, 0.5, -1.0)) or (0, 0, 0)
    assert gy > 0 and gx == pytest.approx(0.0)
    assert swing_angles((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)) is None


# ----------------------------------------------------------------------------------------------- gate


def test_gate_drops_duplicated_and_out_of_order_seq_and_time_going_backwards() -> None:
    g = GateState()
    r, g = gate_sample(g, _sample(10, 1.00, (0, 0, 0)), now=0.0)
    assert r.reason is None
    r, g2 = gate_sample(g, _sample(10, 1.01, (0, 0, 0)), now=0.01)
    assert r.reason == "seq" and g2 == g
    r, _ = gate_sample(g, _sample(9, 1.02, (0, 0, 0)), now=0.01)
    assert r.reason == "seq"
    r, _ = gate_sample(g, _sample(11, 1.00, (0, 0, 0)), now=0.01)
    assert r.reason == "time"
    r, g = gate_sample(g, _sample(12, 1.01, (0, 0, 0)), now=0.01)  # a gap in seq is fine
    assert r.reason is None and g.last_seq == 12


def test_gate_drops_a_jump_no_vehicle_can_make_scaled_by_the_seq_gap() -> None:
    g = GateState()
    _, g = gate_sample(g, _sample(0, 0.0, (0, 0, 0)), now=0.0)
    r, g = gate_sample(g, _sample(1, 0.004, (0.6, 0, 0)), now=0.004)
    assert r.reason == "jump"
    r, g = gate_sample(g, _sample(2, 0.008, (0.01, 0, 0)), now=0.008)
    assert r.reason is None
    r, g = gate_sample(g, _sample(5, 0.02, (1.2, 0, 0)), now=0.02)  # 3 periods: up to 1.5 m
    assert r.reason is None


def test_gate_reanchors_on_a_run_of_consistent_samples() -> None:
    """If the reference itself was the glitch, a run of samples agreeing with each other wins."""
    cfg = GateConfig(reanchor_count=5)
    g = GateState()
    _, g = gate_sample(g, _sample(0, 0.0, (3.0, 0, 0)), now=0.0)  # a bad first sample
    reasons = []
    for i in range(1, 8):
        r, g = gate_sample(g, _sample(i, i * 0.004, (0.0, 0, 0)), now=i * 0.004, cfg=cfg)
        reasons.append((r.reason, r.notes))
    assert [x[0] for x in reasons[:4]] == ["jump"] * 4
    assert reasons[4] == (None, ("reanchored",))
    assert reasons[5] == (None, ())


def test_gate_accepts_a_restarted_stream_after_a_long_silence() -> None:
    g = GateState()
    _, g = gate_sample(g, _sample(500, 100.0, (0, 0, 0)), now=0.0)
    r, _ = gate_sample(g, _sample(3, 1.0, (2.0, 0, 0)), now=0.5)
    assert r.reason == "seq"
    r, g = gate_sample(g, _sample(3, 1.0, (2.0, 0, 0)), now=1.5)
    assert r.reason is None and "restart" in r.notes and g.last_seq == 3


def test_gate_marks_a_jumping_payload_untracked_but_keeps_the_quadrotor() -> None:
    g = GateState()
    _, g = gate_sample(g, _sample(0, 0.0, (0, 0, 0), (0, 0, -1.0)), now=0.0)
    r, g = gate_sample(g, _sample(1, 0.004, (0, 0, 0), (2.0, 0, -1.0)), now=0.004)
    assert r.reason is None and "payload_jump" in r.notes
    assert r.sample.quad_valid and not r.sample.payload_valid
    r, g = gate_sample(g, _sample(2, 0.008, (0, 0, 0), (0.01, 0, -1.0)), now=0.008)
    assert r.reason is None and r.sample.payload_valid


# --------------------------------------------------------------------------------------------- filter


def test_filter_follows_a_constant_velocity_exactly_with_uneven_samples() -> None:
    rng = random.Random(1)
    a = axis_init(0.0, 1e-6, 1.0)
    t = 0.0
    for _ in range(400):
        dt = rng.uniform(0.002, 0.008)
        t += dt
        a = axis_update(a, 1.5 * t, dt, q=10.0, r=1e-6)
    assert a.v == pytest.approx(1.5, abs=1e-3)
    assert a.x == pytest.approx(1.5 * t, abs=1e-4)


def _fly_free_swing(
    seconds: float, noise: float, rate: float, jitter: float, seed: int
) -> tuple[list[MocapSample], list[tuple[float, np.ndarray, np.ndarray]]]:
    """A hover force with an initial swing: samples (noisy, uneven times) and the true state at each."""
    plant = PayloadPlant(P)
    s = plant.initial_state((0.0, 0.0, -1.6, math.radians(20.0), math.radians(-12.0)), (0.3, -0.2, 0.1, 0, 0))
    rng = random.Random(seed)
    force = (0.0, 0.0, (P.m_q + P.m_p) * P.g)
    t = 0.0
    samples, truth = [], []
    seq = 0
    while t < seconds:
        dt = (1.0 / rate) * (1.0 + rng.uniform(-jitter, jitter))
        s = plant.advance(s, force, dt)
        t += dt
        seq += 1
        if rng.random() < 0.05:  # dropped frames
            continue
        pp = payload_position(s.q, P)
        n = lambda: rng.gauss(0.0, noise)  # noqa: E731
        samples.append(
            _sample(
                seq,
                t,
                (s.q[0] + n(), s.q[1] + n(), s.q[2] + n()),
                (pp[0] + n(), pp[1] + n(), pp[2] + n()),
            )
        )
        truth.append((t, np.array(s.q), np.array(s.dq)))
    return samples, truth


def test_estimator_rates_from_noisy_uneven_mocap_beat_finite_differences() -> None:
    samples, truth = _fly_free_swing(6.0, noise=0.001, rate=240.0, jitter=0.3, seed=3)
    est = EstimatorState()
    errs_q, errs_dq, fd_errs = [], [], []
    prev = None
    for s, (_, q, dq) in zip(samples, truth, strict=True):
        est = estimator_update(est, s, P.l)
        m = measurement(est)
        assert m is not None
        if s.t > 1.0:
            errs_q.append(np.array(m.q) - q)
            errs_dq.append(np.array(m.dq) - dq)
            if prev is not None:
                fd_errs.append((np.array(s.quad_p) - np.array(prev.quad_p)) / (s.t - prev.t) - dq[:3])
        prev = s
    rms_q = np.sqrt(np.mean(np.square(errs_q), axis=0))
    rms_dq = np.sqrt(np.mean(np.square(errs_dq), axis=0))
    rms_fd = np.sqrt(np.mean(np.square(fd_errs), axis=0))
    assert np.all(rms_q[:3] < 0.0015)  # m
    assert np.all(rms_q[3:] < math.radians(0.15))  # rad
    assert np.all(rms_dq[:3] < 0.07)  # m/s, against about 0.34 m/s for finite differences
    assert np.all(rms_dq[3:] < 0.1)  # rad/s
    assert np.all(rms_dq[:3] < rms_fd / 4.0)


def test_estimator_follows_the_payload_velocity_through_the_swing() -> None:
    samples, truth = _fly_free_swing(4.0, noise=0.0005, rate=240.0, jitter=0.0, seed=4)
    est = EstimatorState()
    worst = 0.0
    for s, (t, q, dq) in zip(samples, truth, strict=True):
        est = estimator_update(est, s, P.l)
        m = measurement(est)
        assert m is not None
        if t > 1.0:
            v_est = payload_velocity(m.q, m.dq, P)
            worst = max(worst, float(np.max(np.abs(v_est - payload_velocity(q, dq, P)))))
    assert worst < 0.12  # m/s, at a peak payload speed of about 1.1 m/s


def test_payload_loss_coasts_the_swing_and_keeps_the_position() -> None:
    est = EstimatorState()
    for i in range(50):
        est = estimator_update(est, _sample(i, i / 240, (0.01 * i, 0, 0), (0.01 * i, 0, -P.l)), P.l)
    t_swing = est.t_swing
    lost = MocapSample(t=51 / 240, seq=51, quad_p=(0.51, 0, 0), quad_valid=True)
    est = estimator_update(est, lost, P.l)
    assert est.t_swing == t_swing and est.t_quad == lost.t
    m = measurement(est)
    assert m is not None and m.q[0] == pytest.approx(0.51, abs=2e-3)
    untracked = MocapSample(t=52 / 240, seq=52, quad_p=NAN3, quad_valid=False)
    assert estimator_update(est, untracked, P.l) == est
    assert measurement(EstimatorState()) is None


def test_measurement_extrapolates_along_the_rates_with_a_cap() -> None:
    est = EstimatorState()
    for i in range(200):
        est = estimator_update(est, _sample(i, i / 240, (0.5 * i / 240, 0, 0)), P.l)
    m0, m1, m_far = measurement(est), measurement(est, ahead=0.1), measurement(est, ahead=10.0)
    assert m0 is not None and m1 is not None and m_far is not None
    assert m1.q[0] - m0.q[0] == pytest.approx(0.05, abs=2e-3)
    assert m_far.q[0] - m0.q[0] == pytest.approx(0.1, abs=4e-3)  # capped at 0.2 s


def test_a_long_gap_restarts_the_filters() -> None:
    est = EstimatorState()
    for i in range(100):
        est = estimator_update(est, _sample(i, i / 240, (i / 240, 0, 0)), P.l)
    est = estimator_update(est, _sample(101, 100 / 240 + 2.0, (5.0, 0, 0)), P.l)
    m = measurement(est)
    assert m is not None and m.q[0] == 5.0 and m.dq[0] == 0.0


def test_cable_length_mismatch_is_flagged_beyond_five_percent_with_hysteresis() -> None:
    cfg = EstimatorConfig(length_tau_s=0.05)

    def settle(est: EstimatorState, length: float, seq0: int) -> EstimatorState:
        for i in range(120):
            k = seq0 + i
            est = estimator_update(est, _sample(k, k / 240, (0, 0, 0), (0, 0, -length)), P.l, cfg)
        return est

    est = settle(EstimatorState(), P.l * 1.04, 0)
    assert est.length_ok and est.length == pytest.approx(P.l * 1.04, rel=1e-3)
    est = settle(est, P.l * 1.07, 200)
    assert not est.length_ok
    est = settle(est, P.l * 1.045, 400)  # inside 5 % but not inside 4 %: still flagged
    assert not est.length_ok
    est = settle(est, P.l * 1.02, 600)
    assert est.length_ok
    est = settle(est, P.l * 0.9, 800)
    assert not est.length_ok


def test_a_payload_marker_on_the_quadrotor_is_not_a_swing() -> None:
    est = estimator_update(EstimatorState(), _sample(0, 0.0, (0, 0, 0), (0.05, 0, 0)), P.l)
    assert est.swing is None and est.quad is not None
