"""Mocap faults in the compiled engine: a flight with noise, latency, dropouts or a lost payload marker is
flown by ``core.kernels.station_flight`` exactly as ``swingfree fly`` flies it through the station
(``app.station.sim_port.fly_supervised``): the same ticks, modes, estimates, forces and metrics to 1e-9."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.sim.headless import fly_engine
from app.station.settings import LiveSettings
from app.station.sim_port import fly_supervised
from core.engine import FlightSpec, Supervision, run_batch, run_flight, summary_row
from core.kernels.supervision import mocap_gauss
from core.log_schema import FORCE_COLUMNS, STATE_COLUMNS
from core.metrics import AXES, compute_metrics
from core.params import ParameterError
from core.safety import SafetyConfig
from core.scenarios import Disturbance, Scenario, apply_overrides, case

FAULTS: dict[str, dict[str, object]] = {
    "noise": {"scenario.mocap_noise": 0.003},
    "latency": {"scenario.mocap_latency": 0.0123},  # not a multiple of the control period
    "short loss (hold)": {"scenario.mocap_loss": "2:0.3"},
    "long loss (land, gate restart)": {"scenario.mocap_loss": "2:1.5"},
    "payload loss (degraded)": {"scenario.payload_loss": "1:0.5"},
    "all at once": {
        "scenario.mocap_noise": 0.01,
        "scenario.mocap_latency": 0.02,
        "scenario.payload_loss": "3:0.4",
        "scenario.mocap_loss": "4:0.15",
    },
}


def faulty(overrides: dict[str, object], **more: object) -> Scenario:
    base = {"scenario.limits": "vehicle", "scenario.duration": 6.0}
    sc = apply_overrides(case(1), {**base, **overrides, **more})
    # A swing kick in the air: the disturbance falls on the plant's clock in both.
    return dataclasses.replace(sc, disturbance=Disturbance(t=1.5, dgamma_x=0.3, dgamma_y=-0.2))


def station_flight(sc: Scenario, controller: str) -> tuple[dict[str, np.ndarray], list[str]]:
    frame = fly_supervised(sc, controller, LiveSettings()).recorder.frame()
    return {name: frame[name].to_numpy() for name in frame.columns if name != "mode"}, list(frame["mode"])


@pytest.mark.parametrize("controller", ["adaptive", "lqr"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_the_engine_flies_each_fault_as_the_station_does(fault: str, controller: str) -> None:
    sc = faulty(FAULTS[fault])
    cols, modes = station_flight(sc, controller)
    arrays = run_flight(FlightSpec(sc, controller))
    assert arrays.t.size == cols["t"].size == round(6.0 * sc.control_rate) + 1
    assert np.max(np.abs(arrays.t - cols["t"])) <= 1e-12
    state = np.column_stack([cols[name] for name in STATE_COLUMNS])
    assert np.max(np.abs(np.hstack([arrays.q, arrays.dq]) - state)) <= 1e-9
    force = np.column_stack([cols[name] for name in FORCE_COLUMNS])
    assert np.max(np.abs(arrays.force - force)) <= 1e-9
    if controller == "adaptive":
        assert np.max(np.abs(arrays.estimates[:, 0] - cols["mp_hat"])) <= 1e-12
    assert arrays.true_q is not None and arrays.true_dq is not None
    true_state = np.column_stack([cols[f"true_{name}"] for name in STATE_COLUMNS])
    assert np.max(np.abs(np.hstack([arrays.true_q, arrays.true_dq]) - true_state)) <= 1e-9
    assert arrays.modes is not None and list(arrays.modes) == modes
    # The faults did what they are for: the failsafes of each one acted in both.
    expected = {
        "short loss (hold)": {"hold"},
        "long loss (land, gate restart)": {"hold", "land"},
        "payload loss (degraded)": {"degraded"},
        "all at once": {"degraded", "hold"},
    }.get(fault, set())
    assert expected <= set(modes)
    # The summary row (the batch kernel) is the metrics swingfree fly writes, from the station's log.
    ref = compute_metrics(cols, t0=sc.t0)
    row = summary_row(run_batch([FlightSpec(sc, controller)]), 0)
    for axis in AXES:
        for key in ("T_a", "sigma_d", "M_r", "mean"):
            want, got = ref["axes"][axis][key], row[f"{key}.{axis}"]
            assert (want is None and got is None) or abs(got - want) <= 1e-9 * max(1.0, abs(want)), (
                key,
                axis,
            )


def test_a_landed_flight_recovers_as_the_station_says_and_the_noise_is_seeded() -> None:
    sc = faulty(FAULTS["long loss (land, gate restart)"])
    modes = run_flight(FlightSpec(sc, "adaptive")).modes
    assert modes is not None
    after = modes[modes.index("land") :]
    assert "track" in after  # the mocap came back: automatic resume after 0.2 s clear
    # Noise: a pure function of (seed, frame, coordinate), standard normal over many draws.
    draws = np.array([mocap_gauss(7, seq, k) for seq in range(1, 4001) for k in range(6)])
    assert abs(draws.mean()) < 0.02 and abs(draws.std() - 1.0) < 0.02
    assert mocap_gauss(7, 10, 2) == mocap_gauss(7, 10, 2) != mocap_gauss(8, 10, 2)
    noisy = faulty({"scenario.mocap_noise": 0.005})
    a, b = (run_flight(FlightSpec(noisy, "adaptive", seed=s)).q for s in (0, 1))
    assert np.max(np.abs(a - b)) > 1e-4  # another flight seed, other noise
    again = run_flight(FlightSpec(noisy, "adaptive", seed=1)).q
    assert np.array_equal(b, again)


def test_batches_mix_plain_and_faulty_flights_independently_of_threads() -> None:
    specs = [
        FlightSpec(faulty({}), "adaptive"),
        FlightSpec(faulty(FAULTS["all at once"]), "adaptive", seed=3),
        FlightSpec(faulty(FAULTS["short loss (hold)"]), "lqr"),
        FlightSpec(faulty({"scenario.mocap_noise": 0.004}, **{"scenario.wind": "1,0,0"}), "adaptive", seed=5),
    ]
    one = run_batch(specs, threads=1)
    two = run_batch(specs, threads=2)
    alone = [run_batch([s]) for s in specs]
    for name, col in one.columns.items():
        np.testing.assert_array_equal(col, two.columns[name], err_msg=name)
        for i, single in enumerate(alone):
            np.testing.assert_array_equal(col[i], single.columns[name][0], err_msg=f"{name} flight {i}")
    assert bool(np.all(one.columns["ok"]))
    plain = run_flight(specs[0])
    assert plain.modes is None and plain.true_q is None  # no faults: the plain engine flight


def test_faults_on_the_attitude_plant_in_wind_match_the_station() -> None:
    sc = faulty(
        FAULTS["all at once"],
        **{"scenario.plant_model": "attitude", "scenario.wind": "0.5,0,0", "scenario.turbulence": "light"},
    )
    cols, modes = station_flight(sc, "adaptive")
    arrays = run_flight(FlightSpec(sc, "adaptive"))
    state = np.column_stack([cols[name] for name in STATE_COLUMNS])
    assert np.max(np.abs(np.hstack([arrays.q, arrays.dq]) - state)) <= 1e-9
    assert arrays.modes is not None and list(arrays.modes) == modes


def test_settings_reach_the_engine_and_faults_need_vehicle_limits() -> None:
    sc = faulty(FAULTS["short loss (hold)"])
    strict = LiveSettings(supervision=Supervision(safety=SafetyConfig(resume="confirm")))
    assert LiveSettings().supervision == Supervision()  # the engine's defaults are the station's
    arrays = run_flight(FlightSpec(sc, "adaptive", supervision=strict.supervision))
    assert arrays.modes is not None and arrays.modes[-1] == "hold"  # no operator to confirm: it holds
    frame = fly_supervised(sc, "adaptive", strict).recorder.frame()
    assert list(arrays.modes) == list(frame["mode"])
    with pytest.raises(ParameterError, match="limits=vehicle"):
        run_batch([FlightSpec(faulty(FAULTS["noise"], **{"scenario.limits": "paper"}), "adaptive")])


def test_an_engine_log_of_a_faulty_flight_has_the_stations_disturbance_and_mode_changes() -> None:
    # The record's t = 0 is a frame's arrival, off the plant's tick grid; the loss gives mode changes.
    sc = faulty({**FAULTS["latency"], **FAULTS["short loss (hold)"]})
    station = fly_supervised(sc, "adaptive", LiveSettings()).recorder.events
    engine = fly_engine(sc, "adaptive").events

    def kinds(events: list[dict[str, object]], kind: str) -> list[tuple[object, object]]:
        return [(e["t"], e["details"]) for e in events if e["kind"] == kind]

    assert kinds(station, "disturbance") == kinds(engine, "disturbance")
    assert [t for t, _ in kinds(engine, "disturbance")] == [pytest.approx(1.5, abs=1e-9)]
    changes = kinds(engine, "mode_change")
    assert [d for _, d in changes] == [{"from": "track", "to": "hold"}, {"from": "hold", "to": "track"}]
    assert changes == kinds(station, "mode_change")
