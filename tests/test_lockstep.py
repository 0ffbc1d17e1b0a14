"""The station batch's flights side by side (``core.kernels.lockstep``) against each flight flown alone.

A batch flies the flights sweeps fly in groups of ``LANES``, their RK4 steps in vector instructions. Each
flight must get the very numbers ``fly_supervised`` gives it alone: through the failsafes (a geofence that
holds and lands, a swing limit), large swings (beyond the sine polynomials and the series of ``shifted``,
where a lane is taken again the scalar way), a diverging flight, lanes of different lengths, an empty lane,
and beside a flight that cannot join a group (mocap noise).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from core.engine import SUMMARY_COLUMNS, FlightSpec, Supervision, flight_records, run_batch, run_flight
from core.kernels import lockstep as ls
from core.kernels.flight import plant_values
from core.kernels.layout import plant_record
from core.kernels.lockstep import LANES, advance_lanes, lockstep_jobs
from core.kernels.plant_tick import plant_input_values, plant_inputs, rigid_advance
from core.safety import SafetyConfig
from core.scenarios import Disturbance, apply_overrides, case


def _spec(number: int, controller: str = "adaptive", **changes: object) -> FlightSpec:
    sc = apply_overrides(case(number), {"scenario.duration": 22.0})
    return FlightSpec(dataclasses.replace(sc, **changes), controller, station=True)


def _batch() -> list[FlightSpec]:
    rng = np.random.default_rng(7)
    base = apply_overrides(case(1), {"scenario.duration": 10.0})
    specs = []
    for _ in range(6):  # the sweep's flights: random swing and position gains
        k_dg, k_p = rng.uniform(0.3, 3.0), rng.uniform(2.0, 6.0)
        gains = dataclasses.replace(base.gains, k_dgx=k_dg, k_dgy=k_dg, k_px=k_p, k_py=k_p)
        specs.append(FlightSpec(dataclasses.replace(base, gains=gains), "adaptive", station=True))
    specs += [_spec(n, ctl) for n in (1, 2, 3, 4) for ctl in ("adaptive", "lqr")]  # 22 s: longer lanes
    fence = Supervision(safety=SafetyConfig(geofence_max=(5.0, 1.0, 5.0)))
    specs.append(dataclasses.replace(_spec(1), supervision=fence))  # case 1 starts at y = 1.5: outside
    swing = Supervision(safety=SafetyConfig(swing_limit_rad=math.radians(8.0), swing_clear_rad=0.1))
    specs.append(dataclasses.replace(_spec(4), supervision=swing))
    # A kick of 9 rad/s: swing-angle steps beyond the series, and angles beyond pi/4.
    specs.append(_spec(2, disturbance=Disturbance(t=3.0, dgamma_x=9.0, dgamma_y=-7.0)))
    wild = dataclasses.replace(base.gains, k_dgx=-40.0, k_dgy=-40.0)  # swing gains that pump the swing up
    specs.append(FlightSpec(dataclasses.replace(base, gains=wild), "adaptive", station=True))
    noisy = apply_overrides(case(1), {"scenario.duration": 10.0, "scenario.mocap_noise": 0.002})
    specs.append(FlightSpec(noisy, "adaptive", station=True, seed=3))  # mocap faults: flies alone
    return specs


@pytest.fixture(scope="module")
def batch() -> tuple[list[FlightSpec], dict[str, np.ndarray]]:
    specs = _batch()
    return specs, run_batch(specs, threads=2).columns


def test_the_batch_groups_the_flights_sweeps_fly_and_leaves_the_others_alone() -> None:
    specs = _batch()
    rec = flight_records(specs)
    groups, alone = lockstep_jobs(rec.setup, rec.supervision, rec.mission)
    together = sorted(int(j) for j in groups.ravel() if j >= 0)
    assert together == list(range(len(specs) - 1)) and alone.tolist() == [len(specs) - 1]
    assert groups.shape == (math.ceil((len(specs) - 1) / LANES), LANES) and (groups[-1] < 0).any()


def test_each_flight_of_a_group_is_the_flight_flown_alone_bit_for_bit(
    batch: tuple[list[FlightSpec], dict[str, np.ndarray]],
) -> None:
    specs, columns = batch
    for i, spec in enumerate(specs):
        alone = run_flight(spec).summary
        for name in SUMMARY_COLUMNS:
            theirs = alone[name]
            expected = math.nan if theirs is None else float(theirs)
            got = float(columns[name][i])
            assert got == expected or (math.isnan(got) and math.isnan(expected)), (i, name, got, expected)


def test_the_batch_went_through_the_failsafes_the_fallbacks_and_a_divergence(
    batch: tuple[list[FlightSpec], dict[str, np.ndarray]],
) -> None:
    specs, columns = batch
    fence, swing, kick, wild = len(specs) - 5, len(specs) - 4, len(specs) - 3, len(specs) - 2
    # What the flights alone do is checked above; this checks that the batch reaches every branch.
    assert run_flight(specs[fence]).modes is not None
    assert {"hold", "land"} <= set(run_flight(specs[fence]).modes or ())
    assert "hold" in set(run_flight(specs[swing]).modes or ())
    assert columns["max_swing_deg"][kick] > 45.0  # beyond the polynomials (pi/4)
    assert not columns["ok"][wild] and math.isfinite(columns["diverged_at"][wild])


def test_the_lanes_step_is_the_scalar_step_where_its_flags_hold_and_flags_the_rest() -> None:
    p = plant_values(plant_record(case(1).plant))
    setup = flight_records([_spec(1)]).setup[0]
    rng = np.random.default_rng(3)
    b = np.zeros(ls.N_BUFFER * LANES)
    states = []
    for k in range(LANES):
        x = rng.normal(0.0, 0.3, 10)
        x[3:5] = rng.uniform(-0.5, 0.5, 2)
        if k == 5:
            x[3] = 1.2  # beyond pi/4: the polynomials do not hold
        if k == 6:
            x[8] = 8.0  # 8 rad/s: the swing-angle steps leave the series
        force = (rng.normal(0.0, 2.0), rng.normal(0.0, 2.0), 10.6 + rng.normal(0.0, 1.0))
        states.append((tuple(x), force))
        for m in range(10):
            b[(ls.B_X + m) * LANES + k] = x[m]
        for m in range(3):
            b[(ls.B_FORCE + m) * LANES + k] = force[m]
        for m in range(13):
            b[(ls.B_PLANT + m) * LANES + k] = p[m]
        b[ls.B_H * LANES + k] = 1e-3
    advance_lanes(b)
    attitude = (1.0, 0.0, 0.0, 0.0)
    for k, (x, force) in enumerate(states):
        applied, q_sp, thrust, _tilt, _sat, trig, a1, tension, _slack = plant_inputs(
            force, 0.0, plant_input_values(setup), p, x, attitude, False, False
        )
        want, _ = rigid_advance(
            x, attitude, applied, q_sp, thrust, trig, a1, plant_input_values(setup), p, False, 1e-3, 1e-3
        )
        poly, series = b[ls.B_POLY * LANES + k], b[ls.B_SERIES * LANES + k]
        assert (poly, series) == ((0.0, 0.0) if k == 5 else (1.0, 0.0) if k == 6 else (1.0, 1.0)), k
        if series:
            got = tuple(b[(ls.B_NEW + m) * LANES + k] for m in range(10))
            assert got == want and b[ls.B_TENSION * LANES + k] == tension, k
