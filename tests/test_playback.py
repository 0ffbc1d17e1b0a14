"""The playback timeline (``web.playback``) without a browser: sample lookup, trails, events, the player."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from core.model import payload_position
from core.params import PlantParams
from web.playback import (
    PlaybackError,
    PlayerState,
    advance,
    decimate,
    event_marks,
    events_until,
    play,
    playback_log,
    pose_at,
    sample_index,
    seek,
    trail_indices,
)


@dataclass(frozen=True)
class Data:
    folder: Path
    columns: dict[str, Any]
    metadata: dict[str, Any] = field(default_factory=dict)


DT = 0.01
PLANT = {
    "m_q": 1.0,
    "m_p": 0.2,
    "l": 0.8,
    "g": 9.81,
    "c_x": 0.1,
    "c_y": 0.1,
    "c_z": 0.1,
    "c_gx": 0.0,
    "c_gy": 0.0,
}
EVENTS = [
    {"t": 0.0, "kind": "start", "details": {"q0": [0.0, -1.0, 2.0, 0.0, 0.05]}},
    {"t": 5.0, "kind": "disturbance", "details": {"swing_rate": [0.5, 0.5]}},
    {"t": 2.0, "kind": "gain_change", "details": {"changed": {"k_px": 5.1}, "source": "dashboard"}},
    {"t": 2.05, "kind": "gain_change", "details": {"changed": {"k_px": 5.2}}},
    {"t": 7.5, "kind": "failsafe", "details": {"reason": "mocap lost"}},
    {"t": "bad", "kind": "junk"},
]


def flight(n: int = 1001) -> Data:
    """A 10 s record at 100 Hz: the quad moves along x at 0.1 m/s, swings in gamma_x as a sine."""
    t = np.arange(n) * DT
    cols = {
        "t": t,
        "x": 0.1 * t,
        "y": np.full(n, -1.0),
        "z": np.full(n, 2.0),
        "gamma_x": 0.2 * np.sin(t),
        "gamma_y": np.full(n, 0.05),
        "x_d": np.full(n, 1.0),
        "y_d": np.zeros(n),
        "z_d": np.full(n, 2.0),
        "f_x": np.ones(n),
        "f_y": np.zeros(n),
        "f_z": np.full(n, 11.0),
        "mp_hat": np.full(n, 0.1),
        "gain_eps_x": np.where(t < 2.0, 1.5, 1.0),
    }
    meta = {
        "plant": PLANT,
        "gains": {"eps_x": 1.5, "eps_y": 3.75, "eps_z": 0.15},
        "q0": [0.0, -1.0, 2.0, 0.0, 0.05],
        "events": EVENTS,
        "scenario": "case1",
        "controller": "adaptive",
        "source": "sim",
        "started_at": "2026-12-16T16:12:31.040+00:00",
    }
    return Data(Path("/flights/f1"), cols, meta)


def test_sample_index_is_the_sample_in_force_at_a_time() -> None:
    t = np.arange(11) * 0.1
    assert sample_index(t, 0.0) == 0
    assert sample_index(t, 0.3) == 3  # exactly on a sample
    assert sample_index(t, 0.349) == 3  # held until the next
    assert sample_index(t, 0.35 + 0.05) == 4
    assert sample_index(t, -5.0) == 0  # clamped to the record
    assert sample_index(t, 99.0) == 10


def test_pose_at_a_time_is_the_logged_state_and_its_payload() -> None:
    log = playback_log(flight())
    i, pose = pose_at(log, 3.204)
    assert i == 320 and log.t[i] == pytest.approx(3.2)
    assert pose.quad == pytest.approx((0.32, -1.0, 2.0))
    q = (0.32, -1.0, 2.0, 0.2 * np.sin(3.2), 0.05)
    expected = payload_position(q, PlantParams(**PLANT))
    assert pose.payload == pytest.approx(tuple(expected), abs=1e-12)
    # The payload hangs the cable length below and beside the quad.
    assert np.linalg.norm(np.subtract(pose.payload, pose.quad)) == pytest.approx(0.8)
    assert pose.target == (1.0, 0.0, 2.0)
    assert pose.force == (1.0, 0.0, 11.0)
    assert pose.cable == 0.8 and pose.m_p == 0.2
    assert pose.start == (0.0, -1.0, 2.0)
    assert pose.eps == (1.0, 3.75, 0.15)  # the logged barrier after its change at 2 s, else the metadata's
    assert pose_at(log, 1.0)[1].eps[0] == 1.5


def test_trail_covers_the_last_seconds_on_a_fixed_grid_and_ends_at_the_sample() -> None:
    t = np.arange(1001) * DT
    idx = trail_indices(t, 700, DT, seconds=4.0, spacing=0.06)
    assert idx[-1] == 700
    assert t[idx[0]] >= t[700] - 4.0 - 1e-9 and t[idx[0]] < t[700] - 4.0 + 0.06
    assert np.all(np.diff(idx[:-1]) == 6)  # 0.06 s at 100 Hz
    assert np.all(idx[:-1] % 6 == 0)  # the grid does not move with the current sample
    assert list(trail_indices(t, 0, DT)) == [0]
    log = playback_log(flight())
    _, pose = pose_at(log, 6.0)
    assert pose.quad_trail.shape == pose.payload_trail.shape
    assert tuple(pose.quad_trail[-1]) == pytest.approx(pose.quad)


def test_events_are_in_time_order_with_a_description() -> None:
    log = playback_log(flight())
    assert [(e.t, e.kind) for e in log.events] == [
        (0.0, "start"),
        (2.0, "gain_change"),
        (2.05, "gain_change"),
        (5.0, "disturbance"),
        (7.5, "failsafe"),
    ]  # the malformed one is left out
    assert log.events[1].text == "gain_change: k_px=5.1"
    assert log.events[4].text == "failsafe: reason=mocap lost"
    assert [e.t for e in events_until(log, 4.99)] == [0.0, 2.0, 2.05]
    assert [e.t for e in events_until(log, 5.0)] == [0.0, 2.0, 2.05, 5.0]
    assert [e.kind for e in events_until(log, 0.0)] == ["start"]
    # On the time line: one mark per burst of a kind; none for the start.
    assert event_marks(log) == ((2.0, "gains"), (5.0, "kick"), (7.5, "failsafe"))


def test_player_advances_by_speed_and_pauses_at_the_end() -> None:
    log = playback_log(flight())
    s = PlayerState(0.0)
    assert advance(s, log, 1.0) == s  # paused: time stands
    s = play(s, log, True)
    s = advance(s, log, 0.5)
    assert s.t == pytest.approx(0.5) and s.playing
    s = PlayerState(s.t, True, 4.0)
    s = advance(s, log, 1.0)
    assert s.t == pytest.approx(4.5)
    s = advance(s, log, 10.0)
    assert s == PlayerState(10.0, False, 4.0)  # stopped at the end of the record
    s = play(s, log, True)
    assert s.t == 0.0 and s.playing  # Play at the end starts again
    assert seek(s, log, 3.3).t == 3.3
    assert seek(s, log, -1.0).t == 0.0 and seek(s, log, 50.0).t == 10.0
    assert play(PlayerState(3.0, True), log, False) == PlayerState(3.0, False)


def test_a_log_without_samples_or_with_times_going_back_is_refused() -> None:
    data = flight()
    with pytest.raises(PlaybackError, match="no samples"):
        playback_log(Data(data.folder, {k: v[:0] for k, v in data.columns.items()}, data.metadata))
    cols = dict(data.columns)
    cols["t"] = cols["t"][::-1].copy()
    with pytest.raises(PlaybackError, match="not increasing"):
        playback_log(Data(data.folder, cols, data.metadata))


def test_label_and_defaults_for_a_log_without_plant_or_start() -> None:
    data = flight()
    log = playback_log(data)
    assert log.label == "case1 · adaptive · sim · 2026-12-16 16:12:31"
    assert log.t_end == pytest.approx(10.0) and log.dt == pytest.approx(DT)
    bare = playback_log(Data(data.folder, data.columns, {}))
    assert bare.label == "f1" and bare.m_p is None and bare.events == ()
    assert bare.plant == PlantParams() and bare.start == (0.0, -1.0, 2.0)


def test_decimate_keeps_the_last_sample() -> None:
    t = np.arange(1001.0)
    idx = decimate(t, 100)
    assert len(idx) <= 102 and idx[0] == 0 and idx[-1] == 1000
    assert list(decimate(np.arange(5.0), 100)) == [0, 1, 2, 3, 4]
