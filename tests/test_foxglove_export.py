"""Issue 26: the MCAP of ``swingfree export --format mcap`` read back as Foxglove reads it.

Real flights of ``swingfree fly`` (3 s of case 1; 8 s of the floor case: the floor and a slack cable), exported
and read with ``mcap.reader.make_reader``; the protobuf channels decoded with classes built from their own
FileDescriptorSet, as Foxglove does.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_process import run_cli, run_cli_in_process
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from app.recording.foxglove_export import SCENE_RATE, decimation, plant_params, scene_frames
from app.recording.logfile import FlightLog, read_log
from core.attitude import quat_normalize, quat_rotate, thrust_axis
from core.model import payload_position
from core.params import ParameterError
from transports.foxglove_layout import foxglove_layout
from transports.foxglove_scene import (
    MAX_TRAIL_POINTS,
    SceneFrame,
    scene_topic,
    scene_update,
    state_message,
    topic_schemas,
)

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = "quad1"
SCENE = f"/swingfree/{VEHICLE}/scene"
STATE = f"/swingfree/{VEHICLE}/state"
EVENTS = f"/swingfree/{VEHICLE}/events"
OLD_CHANNELS = {"/swingfree/tick", "/swingfree/gains", "/swingfree/events", "/swingfree/flight"}


_CLASSES: dict[str, Any] = {}


def message_class(name: str, file_descriptor_set: bytes) -> Any:
    """The protobuf class of ``name`` built from its schema's FileDescriptorSet (as Foxglove decodes)."""
    if name not in _CLASSES:
        files = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
        pool = descriptor_pool.DescriptorPool()
        for f in files.file:
            pool.Add(f)
        _CLASSES[name] = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    return _CLASSES[name]


def decoded_scene(frame: SceneFrame) -> Any:
    """``scene_update(frame)`` encoded, then decoded with the channel's own schema."""
    schema = next(s for s in topic_schemas(VEHICLE) if s.schema_name == "foxglove.SceneUpdate")
    return message_class(schema.schema_name, schema.schema_data).FromString(scene_update(frame).encode())


class Mcap:
    """An MCAP read back: channels (topic -> (message encoding, schema name)), messages per topic as
    ``(log_time ns, decoded)`` (JSON as dicts, protobuf as messages), metadata records."""

    def __init__(self, path: Path) -> None:
        self.channels: dict[str, tuple[str, str]] = {}
        self.messages: dict[str, list[tuple[int, Any]]] = {}
        with path.open("rb") as fh:
            reader = make_reader(fh)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                assert schema is not None
                self.channels[channel.topic] = (channel.message_encoding, schema.name)
                if channel.message_encoding == "json":
                    value: Any = json.loads(message.data)
                else:
                    assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
                    value = message_class(schema.name, schema.data).FromString(message.data)
                self.messages.setdefault(channel.topic, []).append((message.log_time, value))
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def _fly(tmp: Path, *args: str) -> FlightLog:
    r = run_cli_in_process("fly", *args, "--out", str(tmp), "--no-report", cwd=tmp.parent)
    assert r.returncode == 0, r.stderr
    return read_log(tmp)


@pytest.fixture(scope="module")
def case1(tmp_path_factory: pytest.TempPathFactory) -> tuple[FlightLog, Mcap]:
    folder = tmp_path_factory.mktemp("fox") / "c1"
    log = _fly(folder, "--duration", "3")
    r = run_cli("export", str(folder), "--format", "mcap", cwd=folder)  # one real process
    assert r.returncode == 0, r.stderr
    return log, Mcap(folder / "flight.mcap")


@pytest.fixture(scope="module")
def floor(tmp_path_factory: pytest.TempPathFactory) -> tuple[FlightLog, Mcap]:
    folder = tmp_path_factory.mktemp("fox") / "floor"
    log = _fly(folder, "--case", "floor", "--duration", "8")
    r = run_cli_in_process(
        "export", str(folder), "--format", "mcap", "--out", str(folder / "f.mcap"), cwd=folder
    )
    assert r.returncode == 0, r.stderr
    return log, Mcap(folder / "f.mcap")


def _entity(update: Any, name: str) -> Any:
    found = [e for e in update.entities if e.id == name]
    return found[0] if found else None


def _xyz(v: Any) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _base_ns(log: FlightLog) -> int:
    return round(dt.datetime.fromisoformat(log.metadata["started_at"]).timestamp() * 1e9)


def _scene_ticks(log: FlightLog) -> list[int]:
    t = log.frame["t"].to_numpy()
    every = decimation(t, SCENE_RATE)
    assert every == round(float(log.metadata["control_rate"]) / SCENE_RATE)
    return list(range(0, len(t), every))


def test_the_foxglove_channels_have_their_schemas(case1: tuple[FlightLog, Mcap]) -> None:
    _, mcap = case1
    assert mcap.channels[SCENE] == ("protobuf", "foxglove.SceneUpdate")
    assert mcap.channels["/tf"] == ("protobuf", "foxglove.FrameTransforms")
    assert mcap.channels[EVENTS] == ("protobuf", "foxglove.Log")
    assert mcap.channels[STATE] == ("json", "swingfree.State")
    assert set(mcap.channels) == OLD_CHANNELS | {SCENE, STATE, EVENTS, "/tf"}
    assert all(mcap.channels[c][0] == "json" for c in OLD_CHANNELS)


def test_one_scene_per_decimated_tick_with_the_logs_poses(case1: tuple[FlightLog, Mcap]) -> None:
    log, mcap = case1
    frame, base = log.frame, _base_ns(log)
    ticks = _scene_ticks(log)
    scenes = mcap.messages[SCENE]
    assert len(scenes) == len(ticks) == 151  # 3 s at 50 Hz, from t = 0
    params = plant_params(log.metadata)
    for (ns, update), i in zip(scenes, ticks, strict=True):
        row = frame.iloc[i]
        assert ns == base + round(row["t"] * 1e9)
        q = [row[c] for c in ("x", "y", "z", "gamma_x", "gamma_y")]
        quad = _entity(update, "quad")
        assert quad.frame_id == "world"
        body = quad.cubes[0].pose
        assert _xyz(body.position) == (row["x"], row["y"], row["z"])
        assert _xyz(_entity(update, "payload").spheres[0].pose.position) == pytest.approx(
            tuple(payload_position(q, params)), abs=1e-12
        )
        assert _xyz(_entity(update, "target").spheres[0].pose.position) == (
            row["x_d"],
            row["y_d"],
            row["z_d"],
        )
        # the attitude: the thrust axis along the commanded force
        o = body.orientation
        b3 = np.array(thrust_axis((o.w, o.x, o.y, o.z)))
        f = np.array([row["f_x"], row["f_y"], row["f_z"]])
        assert np.allclose(b3, f / np.linalg.norm(f), atol=1e-9)
        cable = _entity(update, "cable").lines[0]
        assert _xyz(cable.points[0]) == tuple(q[:3])
        assert _xyz(cable.points[-1]) == pytest.approx(tuple(payload_position(q, params)), abs=1e-12)
        assert _entity(update, "floor") is None and "floor" in {d.id for d in update.deletions}
        trail = _entity(update, "trail")
        if i > 0:
            assert _xyz(trail.lines[0].points[-1]) == (row["x"], row["y"], row["z"])
            oldest = trail.lines[0].points[0]
            j = int(np.flatnonzero((frame["x"] == oldest.x) & (frame["y"] == oldest.y))[0])
            assert row["t"] - 2.0 - 1e-9 <= frame["t"].iloc[j] <= row["t"]
    last = scenes[-1][1]
    assert len(_entity(last, "trail").lines[0].points) in (40, 41)  # 2 s at 20 Hz (and the present)
    arrow = _entity(last, "force").arrows[0]
    f = frame.iloc[ticks[-1]][["f_x", "f_y", "f_z"]].to_numpy(dtype=float)
    length = arrow.shaft_length + arrow.head_length
    assert length == pytest.approx(0.05 * np.linalg.norm(f))


def test_frame_transforms_follow_the_quad_and_the_payload(case1: tuple[FlightLog, Mcap]) -> None:
    log, mcap = case1
    tfs = mcap.messages["/tf"]
    assert [ns for ns, _ in tfs] == [ns for ns, _ in mcap.messages[SCENE]]
    ns, msg = tfs[-1]
    row = log.frame.iloc[_scene_ticks(log)[-1]]
    by_child = {t.child_frame_id: t for t in msg.transforms}
    assert set(by_child) == {"quad", "payload"} and {t.parent_frame_id for t in msg.transforms} == {"world"}
    assert _xyz(by_child["quad"].translation) == (row["x"], row["y"], row["z"])
    q = [row[c] for c in ("x", "y", "z", "gamma_x", "gamma_y")]
    assert _xyz(by_child["payload"].translation) == pytest.approx(
        tuple(payload_position(q, plant_params(log.metadata))), abs=1e-12
    )
    stamp = by_child["quad"].timestamp
    assert stamp.seconds * 1_000_000_000 + stamp.nanos == ns


def test_the_state_json_carries_the_logs_columns(case1: tuple[FlightLog, Mcap]) -> None:
    log, mcap = case1
    frame, base = log.frame, _base_ns(log)
    states = mcap.messages[STATE]
    assert len(states) == len(range(0, len(frame), 5))  # 1000 Hz ticks, 200 Hz of state
    for ns, s in states[::37]:
        i = round(s["t"] * 1000)
        row = frame.iloc[i]
        assert ns == base + round(row["t"] * 1e9) and s["t"] == row["t"]
        for c in ("x", "y", "z", "dx", "dy", "dz", "x_d", "y_d", "z_d", "f_x", "f_y", "f_z", "mp_hat"):
            assert s[c] == row[c], c
        for c in ("cx_hat", "cy_hat", "cz_hat", "tension"):
            assert s[c] == row[c], c
        for c in ("gamma_x", "gamma_y", "dgamma_x", "dgamma_y"):
            assert s[c] == pytest.approx(math.degrees(row[c]), rel=1e-12, abs=1e-15), c
        assert s["e_x"] == row["x"] - row["x_d"] and s["e_z"] == row["z"] - row["z_d"]
        assert s["swing"] == pytest.approx(
            math.degrees(math.acos(math.cos(row["gamma_x"]) * math.cos(row["gamma_y"]))), abs=1e-6
        )
        assert s["mode"] == row["mode"] and s["leg"] == row["leg"] and s["slack"] == bool(row["slack"])


def test_the_metrics_are_mcap_metadata(case1: tuple[FlightLog, Mcap]) -> None:
    log, mcap = case1
    metrics = json.loads((log.path.parent / "metrics.json").read_text())
    assert {k: json.loads(v) for k, v in mcap.metadata["metrics"].items()} == metrics
    assert json.loads(mcap.metadata["swingfree"]["scenario"]) == "case1"


def test_the_existing_channels_are_still_there(case1: tuple[FlightLog, Mcap]) -> None:
    log, mcap = case1
    assert len(mcap.messages["/swingfree/tick"]) == len(log.frame)
    assert len(mcap.messages["/swingfree/gains"]) == 1 and len(mcap.messages["/swingfree/flight"]) == 1
    events = log.metadata["events"]
    assert [m["kind"] for _, m in mcap.messages["/swingfree/events"]] == [e["kind"] for e in events]
    logs = mcap.messages[EVENTS]
    assert [m.message.split(" ")[0] for _, m in logs] == [e["kind"] for e in events]
    assert all(m.name == "swingfree" for _, m in logs)


def test_the_floor_flight_draws_the_floor_and_a_slack_cable(floor: tuple[FlightLog, Mcap]) -> None:
    log, mcap = floor
    frame = log.frame
    ground_z = log.metadata["scenario_record"]["ground_z"]
    ticks = _scene_ticks(log)
    scenes = mcap.messages[SCENE]
    assert len(scenes) == len(ticks)
    slack_seen = taut_seen = False
    for (_, update), i in zip(scenes, ticks, strict=True):
        slab = _entity(update, "floor").cubes[0]
        assert slab.pose.position.z + slab.size.z / 2 == pytest.approx(ground_z, abs=1e-12)
        cable = _entity(update, "cable").lines[0]
        if bool(frame["slack"].iloc[i]):
            slack_seen = True
            assert cable.type == 2 and len(cable.points) > 2  # LINE_LIST: dashes
            assert cable.color.r == 1.0
        else:
            taut_seen = True
            assert cable.type == 0 and len(cable.points) == 2
    assert slack_seen and taut_seen
    kinds = [m.message.split(" ")[0] for _, m in mcap.messages[EVENTS]]
    assert "phase" in kinds and "mode_change" in kinds
    legs = {s["leg"] for _, s in mcap.messages[STATE]}
    modes = {s["mode"] for _, s in mcap.messages[STATE]}
    assert legs <= set(frame["leg"].unique().tolist()) and {"ground", "takeoff", "lift"} <= modes


def _frame(**changes: Any) -> SceneFrame:
    base = {
        "t_ns": 1_700_000_000_123_456_789,
        "vehicle": VEHICLE,
        "quad": (0.0, 0.0, -1.0),
        "attitude": None,
        "payload": (0.0, 0.0, -2.0),
        "slack": False,
        "target": (0.5, 0.0, -1.0),
        "force": (0.0, 0.0, 10.0),
        "trail": (),
        "ground_z": None,
    }
    return SceneFrame(**{**base, **changes})


def test_the_scene_leaves_out_what_it_cannot_draw() -> None:
    nan = (math.nan,) * 3
    update = decoded_scene(_frame(payload=nan))
    ids = {e.id for e in update.entities}
    assert ids == {"quad", "target", "force"}
    assert {d.id for d in update.deletions} == {"cable", "payload", "trail", "floor"}
    update = decoded_scene(_frame(quad=nan, payload=nan, force=(0.0, 0.0, 0.0)))
    assert {e.id for e in update.entities} == {"target"}
    assert decoded_scene(_frame()).entities[0].timestamp.seconds == 1_700_000_000
    trail = tuple((0.01 * k, 0.0, -1.0) for k in range(200))
    line = _entity(decoded_scene(_frame(trail=trail)), "trail").lines[0]
    assert len(line.points) <= MAX_TRAIL_POINTS and _xyz(line.points[-1]) == trail[-1]


def test_state_message_is_strict_json_with_units() -> None:
    s = state_message(
        1.5,
        (1.0, 2.0, 3.0, math.nan, 0.0),
        (0.0,) * 5,
        (0.0, 0.0, 3.0),
        (0.0, 0.0, math.inf),
        math.nan,
        "hold",
        2,
    )
    assert s["gamma_x"] is None and s["swing"] is None and s["mp_hat"] is None and s["f_z"] is None
    assert s["e_x"] == 1.0 and s["e_norm"] == pytest.approx(math.sqrt(5.0)) and s["leg"] == 2
    json.dumps(s, allow_nan=False)


def test_a_bad_vehicle_name_is_a_one_line_error(case1: tuple[FlightLog, Mcap], tmp_path: Path) -> None:
    log, _ = case1
    with pytest.raises(ParameterError, match="vehicle name"):
        scene_topic("a/b")
    r = run_cli_in_process(
        "export",
        str(log.path),
        "--vehicle",
        "bad name",
        "--format",
        "mcap",
        "--out",
        str(tmp_path / "x.mcap"),
        cwd=tmp_path,
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "vehicle name" in r.stderr and not (tmp_path / "x.mcap").exists()
    r = run_cli_in_process(
        "export",
        str(log.path),
        "--vehicle",
        "lab2",
        "--format",
        "mcap",
        "--out",
        str(tmp_path / "y.mcap"),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "/swingfree/lab2/scene" in Mcap(tmp_path / "y.mcap").channels


def test_the_shipped_layout_is_the_layout_of_the_topics() -> None:
    shipped = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    assert shipped == foxglove_layout(VEHICLE)
    panels = shipped["configById"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert three_d["followTf"] == "world" and three_d["topics"][SCENE]["visible"]
    plotted = {p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]}
    assert {f"{STATE}.e_x", f"{STATE}.gamma_x", f"{STATE}.swing"} <= plotted
    assert any(k.startswith("Parameters!") for k in panels)
    assert next(v for k, v in panels.items() if k.startswith("RosOut!"))["topicToRender"] == EVENTS
    msg = state_message(0.0, (0.0,) * 5, (0.0,) * 5, (0.0,) * 3, (0.0,) * 3, 0.0, "track", 0)
    assert {p.removeprefix(f"{STATE}.") for p in plotted} <= set(msg)


def test_the_rotors_turn_with_the_attitude() -> None:
    q = quat_normalize((0.9, 0.2, -0.3, 0.25))
    p = (0.3, -0.2, -1.5)
    quad = _entity(decoded_scene(_frame(quad=p, attitude=q)), "quad")
    assert (quad.cubes[0].pose.orientation.w, quad.cubes[0].pose.orientation.x) == pytest.approx((q[0], q[1]))
    d = 0.45 / (2.0 * math.sqrt(2.0))  # rotor centres 0.45 m apart across the diagonal, 3 cm above the body
    for (sx, sy), rotor in zip(((1, 1), (1, -1), (-1, 1), (-1, -1)), quad.cylinders, strict=True):
        r = quat_rotate(q, (sx * d, sy * d, 0.03))
        assert _xyz(rotor.pose.position) == pytest.approx(tuple(p[k] + r[k] for k in range(3)), abs=1e-12)
    assert quad.cylinders[0].color.r > quad.cylinders[3].color.r  # the front rotors are red


def test_a_logs_attitude_columns_are_drawn_as_they_are(case1: tuple[FlightLog, Mcap]) -> None:
    log, _ = case1
    q = quat_normalize((0.95, 0.1, 0.0, 0.3))
    frame = log.frame.assign(q_w=q[0], q_x=q[1], q_y=q[2], q_z=q[3])
    frames = list(scene_frames(FlightLog(log.path, frame, log.metadata), VEHICLE, 0))
    assert len(frames) == len(_scene_ticks(log)) and all(f.attitude == q for _, f in frames)
