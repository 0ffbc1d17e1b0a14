"""``swingfree identify``: the plant parameters of simulated flights are recovered from noisy mocap.

Flights are flown with ``swingfree fly`` on a plant whose parameters are set with ``--set plant.*``; a copy
of the log gets 0.5 mm of Gaussian mocap noise on the quadrotor position (and the matching 0.5 mm / l rad
on the swing angles, as a payload marker 0.5 mm off would give). ``identify`` must put every true value
inside its 95 % interval, and must say "not identifiable" for what a flight without swing cannot show.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from app.config import overrides_from
from core.identify import AXIS_NAMES, FIT_NAMES, FlightSegment, _kinematics, _residuals, uniform_segment
from core.model import accelerations
from core.params import PlantParams
from core.scenarios import apply_overrides, case
from tests.cli_process import run_cli

TRUTH = {"m_p": 0.12, "l": 0.9, "c_x": 0.35, "c_y": 0.25, "c_z": 0.4, "c_gx": 0.012, "c_gy": 0.008}
#: The attitude lag (s) of the attitude-lag flights: not the 0.05 s the fit starts from.
TRUE_TAU = 0.12
ATTITUDE = ("--set", "scenario.plant_model=attitude", "--set", f"scenario.attitude_tau={TRUE_TAU}")
NOISE_M = 5e-4


def fly(tmp: Path, name: str, *args: str) -> Path:
    folder = tmp / name
    result = run_cli("fly", "--out", str(folder), "--no-report", *args, cwd=tmp)
    assert result.returncode == 0, result.stderr
    return folder


def noisy_copy(folder: Path, out: Path, seed: int) -> Path:
    """``folder``'s log with mocap noise on x, y, z (m) and the swing angles (rad); metadata kept."""
    table = pq.read_table(folder / "flight.parquet")
    frame = table.to_pandas()
    rng = np.random.default_rng(seed)
    for col in ("x", "y", "z"):
        frame[col] = frame[col] + rng.normal(0.0, NOISE_M, len(frame))
    for col in ("gamma_x", "gamma_y"):
        frame[col] = frame[col] + rng.normal(0.0, NOISE_M / TRUTH["l"], len(frame))
    noisy = pa.Table.from_pandas(frame, schema=table.schema, preserve_index=False)
    out.mkdir(parents=True)
    pq.write_table(noisy, out / "flight.parquet")
    return out


@pytest.fixture(scope="module")
def swing_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Case 3 (initial swing 22.1, 13.5 deg) on the TRUTH plant, with mocap noise."""
    tmp = tmp_path_factory.mktemp("identify")
    sets = [a for name, v in TRUTH.items() for a in ("--set", f"plant.{name}={v}")]
    clean = fly(tmp, "case3", "--case", "3", *sets)
    return noisy_copy(clean, tmp / "case3_noisy", seed=7)


def test_the_regression_is_eq_1_of_the_model() -> None:
    """A trajectory of the model's own accelerations (quadratic in time) leaves no residual."""
    p = PlantParams(**TRUTH)
    rng = np.random.default_rng(3)
    q0 = np.array([0.1, -0.2, -1.5, 0.3, -0.2])
    dq0 = rng.normal(size=5) * 0.5
    f = np.array([0.4, -0.3, 11.5])
    ddq = np.array(accelerations(q0, dq0, f, p))
    # q(t) = q0 + dq0 t + ddq t^2 / 2 has exactly ddq at t = 0: check the residual there.
    t = np.linspace(-0.5, 0.5, 1001)  # 1 kHz, as the logs
    q = q0 + np.outer(t, dq0) + 0.5 * np.outer(t * t, ddq)
    seg = FlightSegment(t=t, q=q, force=np.tile(f, (len(t), 1)))
    k = _kinematics(seg, 401, p.g)
    mid = len(k.dr) // 2
    theta = np.array([TRUTH[n] for n in FIT_NAMES])
    res = _residuals(theta, k, p.m_q)[mid]
    assert np.abs(res).max() < 1e-6  # N and N m: the filter's rounding, nothing of the model


def test_uneven_live_samples_go_onto_a_uniform_grid_with_the_force_held() -> None:
    t = np.array([0.0, 0.01, 0.021, 0.03, 0.04])
    q = np.column_stack([t, 2 * t, 3 * t, 0 * t, 0 * t])
    f = np.array([[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0], [4.0, 0, 0], [5.0, 0, 0]])
    seg = uniform_segment(t, q, f)
    assert np.allclose(np.diff(seg.t), 0.01)
    assert np.allclose(seg.q[:, 1], 2 * seg.t)
    assert list(seg.force[:, 0]) == [1.0, 2.0, 2.0, 4.0, 5.0]  # 0.02 falls before the sample at 0.021


def test_noisy_swinging_flight_recovers_every_parameter_within_its_interval(
    swing_flight: Path, tmp_path: Path
) -> None:
    result = run_cli("identify", str(swing_flight), "--json", "--out", str(tmp_path), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    fit = json.loads(result.stdout)
    assert list(fit) == list(FIT_NAMES)
    for name, truth in TRUTH.items():
        est = fit[name]
        assert est["identifiable"] is True, name
        lo, hi = est["ci"]
        assert lo <= truth <= hi, f"{name}: {truth} outside [{lo}, {hi}]"
        assert lo < est["value"] < hi
        assert hi - lo < 0.5 * truth, f"{name}: interval [{lo}, {hi}] too wide to be a measurement"
    config = tomllib.loads((tmp_path / "plant.toml").read_text())
    assert set(config) == {"plant"}
    assert config["plant"] == pytest.approx({n: fit[n]["value"] for n in FIT_NAMES})
    sc = apply_overrides(case(1), overrides_from(config, []))  # what --config does with it
    assert sc.plant.l == pytest.approx(fit["l"]["value"])


def test_text_output_has_intervals_and_the_residual_per_axis(swing_flight: Path, tmp_path: Path) -> None:
    result = run_cli("identify", str(swing_flight), "--out", str(tmp_path / "p"), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    for name in FIT_NAMES:
        row = next(line for line in lines if line.startswith(f"{name} "))
        assert "[" in row and "]" in row and "not identifiable" not in row
    # The point plant applies the force at once: no lag to fit, and no number printed for it.
    lag_row = next(line for line in lines if line.startswith("attitude lag"))
    assert "not fitted" in lag_row and not any(ch.isdigit() for ch in lag_row)
    assert "attitude_tau" not in result.stdout
    for axis, unit in zip(AXIS_NAMES, ("N", "N", "N", "N m", "N m"), strict=True):
        row = next(line for line in lines if line.strip().startswith(axis + " "))
        value, got_unit = row.split()[1], " ".join(row.split()[2:])
        assert float(value) > 0 and got_unit == unit
    assert (tmp_path / "p" / "plant.toml").exists()


def test_hover_without_swing_says_cable_length_and_swing_drag_are_not_identifiable(tmp_path: Path) -> None:
    still = fly(
        tmp_path,
        "still",
        "--duration",
        "8",
        *("--set", "scenario.x0=0.5", "--set", "scenario.y0=-1.0", "--set", "scenario.z0=-1.7"),
    )
    result = run_cli("identify", str(still), "--json", "--out", str(tmp_path), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    fit = json.loads(result.stdout)
    for name in ("l", "c_gx", "c_gy", "c_x", "c_y"):
        assert fit[name] == {"value": None, "ci": None, "identifiable": False}, name
    assert fit["m_p"]["identifiable"] is True  # hovering weighs the payload
    lo, hi = fit["m_p"]["ci"]
    assert lo <= PlantParams().m_p <= hi
    plant = tomllib.loads((tmp_path / "plant.toml").read_text())["plant"]
    assert "l" not in plant and "c_gx" not in plant and "c_gy" not in plant
    text = run_cli("identify", str(still), "--out", str(tmp_path), cwd=tmp_path).stdout
    for name in ("l", "c_gx", "c_gy"):
        row = next(line for line in text.splitlines() if line.startswith(f"{name} "))
        assert "not identifiable" in row
        assert not any(ch.isdigit() for ch in row.split("(")[0])  # never a number for it


def test_short_flight_and_bad_input_are_one_line_errors(tmp_path: Path) -> None:
    short = fly(tmp_path, "short", "--duration", "0.5")
    result = run_cli("identify", str(short), cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "too short" in result.stderr
    (tmp_path / "junk.parquet").write_text("not parquet")
    result = run_cli("identify", str(tmp_path / "junk.parquet"), cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.count("\n") == 1


@pytest.fixture(scope="module")
def lag_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Case 3 (15 s) on the TRUTH plant behind an attitude lag of ``TRUE_TAU`` s, with mocap noise."""
    tmp = tmp_path_factory.mktemp("identify_lag")
    sets = [a for name, v in TRUTH.items() for a in ("--set", f"plant.{name}={v}")]
    # 15 s of case 3's 30: the swing has excited the lag long before (and the fit takes half the time).
    clean = fly(tmp, "case3_lag", "--case", "3", *sets, *ATTITUDE, "--duration", "15")
    return noisy_copy(clean, tmp / "case3_lag_noisy", seed=11)


def test_noisy_attitude_lag_flight_recovers_the_lag_within_its_interval(
    lag_flight: Path, tmp_path: Path
) -> None:
    result = run_cli("identify", str(lag_flight), "--json", "--out", str(tmp_path), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    fit = json.loads(result.stdout)
    assert list(fit) == [*FIT_NAMES, "attitude_tau"]
    tau = fit["attitude_tau"]
    assert tau["identifiable"] is True
    lo, hi = tau["ci"]
    assert lo <= TRUE_TAU <= hi, f"tau: {TRUE_TAU} outside [{lo}, {hi}]"
    assert hi - lo < 0.25 * TRUE_TAU, f"tau interval [{lo}, {hi}] too wide to be a measurement"
    for name in ("m_p", "l", "c_gx", "c_gy"):  # fitted jointly with the lag, still within their intervals
        lo, hi = fit[name]["ci"]
        assert lo <= TRUTH[name] <= hi, f"{name}: {TRUTH[name]} outside [{lo}, {hi}]"
    config = tomllib.loads((tmp_path / "plant.toml").read_text())
    assert config["scenario"] == {"plant_model": "attitude", "attitude_tau": pytest.approx(tau["value"])}
    sc = apply_overrides(case(1), overrides_from(config, []))  # what --config does with it
    assert sc.plant_model == "attitude" and sc.attitude_tau == pytest.approx(tau["value"])


def test_still_attitude_lag_flight_says_the_lag_is_not_identifiable(tmp_path: Path) -> None:
    still = fly(
        tmp_path,
        "still_lag",
        "--duration",
        "8",
        *ATTITUDE,
        *("--set", "scenario.x0=0.5", "--set", "scenario.y0=-1.0", "--set", "scenario.z0=-1.7"),
    )
    result = run_cli("identify", str(still), "--out", str(tmp_path), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    row = next(line for line in result.stdout.splitlines() if line.startswith("attitude_tau "))
    assert "not identifiable" in row
    assert not any(ch.isdigit() for ch in row.split("(")[0])  # never a number for it
    config = tomllib.loads((tmp_path / "plant.toml").read_text())
    assert "scenario" not in config
