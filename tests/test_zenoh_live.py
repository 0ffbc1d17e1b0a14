"""Live mode over real zenoh sessions on 127.0.0.1 (multicast scouting off, explicit tcp endpoints).

In-process: the two ends of the link exchange every key. End to end, in separate processes: ``mocap-sim``
and ``fly --mocap zenoh`` converge to the target; and a flight under fault injection (garbage, NaN, wrong
schema, duplicated and out-of-order seq, jumps, bad gains, payload marker lost, mocap that stops, operator
kill) that must keep commanding at 20 Hz or more, hold within 150 ms, land within 1.2 s and never crash.
Both end-to-end flights run at the same time to keep the suite short.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from cli_process import CLI_AS_IN_A_TERMINAL

from app.recording.logfile import read_log
from transports.codec import DecodeError, decode_cmd, decode_json_object, decode_mocap, encode_operator
from transports.zenoh_link import GroundLink, Keys, VehicleLink, check_vehicle_name, get_gains, open_session

pytestmark = pytest.mark.network

ROOT = Path(__file__).resolve().parents[1]
SWINGFREE = CLI_AS_IN_A_TERMINAL  # some tests stop a child with Ctrl-C
NEAR_START = ["--set", "scenario.x0=0.2", "--set", "scenario.y0=-0.7", "--set", "scenario.z0=-1.65"]
SWAPPED_GAMMA_Z = ["--set", "gains.mu_mp=10", "--set", "gains.mu_z=1.2"]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def wait_for(predicate: Any, timeout: float, step: float = 0.01) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


def spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("SWINGFREE_DEBUG", None)
    fh = log.open("wb")
    return subprocess.Popen([*SWINGFREE, *args], cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, env=env)


# ------------------------------------------------------------------------------------- in process


def test_two_sessions_on_loopback_exchange_every_key() -> None:
    port = free_port()
    got: dict[str, list[bytes]] = {"mocap": [], "gains_set": [], "operator": [], "cmd": []}
    ground_session = open_session(listen=[endpoint(port)])
    vehicle_session = open_session(connect=[endpoint(port)])
    try:
        ground = GroundLink(
            ground_session,
            "testquad",
            on_mocap=lambda t, b: got["mocap"].append(b),
            on_gains_set=lambda t, b: got["gains_set"].append(b),
            on_operator=lambda t, b: got["operator"].append(b),
            gains_reply=lambda: b'{"k_px": 4.9}',
        )
        vehicle = VehicleLink(vehicle_session, "testquad", on_cmd=lambda t, b: got["cmd"].append(b))
        keys = Keys("testquad")
        assert wait_for(lambda: (vehicle.publish_mocap(b'{"m": 1}'), got["mocap"])[1], 5.0, 0.05)
        assert wait_for(lambda: (ground.publish_cmd(b'{"c": 1}'), got["cmd"])[1], 5.0, 0.05)
        vehicle_session.put(keys.gains_set, b'{"k_px": 5}')
        vehicle_session.put(keys.operator, encode_operator("kill"))
        assert wait_for(lambda: got["gains_set"] and got["operator"], 5.0)
        assert got["mocap"][0] == b'{"m": 1}' and got["cmd"][0] == b'{"c": 1}'
        assert got["gains_set"] == [b'{"k_px": 5}'] and got["operator"] == [b'{"action": "kill"}']
        assert get_gains(vehicle_session, "testquad") == b'{"k_px": 4.9}'
        ground.close()
        vehicle.close()
    finally:
        vehicle_session.close()
        ground_session.close()


def test_bad_endpoints_and_vehicle_names_are_one_line_errors() -> None:
    from core.params import ParameterError

    with pytest.raises(ParameterError):
        open_session(connect=["127.0.0.1:7447"])
    for name in ("quad/1", "", "q*", "a b"):
        with pytest.raises(ParameterError):
            check_vehicle_name(name)


def test_fly_without_mocap_fails_in_one_line(tmp_path: Path) -> None:
    cfg = tmp_path / "live.toml"
    cfg.write_text("[live]\nwait_for_mocap_s = 1.0\n")
    out = tmp_path / "flight"
    proc = subprocess.run(
        [*SWINGFREE, "fly", "--mocap", "zenoh", "--config", str(cfg), "--out", str(out), "--no-report",
         "--zenoh-listen", endpoint(free_port()), "--flights", str(tmp_path / "lib")],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("swingfree fly: error: no valid mocap arrived")
    assert not (out / "flight.parquet").exists()


def test_bad_live_settings_and_sim_options_are_one_line_errors(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[live]\nstale_hold_ms = 100\n")
    proc = subprocess.run(
        [*SWINGFREE, "fly", "--mocap", "zenoh", "--config", str(cfg), "--flights", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "unknown key 'stale_hold_ms' in [live]" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    proc = subprocess.run(
        [*SWINGFREE, "mocap-sim", "--dropout", "1.5", "--flights", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "--dropout must be a probability" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------- end to end


@dataclass
class Stream:
    """Messages one test session saw, with their arrival time on this process's monotonic clock (s)."""

    cmd: list[tuple[float, bytes]] = field(default_factory=list)
    state: list[tuple[float, bytes]] = field(default_factory=list)
    mocap: list[tuple[float, bytes]] = field(default_factory=list)


@dataclass
class FaultRun:
    fly: subprocess.Popen[bytes]
    sim: subprocess.Popen[bytes]
    folder: Path
    fly_log: Path
    stream: Stream
    injected: dict[str, int] = field(default_factory=dict)
    gains_after_set: dict[str, Any] | None = None
    inject_window: tuple[float, float] = (math.nan, math.nan)
    notes: list[str] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)


@dataclass
class Runs:
    conv_fly: subprocess.Popen[bytes]
    conv_sim: subprocess.Popen[bytes]
    conv_folder: Path
    conv_log: Path
    faults: FaultRun


def _latest_sim_mocap(stream: Stream, injected: set[bytes]) -> dict[str, Any] | None:
    for _, raw in reversed(stream.mocap[-50:]):
        if raw in injected:
            continue
        try:
            decode_mocap(raw)
        except DecodeError:
            continue
        return json.loads(raw)
    return None


def _direct_faults(run: FaultRun, session: Any, vehicle: str) -> None:
    """Wait for tracking, then inject every kind of bad message and bad gains; kill after the land."""
    keys = Keys(vehicle)
    stream = run.stream
    injected: set[bytes] = set()

    def put(kind: str, payload: bytes, key: str = keys.mocap) -> None:
        injected.add(payload)
        session.put(key, payload)
        run.injected[kind] = run.injected.get(kind, 0) + 1

    def modes() -> list[str]:
        return [json.loads(b)["mode"] for _, b in stream.cmd[-5:]]

    try:
        if not wait_for(lambda: modes().count("track") >= 5, 20.0):
            run.notes.append("never saw track")
            return
        time.sleep(0.3)
        run.inject_window = (time.monotonic(), math.inf)
        for _ in range(3):
            m = _latest_sim_mocap(stream, injected)
            assert m is not None
            seq, t = m["seq"], m["t"]
            put("json", b"\x00\xffgarbage\x13 not json")
            nan = json.dumps(
                {**m, "seq": seq + 1, "t": t + 1e-4, "quad": {"p": [math.nan, 0.0, 0.0], "valid": True}}
            )
            put("non_finite", nan.encode())
            put("shape", json.dumps({"hello": "world"}).encode())
            put("shape", json.dumps({**m, "seq": str(seq + 1)}).encode())
            put("frame", json.dumps({**m, "seq": seq + 1, "frame": "enu"}).encode())
            dup = json.dumps(m).encode()
            put("seq", dup)  # the same seq again (a duplicate)
            put("seq", json.dumps({**m, "seq": seq - 20, "t": t - 0.1}).encode())  # out of order
            p = m["quad"]["p"]
            # 24 periods (0.1 s) ahead, so that it reaches the gate before the real sample of that seq does,
            # and 30 m away: beyond the 0.5 m per period that the gate allows over 24 periods. When this
            # process's view of the stream runs late the real sample may still overtake it: then the jump is
            # dropped as out of order ("seq") instead, which the count below allows.
            jump = {
                **m,
                "seq": seq + 24,
                "t": t + 24 / 240,
                "quad": {"p": [p[0] + 30.0, p[1], p[2]], "valid": True},
            }
            put("jump", json.dumps(jump).encode())
            time.sleep(0.05)
        run.inject_window = (run.inject_window[0], time.monotonic())
        put("gains_ok", b'{"k_px": 5.0}', keys.gains_set)
        put("gains_bad", b'{"k_px": -1.0}', keys.gains_set)
        put("gains_bad", b'{"bogus": 1.0}', keys.gains_set)
        put("gains_bad", b"not json", keys.gains_set)
        put("gains_bad", b'{"k_py": NaN}', keys.gains_set)
        # The gain guard predicts a change before it applies (docs/interfaces.md): wait for its verdict.
        end = time.monotonic() + 10.0
        while True:
            raw = get_gains(session, vehicle)
            run.gains_after_set = json.loads(raw) if raw is not None else None
            if (run.gains_after_set or {}).get("k_px") == 5.0 or time.monotonic() > end:
                break
            time.sleep(0.05)
        # Payload loss (3-4 s) and the mocap stop (5.5 s) come from mocap-sim; kill once landing.
        if not wait_for(lambda: "land" in modes(), 15.0):
            run.notes.append("never saw land")
            return
        time.sleep(0.3)
        put("operator", encode_operator("kill"), keys.operator)
    except Exception as exc:  # reported by the test
        run.notes.append(f"director failed: {type(exc).__name__}: {exc}")
    finally:
        run.done.set()


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Runs]:
    base = tmp_path_factory.mktemp("live")
    lib = ["--flights", str(base / "library")]
    # 1. Convergence: the y_up frame end to end, mocap noise, the swapped Gamma_z preset.
    pa = free_port()
    conv_sim = spawn(
        ["mocap-sim", "--listen", endpoint(pa), "--vehicle", "conv", "--frame", "y_up", "--noise", "0.0005",
         "--seed", "1", "--duration", "25", *NEAR_START, *lib],
        base / "conv_sim.log",
    )  # fmt: skip
    conv_folder = base / "conv"
    conv_fly = spawn(
        ["fly", "--mocap", "zenoh", "--zenoh-connect", endpoint(pa), "--vehicle", "conv", "--duration", "8",
         "--out", str(conv_folder), "--no-report", *SWAPPED_GAMMA_Z, *lib],
        base / "conv_fly.log",
    )  # fmt: skip
    # 2. Faults: the ned frame; payload marker lost 3-4 s; mocap stops at 5.5 s; a cable 10 % longer than
    #    the configured l.
    # This process listens first and both fault processes connect to it, so it sees their streams from
    # their first message (connecting to them afterwards missed the first seconds on a slow start).
    pb, pd = free_port(), free_port()
    stream = Stream()
    session = open_session(listen=[endpoint(pd)])
    keys = Keys("faulty")
    subs = [
        session.declare_subscriber(
            keys.cmd, lambda s: stream.cmd.append((time.monotonic(), s.payload.to_bytes()))
        ),
        session.declare_subscriber(
            keys.state, lambda s: stream.state.append((time.monotonic(), s.payload.to_bytes()))
        ),
        session.declare_subscriber(
            keys.mocap, lambda s: stream.mocap.append((time.monotonic(), s.payload.to_bytes()))
        ),
    ]
    fault_sim = spawn(
        ["mocap-sim", "--listen", endpoint(pb), "--zenoh-connect", endpoint(pd), "--vehicle", "faulty",
         "--frame", "ned", "--payload-loss-window", "3:4", "--stop-after", "5.5", "--duration", "25",
         *NEAR_START, *lib, "--set", "plant.l=1.2"],
        base / "fault_sim.log",
    )  # fmt: skip
    fault_folder = base / "faults"
    fault_fly = spawn(
        ["fly", "--mocap", "zenoh", "--zenoh-connect", endpoint(pb), "--zenoh-connect", endpoint(pd),
         "--vehicle", "faulty", "--duration", "7.5", "--out", str(fault_folder), "--no-report", *lib],
        base / "fault_fly.log",
    )  # fmt: skip
    fault = FaultRun(fault_fly, fault_sim, fault_folder, base / "fault_fly.log", stream)
    director = threading.Thread(target=_direct_faults, args=(fault, session, "faulty"), daemon=True)
    director.start()
    r = Runs(conv_fly, conv_sim, conv_folder, base / "conv_fly.log", fault)
    try:
        yield r
    finally:
        for p in (conv_fly, fault_fly, conv_sim, fault_sim):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
        director.join(5)
        for sub in subs:
            sub.undeclare()
        session.close()


def _finish(fly: subprocess.Popen[bytes], sim: subprocess.Popen[bytes], log: Path) -> str:
    try:
        rc = fly.wait(60)
    finally:
        sim.terminate()
    text = log.read_text(errors="replace")
    assert rc == 0, text
    assert "Traceback" not in text
    return text


def test_mocap_sim_and_fly_converge_to_the_target(runs: Runs) -> None:
    text = _finish(runs.conv_fly, runs.conv_sim, runs.conv_log)
    metrics = json.loads((runs.conv_folder / "metrics.json").read_text())
    for axis in ("x", "y", "z", "gamma_x", "gamma_y"):
        assert metrics["axes"][axis]["T_a"] is not None, (axis, metrics["axes"][axis], text)
    log = read_log(runs.conv_folder)
    df, meta = log.measured, log.metadata  # the flight up to its end; then the station's own landing
    assert meta["source"] == "zenoh"
    assert meta["metrics_until"] == pytest.approx(8.0, abs=0.1)
    landing = log.frame[log.frame["t"] > meta["metrics_until"]]
    assert len(landing) > 0 and set(landing["mode"]) == {"land"}  # [live] on_end = land: commands go on
    assert landing["z"].iloc[-1] < df["z"].iloc[-1] - 0.1  # down towards live.ground_z (-2 m)
    assert any(
        e["kind"] == "operator" and e["details"]["source"].startswith("station") for e in meta["events"]
    )
    tail = df[df["t"] >= df["t"].iloc[-1] - 1.0]
    target = (0.5, -1.0, -1.7)
    for col, goal, band in zip(("x", "y", "z"), target, (0.08, 0.10, 0.03), strict=True):
        assert abs(tail[col].mean() - goal) < band
    # Tracking throughout. Four paced processes share two cores here: should the scheduler hold the mocap
    # back past stale_hold_s, the only departure allowed is the failsafe's own, a brief hold it records
    # (0.16 s seen in CI; the start-up stall this test once caught held 0.7 s, 9 % of the flight).
    off = df[df["mode"] != "track"]
    holds = [e for e in meta["events"] if e["kind"] == "failsafe" and e["details"]["to"] == "hold"]
    assert set(off["mode"]) <= {"hold"} and len(off) <= 0.05 * len(df), off["mode"].value_counts()
    assert all("mocap stale" in e["details"]["reason"] for e in holds), holds
    assert (len(off) == 0) == (len(holds) == 0)
    c = meta["live"]["counters"]
    assert c["mocap_rejected"] == 0 and c["cmd_sent"] >= c["mocap_accepted"] > 0.9 * 240 * 8
    # The start state is the measured one (mocap-sim started at NEAR_START, published in y_up).
    assert meta["q0"][:3] == pytest.approx([0.2, -0.7, -1.65], abs=0.005)


def test_faults_are_dropped_counted_and_failsafes_act_in_time(runs: Runs) -> None:
    run = runs.faults
    text = _finish(run.fly, run.sim, run.fly_log)
    assert run.done.wait(10) and not run.notes, run.notes
    stream = run.stream
    cmds = [(t, decode_cmd(raw)) for t, raw in stream.cmd]  # every cmd decodes: finite, thrust in [0, 1]
    assert len(cmds) > 500

    # Every injected bad message was dropped and counted by reason; the bad gains were refused.
    last_state = decode_json_object(stream.state[-1][1], "state")
    counters = last_state["counters"]
    rejected = counters["rejected"]
    for reason in ("json", "non_finite", "shape", "frame", "seq"):
        assert rejected.get(reason, 0) >= run.injected[reason], f"{reason}: {counters} {run.injected}"
    # Every jump was dropped: as a jump, or as out of order when the real sample of its seq overtook it.
    jumps = rejected.get("jump", 0) + rejected.get("seq", 0) - run.injected["seq"]
    assert rejected.get("jump", 0) >= 1 and jumps >= run.injected["jump"], f"{counters} {run.injected}"
    assert counters["gains_rejected"] >= 4 and counters["gains_changes"] >= 1
    assert run.gains_after_set is not None and run.gains_after_set["k_px"] == 5.0
    assert run.gains_after_set["k_py"] == 4.9

    # The injection window did not disturb tracking or the cmd stream.
    t0, t1 = run.inject_window
    # Gaps on the station's own clock (cmd.t): this process's receipt times also carry its own scheduling.
    # Five paced processes share two cores here, so one interval may stretch (64 ms seen in CI); a loop
    # that the bad messages wedged would go stale_hold_s (0.1 s) without a command.
    window = [c.t for t, c in cmds if t0 - 0.05 < t < t1 + 0.2]
    assert {c.mode for t, c in cmds if t0 - 0.05 < t < t1 + 0.2} == {"track"}
    assert max(b - a for a, b in itertools.pairwise(window)) < 0.1

    # Payload marker lost for 1 s: degraded, then track again.
    degraded = [t for t, c in cmds if c.mode == "degraded"]
    assert degraded and 0.8 < degraded[-1] - degraded[0] < 1.3
    after = [c.mode for t, c in cmds if degraded[-1] < t < degraded[-1] + 0.5]
    assert "track" in after

    # Mocap stops: hold within 150 ms, land within 1.2 s, commands at 20 Hz or more throughout.
    sim_mocap = [t for t, raw in stream.mocap if _is_sim_sample(raw)]
    t_last = sim_mocap[-1]
    t_hold = next(t for t, c in cmds if c.mode == "hold" and t > t_last)
    t_land = next(t for t, c in cmds if c.mode == "land")
    print(f"mocap stopped: hold after {t_hold - t_last:.3f} s, land after {t_land - t_last:.3f} s")
    assert 0.09 < t_hold - t_last <= 0.15, t_hold - t_last
    assert 0.99 < t_land - t_last <= 1.2, t_land - t_last
    # The rate is judged on the station's own clock (cmd.t), free of this process's scheduling; a loaded
    # machine may still stretch one interval, so the bound on the longest gap only catches a dead watchdog.
    stale = [c.t for t, c in cmds if t_last < t <= t_land + 0.3]
    print(f"cmd rate while stale: {len(stale) / (stale[-1] - stale[0]):.1f} Hz")
    assert len(stale) / (stale[-1] - stale[0]) >= 20.0
    assert max(b - a for a, b in itertools.pairwise(stale)) < 0.15
    # With the mocap gone both are open loop: level, hover (hold) or less (land) thrust. (A hold earlier in
    # the flight, e.g. a sample late on a loaded machine, flies closed loop about the position it knew.)
    for t, c in cmds:
        if t > t_last and c.mode in ("hold", "land"):
            assert c.q == (1.0, 0.0, 0.0, 0.0)
        if t > t_last and c.mode == "land":
            assert 0.0 < c.thrust < 0.5 and c.mocap_seq is None

    # Operator kill: zero thrust, latched.
    killed = [c for _, c in cmds if c.mode == "kill"]
    assert killed and all(c.thrust == 0.0 and c.force == (0.0, 0.0, 0.0) for c in killed)
    t_kill = next(t for t, c in cmds if c.mode == "kill")
    assert {c.mode for t, c in cmds if t >= t_kill} == {"kill"}

    # Everything is in the flight record: every transition and the drops.
    log = read_log(run.folder)
    events = log.metadata["events"]
    transitions = [(e["details"]["from"], e["details"]["to"]) for e in events if e["kind"] == "failsafe"]
    for tr in [("idle", "track"), ("track", "degraded"), ("degraded", "track"), ("track", "hold"),
               ("hold", "land"), ("land", "kill")]:  # fmt: skip
        assert tr in transitions, (tr, transitions)
    assert {e["details"]["reason"] for e in events if e["kind"] == "mocap_rejected"} >= {
        "json",
        "seq",
        "jump",
    }
    assert set(log.frame["mode"]) >= {"track", "degraded", "hold", "land", "kill"}
    assert any(e["kind"] == "cable_length" and not e["details"]["ok"] for e in events)
    for line in (
        "mode track -> hold",
        "mode hold -> land",
        "mocap dropped (json)",
        "gains/set rejected",
        "differs from the configured l = 1.085 m by more than 5 %",
    ):
        assert line in text


def _is_sim_sample(raw: bytes) -> bool:
    try:
        s = decode_mocap(raw)
    except DecodeError:
        return False
    return s.quad_valid and abs(s.quad_p[0]) < 2.0 and s.seq >= 0


def test_live_loop_in_process_flights_gains_and_operator() -> None:
    """The driver without zenoh: flights begun and ended from another thread, gains, kill, confirm."""
    from app.recording.recorder import FlightRecorder
    from app.station.mailbox import Mailbox
    from app.station.settings import LiveSettings
    from app.station.station import Station
    from core.estimation import MocapSample
    from core.scenarios import case
    from transports.codec import encode_mocap

    sent: list[bytes] = []
    states: list[bytes] = []
    ticks = []
    mailbox = Mailbox()
    loop = Station(
        case(1),
        "adaptive",
        LiveSettings(),
        mailbox=mailbox,
        publish_cmd=sent.append,
        publish_state=states.append,
        on_tick=ticks.append,
    )
    stop = threading.Event()
    runner = threading.Thread(target=loop.run, args=(stop,), daemon=True)
    runner.start()
    seq = 0

    def feed(seconds: float) -> None:
        nonlocal seq
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            p = (0.5, -1.0, -1.7)
            sample = MocapSample(time.monotonic(), seq, p, True, (0.5, -1.0, -2.785), True)
            mailbox.put_mocap(time.monotonic(), encode_mocap(sample))
            seq += 1
            time.sleep(0.004)

    try:
        end = time.monotonic() + 120.0  # the first tick may compile the numba kernels: wait, never race
        while not sent and time.monotonic() < end:
            time.sleep(0.01)
        assert {decode_cmd(b).mode for b in sent} == {"idle"}  # commands before any mocap
        feed(0.2)
        assert loop.recorder is None and loop.latest is not None and loop.latest.output.mode == "track"
        loop.begin_flight(lambda first: FlightRecorder(with_truth=False))
        loop.set_gains({"k_px": 6.0})
        loop.set_gains({"k_px": 1e9})  # out of range: refused like a slider would refuse it
        loop.set_target((0.5, -1.0, -1.6))
        feed(0.2)
        end = time.monotonic() + 20.0  # the gain guard predicts the change off the loop's thread: its verdict
        while loop.loop_state.gains.k_px != 6.0 and time.monotonic() < end:
            feed(0.05)
        loop.kill()
        feed(0.1)
        assert loop.latest is not None and loop.latest.output.mode == "kill"
        loop.confirm()
        feed(0.3)
        recorder = loop.end_flight().result(timeout=2.0)
        feed(0.05)
    finally:
        stop.set()
        runner.join(2.0)
    assert recorder is not None and len(recorder) > 50
    df = recorder.frame()
    assert df["t"].iloc[0] == pytest.approx(0.0, abs=0.01) and set(df["mode"]) == {"track", "kill"}
    assert df["gain_k_px"].iloc[-1] == 6.0 and df["z_d"].iloc[-1] == -1.6
    kinds = [e["kind"] for e in recorder.events]
    assert "gains_rejected" in kinds and "operator" in kinds and "failsafe" in kinds
    assert loop.counters["gains_changes"] == 1 and loop.counters["gains_rejected"] == 1
    assert loop.latest is not None and loop.latest.output.mode == "track" and not loop.latest.recorded
    cmds = [decode_cmd(b) for b in sent]
    answered = {c.mocap_seq for c in cmds if c.mocap_seq is not None}
    assert answered == set(range(seq))  # one cmd per mocap sample, none lost
    assert len(ticks) == len(sent) and states
