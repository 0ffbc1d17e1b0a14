"""``swingfree replay`` on live flights: zenoh (``mocap-sim`` + ``fly --mocap zenoh`` on loopback) and MAVLink
(``tests/mavlink_emulator.py``). Open loop, the law on the recorded measurements gives the recorded forces to
1e-9 N; closed loop, the flight is re-flown on the simulator on the plant identified from it.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from app.recording.logfile import read_log, read_metadata
from tests.cli_process import run_cli, run_cli_in_process

pytestmark = pytest.mark.network
ROOT = Path(__file__).resolve().parents[1]
LONG = 900  # s: an upper bound for a hang on a busy machine, not a speed requirement
#: A busy test machine can starve the loop for more than the 100 ms after which a real flight holds; the subject
#: here is the replay, so the failsafes wait longer (they still act, and their ticks are counted, not compared).
PATIENT = ["--set", "live.stale_hold_s=1.0", "--set", "live.stale_land_s=3.0"]
NEAR_START = ["--set", "scenario.x0=0.2", "--set", "scenario.y0=-0.7", "--set", "scenario.z0=-1.65"]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_loop(folder: Path, *extra: str, in_process: bool = False) -> dict[str, float]:
    """``replay --open-loop --json`` on ``folder``; ``in_process``: through ``app.cli.main`` in this process
    (for a second run of a command a test already ran through a real process)."""
    args = ("replay", str(folder), "--open-loop", "--json", *extra)
    if in_process:
        result = run_cli_in_process(*args, cwd=folder.parent)
    else:
        result = run_cli(*args, cwd=folder.parent, timeout=LONG)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def zenoh_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 5 s live flight over zenoh on loopback, mocap with 0.5 mm noise."""
    base = tmp_path_factory.mktemp("zenoh_replay")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    lib = ["--flights", str(base / "library")]
    with (base / "sim.log").open("wb") as log:
        sim = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "mocap-sim", "--listen", endpoint, "--vehicle", "rp",
             "--noise", "0.0005", "--seed", "3", "--duration", "60", *NEAR_START, *lib],
            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
        try:
            folder = base / "flight"
            fly = run_cli(
                "fly", "--mocap", "zenoh", "--zenoh-connect", endpoint, "--vehicle", "rp", "--duration", "5",
                "--out", str(folder), "--no-report", *PATIENT, *lib, cwd=base, timeout=LONG,
            )  # fmt: skip
        finally:
            sim.terminate()
            sim.wait(timeout=30)
    assert fly.returncode == 0, fly.stderr + (base / "sim.log").read_text()
    return folder


def fly_mavlink(base: Path) -> Path:
    """A 5 s case-1 flight through MAVLink against the autopilot emulator (attitude-lag plant), each in its
    own process as a vehicle and a ground station are."""
    port = free_port(socket.SOCK_DGRAM)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    base.mkdir(parents=True)
    with (base / "emulator.log").open("wb") as log:
        emu = subprocess.Popen(
            [sys.executable, str(ROOT / "tests" / "mavlink_emulator.py"), "--url", f"udpout:127.0.0.1:{port}",
             "--autopilot", "px4", "--case", "1", "--duration", "600"],
            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
        try:
            folder = base / "flight"
            fly = run_cli(
                "fly", "--mavlink", f"udpin:127.0.0.1:{port}", "--duration", "5", "--out", str(folder),
                "--no-report", "--set", "mavlink.arm=true", "--set", "mavlink.wait_s=60", *PATIENT, cwd=base,
                timeout=LONG,
            )  # fmt: skip
        finally:
            emu.terminate()
            emu.wait(timeout=30)
    assert fly.returncode == 0, fly.stderr + (base / "emulator.log").read_text()
    return folder


def tick_jitter(frame: pd.DataFrame) -> float:
    """The 99th percentile of a log's tick intervals over their median (1 for perfectly even ticks)."""
    dt = np.diff(frame["t"].to_numpy())
    return float(np.percentile(dt, 99) / np.median(dt))


@pytest.fixture(scope="module")
def mavlink_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A MAVLink flight in which the law flew at least 100 ticks, at steady ticks. On a starved machine the
    emulated flight can fall out of track within a tick or two (the station's failsafes then fly it), or tick
    so unevenly (a 99th-percentile interval of 3.4 times the median, 64 ms gaps at 100 Hz, seen once) that the
    lag in its motion is no longer a measurement; such a flight says nothing about the replay or the lag, so
    up to three are flown, and the steadiest that tracked is used."""
    base = tmp_path_factory.mktemp("mavlink_replay")
    seen: list[tuple[float, Path]] = []
    modes: list[dict[str, int]] = []
    for attempt in range(3):
        folder = fly_mavlink(base / f"attempt{attempt}")
        frame = read_log(folder).frame
        counts = frame["mode"].value_counts().to_dict()
        modes.append(counts)
        if counts.get("track", 0) >= 100:
            jitter = tick_jitter(frame)
            if jitter <= 2.0:
                return folder
            seen.append((jitter, folder))
    if seen:
        return min(seen)[1]
    pytest.fail(f"no MAVLink flight tracked for 100 ticks in three attempts (modes per flight: {modes})")


def test_open_loop_on_a_zenoh_flight_gives_the_recorded_forces(zenoh_flight: Path) -> None:
    assert read_metadata(zenoh_flight)["source"] == "zenoh"
    got = open_loop(zenoh_flight)
    assert got["ticks"] > 100
    assert got["max_force_diff_N"] <= 1e-9
    assert open_loop(zenoh_flight, "--set", "gains.k_dgx=2.0", in_process=True)["max_force_diff_N"] > 1e-4


def test_open_loop_on_a_mavlink_flight_gives_the_recorded_forces(mavlink_flight: Path) -> None:
    assert read_metadata(mavlink_flight)["source"] == "mavlink"
    got = open_loop(mavlink_flight)
    assert got["ticks"] > 100
    assert got["max_force_diff_N"] <= 1e-9
    assert open_loop(mavlink_flight, "--set", "gains.k_pz=20", in_process=True)["max_force_diff_N"] > 1e-4


def test_live_flight_is_re_flown_on_the_identified_plant(zenoh_flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "refly"
    result = run_cli("replay", str(zenoh_flight), "--out", str(out), cwd=tmp_path, timeout=LONG)
    assert result.returncode == 0, result.stderr
    meta = read_metadata(out)
    assert meta["source"] == "sim" and meta["replay_of"] == zenoh_flight.name
    assert meta["replay"]["plant"]["source"] == "identified"
    recorded, reflown = read_log(zenoh_flight), read_log(out)
    first = recorded.frame[recorded.frame["mode"].isin(("track", "degraded"))].iloc[0]
    assert reflown.frame["x"].iloc[0] == pytest.approx(first["x"], abs=1e-12)  # from the recorded state
    assert reflown.frame["t"].iloc[-1] == pytest.approx(recorded.frame["t"].iloc[-1] - first["t"], abs=0.05)
    # mocap-sim flies the same model, but behind a link and, on a busy machine, through holds the re-flight
    # does not have: the difference is a measured number, here a sanity bound.
    diff = json.loads(
        run_cli_in_process(  # replay's real process: the first one above
            "replay", str(zenoh_flight), "--json", "--out", str(tmp_path / "j"), cwd=tmp_path
        ).stdout
    )
    assert 0.0 < diff["difference"]["rms_position_norm_m"] < 0.5
    assert "Model error" in (out / "report.html").read_text()


#: The attitude time constant (s) of ``tests/mavlink_emulator.py``'s vehicle (its ``--tau`` default).
EMULATOR_TAU = 0.05


def test_identify_fits_the_attitude_lag_of_a_mavlink_vehicle_and_replay_flies_behind_it(
    mavlink_flight: Path, tmp_path: Path
) -> None:
    # A live log has no attitude columns, yet its vehicle turned every force into an attitude: the lag shows
    # in the motion, and is fitted with the plant.
    result = run_cli("identify", str(mavlink_flight), "--json", "--out", str(tmp_path), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    tau = json.loads(result.stdout)["attitude_tau"]
    assert tau["identifiable"] is True, tau
    # The link's delay adds to the lag, and on a busy machine its jitter; 8 s flights gave 0.0487 s.
    assert tau["value"] == pytest.approx(EMULATOR_TAU, rel=0.2), tau
    out = tmp_path / "refly"
    replayed = run_cli_in_process("replay", str(mavlink_flight), "--out", str(out), cwd=tmp_path)  # 2nd run
    assert replayed.returncode == 0, replayed.stderr
    meta = read_metadata(out)
    assert meta["plant_model"] == "attitude" and meta["attitude_tau"] == pytest.approx(tau["value"])
    assert meta["replay"]["plant"]["identified"]["attitude_tau"] == pytest.approx(tau["value"])
