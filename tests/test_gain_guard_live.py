"""The gain guard, live: ``mocap-sim`` and ``fly --mocap zenoh`` with the tuned gains over real zenoh sessions
on 127.0.0.1. A ``gains/set`` of ``k_py = 10`` is refused with its reason on ``gains/result`` and the flight
goes on undisturbed; a sound change is applied, watched and confirmed. Judged on the messages, on the log
and on the mocap the vehicle published."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_zenoh_live import endpoint, free_port, spawn, wait_for

from app.recording.logfile import read_log
from transports.zenoh_link import Keys, open_session

pytestmark = pytest.mark.network

ROOT = Path(__file__).resolve().parents[1]
TUNED = ROOT / "docs" / "tuned-gains.toml"


def test_a_live_gains_set_of_k_py_10_is_refused_and_the_flight_goes_on(tmp_path: Path) -> None:
    port, mine = free_port(), free_port()
    vehicle = "guarded"
    keys = Keys(vehicle)
    sim = spawn(
        ["mocap-sim", "--listen", endpoint(port), "--vehicle", vehicle, "--config", str(TUNED),
         "--duration", "60", "--flights", str(tmp_path / "lib")],
        tmp_path / "sim.log",
    )  # fmt: skip
    results: list[dict] = []
    states: list[dict] = []
    session = open_session(listen=[endpoint(mine)])  # the station connects here too: its state reaches us
    subs = [
        session.declare_subscriber(
            keys.gains_result, lambda s: results.append(json.loads(s.payload.to_bytes()))
        ),
        session.declare_subscriber(keys.state, lambda s: states.append(json.loads(s.payload.to_bytes()))),
    ]
    fly = None
    try:
        fly = spawn(
            ["fly", "--mocap", "zenoh", "--vehicle", vehicle, "--zenoh-connect", endpoint(port),
             "--zenoh-connect", endpoint(mine),
             "--config", str(TUNED), "--duration", "14", "--out", str(tmp_path / "f"), "--no-report",
             "--flights", str(tmp_path / "lib")],
            tmp_path / "fly.log",
        )  # fmt: skip
        flying = lambda: bool(states) and states[-1].get("mode") == "track"  # noqa: E731
        assert wait_for(flying, 120.0), (tmp_path / "fly.log").read_text(errors="replace")
        assert wait_for(lambda: states[-1].get("t", 0.0) > 3.0, 60.0)
        session.put(keys.gains_set, b'{"k_py": 10.0}')
        assert wait_for(lambda: any(r["outcome"] == "refused" for r in results), 30.0), results
        refused = next(r for r in results if r["outcome"] == "refused")
        assert refused["source"] == "zenoh" and refused["changes"] == {"k_py": 10.0}
        assert "unstable" in refused["reason"] and refused["prediction"]["max_real"][1] > 0.0
        # the state tells zenoh clients too
        assert wait_for(lambda: (states[-1].get("gain_decision") or {}).get("outcome") == "refused", 5.0)
        # a sound change is applied and, its watch flown, confirmed
        session.put(keys.gains_set, b'{"k_dgy": 2.0}')
        assert wait_for(lambda: any(r["outcome"] == "confirmed" for r in results), 30.0), results
        rc = fly.wait(120)
        text = (tmp_path / "fly.log").read_text(errors="replace")
        assert rc == 0 and "Traceback" not in text, text
    finally:
        if fly is not None and fly.poll() is None:
            fly.kill()
        for sub in subs:
            sub.undeclare()
        session.close()
        sim.terminate()
        sim.wait(10)
    assert [r["outcome"] for r in results] == ["refused", "applied", "confirmed"]
    log = read_log(tmp_path / "f")
    df = log.measured  # the flight before the station's own landing at its end
    kinds = [e["kind"] for e in log.metadata["events"]]
    assert kinds.count("gain_refused") == 1 and "gain_confirmed" in kinds and "gain_revert" not in kinds
    assert (
        set(df["gain_k_py"]) == {float(np.float64(df["gain_k_py"].iloc[0]))} and df["gain_k_py"].iloc[0] < 2
    )
    assert set(df["mode"]) == {"track"}  # no failsafe, before or after
    assert df["gain_k_dgy"].iloc[-1] == 2.0
    swing = np.degrees(np.abs(df[["gamma_x", "gamma_y"]].to_numpy()))
    assert swing[df["t"].to_numpy() > 8.0].max() < 5.0  # undisturbed: the swing damped out as it flew
