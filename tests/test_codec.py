"""transports.codec: round trips of every message of docs/interfaces.md 4, frame conversions, and rejections."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.command import quat_rotate
from core.estimation import MocapSample
from core.params import Gains, ParameterError, as_dict, with_values
from transports.codec import (
    FRAMES,
    Command,
    DecodeError,
    decode_cmd,
    decode_gains_set,
    decode_mocap,
    decode_mocap_checked,
    decode_operator,
    encode_cmd,
    encode_gains,
    encode_mocap,
    encode_operator,
    encode_state,
    from_world,
    quat_to_world,
    to_world,
)


def _msg(**kw: object) -> bytes:
    base: dict[str, object] = {
        "t": 12.3456,
        "seq": 1234,
        "frame": "z_up",
        "quad": {"p": [0.1, 0.2, -1.6], "q": [1.0, 0.0, 0.0, 0.0], "valid": True},
        "payload": {"p": [0.1, 0.2, -2.6], "valid": True},
    }
    base.update(kw)
    return json.dumps(base).encode()


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def test_the_example_of_the_interfaces_document_decodes() -> None:
    s = decode_mocap(_msg())
    assert s == MocapSample(
        t=12.3456,
        seq=1234,
        quad_p=(0.1, 0.2, -1.6),
        quad_valid=True,
        payload_p=(0.1, 0.2, -2.6),
        payload_valid=True,
        quad_q=(1.0, 0.0, 0.0, 0.0),
    )


def test_frames_map_positions_to_the_world_frame_as_documented() -> None:
    p = [1.0, 2.0, 3.0]
    quad = {"p": p, "valid": True}
    assert decode_mocap(_msg(frame="y_up", quad=quad)).quad_p == (1.0, -3.0, 2.0)
    assert decode_mocap(_msg(frame="ned", quad=quad)).quad_p == (1.0, -2.0, -3.0)
    assert decode_mocap(_msg(frame="z_up", quad=quad)).quad_p == (1.0, 2.0, 3.0)
    no_frame = json.loads(_msg(quad=quad))
    del no_frame["frame"]
    assert decode_mocap(json.dumps(no_frame)).quad_p == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("frame", FRAMES)
def test_position_conversions_are_inverse(frame: str) -> None:
    p = (0.3, -1.2, 2.5)
    assert from_world(frame, to_world(frame, p)) == pytest.approx(p)


def test_a_heading_in_each_frame_is_the_same_world_heading() -> None:
    yaw = 0.7
    # y_up: "up" is the mocap y axis, so a heading change is a rotation about y, seen as one about world z.
    q_y_up = (math.cos(yaw / 2), 0.0, math.sin(yaw / 2), 0.0)
    assert quat_to_world("y_up", q_y_up) == pytest.approx(_yaw_quat(yaw))
    # ned: a rotation about down by +yaw is one about world up by -yaw (FRD body -> FLU body).
    assert quat_to_world("ned", _yaw_quat(yaw)) == pytest.approx(_yaw_quat(-yaw), abs=1e-12)
    # The body's forward axis ends up where the frame change sends it.
    q = (0.9, 0.1, -0.3, 0.2)
    n = math.sqrt(sum(v * v for v in q))
    q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
    for frame in FRAMES:
        fwd_mocap = quat_rotate(q, (1.0, 0.0, 0.0))
        fwd_world = quat_rotate(quat_to_world(frame, q), (1.0, 0.0, 0.0))
        assert fwd_world == pytest.approx(to_world(frame, fwd_mocap), abs=1e-12)


@pytest.mark.parametrize("frame", FRAMES)
def test_mocap_round_trips_through_every_frame(frame: str) -> None:
    s = MocapSample(
        t=3.25,
        seq=7,
        quad_p=(0.5, -1.0, -1.7),
        quad_valid=True,
        payload_p=(0.6, -1.1, -2.7),
        payload_valid=True,
        quad_q=_yaw_quat(0.4),
    )
    back = decode_mocap(encode_mocap(s, frame))
    assert back.t == s.t and back.seq == s.seq and back.payload_valid and back.quad_valid
    assert back.quad_p == pytest.approx(s.quad_p)
    assert back.payload_p == pytest.approx(s.payload_p)
    assert back.quad_q == pytest.approx(s.quad_q)


def test_untracked_bodies_need_no_position_and_may_carry_nan() -> None:
    s = decode_mocap(
        b'{"t": 1, "seq": 2, "quad": {"p": [0, 0, 0]}, "payload": {"p": [NaN, 0, 0], "valid": false}}'
    )
    assert s.quad_valid and not s.payload_valid
    assert all(math.isnan(v) for v in s.payload_p)
    s = decode_mocap(b'{"t": 1, "seq": 2, "quad": {"valid": false}}')
    assert not s.quad_valid and not s.payload_valid  # an omitted payload is untracked
    back = decode_mocap(encode_mocap(s))
    assert not back.quad_valid


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\x00\xff garbage \x13", "json"),
        (b"", "json"),
        (b"{not json", "json"),
        (b"[1, 2, 3]", "shape"),
        (b'"a string"', "shape"),
        (_msg(t=None), "shape"),
        (_msg(t="12.3"), "shape"),
        (_msg(t=True), "shape"),
        (_msg(seq=1.5), "shape"),
        (_msg(seq=True), "shape"),
        (_msg(seq="7"), "shape"),
        (_msg(seq=2**53), "shape"),  # the gate could not tell it from its neighbours
        (_msg(seq=-(2**70)), "shape"),
        (_msg(frame="x_up"), "frame"),
        (_msg(quad={"p": [0.0, 1.0], "valid": True}), "shape"),
        (_msg(quad={"p": [0.0, "1", 2.0], "valid": True}), "shape"),
        (_msg(quad={"p": [0.0, 1.0, 2.0], "valid": "yes"}), "shape"),
        (_msg(quad={"valid": True}), "shape"),
        (_msg(quad={"p": [0.0, 0.0, 0.0], "q": [0.0, 0.0, 0.0, 0.0]}), "shape"),
        (_msg(quad=[0.0, 0.0, 0.0]), "shape"),
        (_msg(payload={"p": [0.0, 0.0], "valid": True}), "shape"),
        (b'{"t": 1, "seq": 2, "payload": {"p": [0, 0, 0]}}', "shape"),
        (b'{"t": NaN, "seq": 2, "quad": {"p": [0, 0, 0]}}', "non_finite"),
        (b'{"t": 1, "seq": 2, "quad": {"p": [0, Infinity, 0]}}', "non_finite"),
        (b'{"t": 1, "seq": 2, "quad": {"p": [0, -Infinity, 0]}}', "non_finite"),
        (b'{"t": 1, "seq": 2, "quad": {"p": [0, 1e999, 0]}}', "non_finite"),
        (b" " * 70000, "size"),
        (b"[" * 50000 + b"]" * 50000, "size"),
    ],
)
def test_bad_mocap_is_rejected_with_its_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as info:
        decode_mocap(payload)
    assert info.value.reason == reason
    assert str(info.value)


def test_deep_nesting_within_the_size_limit_is_a_json_error_not_a_crash() -> None:
    with pytest.raises(DecodeError) as info:
        decode_mocap(b"[" * 30000 + b"]" * 30000)
    assert info.value.reason in ("json", "shape")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_are_accepted_or_rejected_never_crash(data: bytes) -> None:
    try:
        s = decode_mocap(data)
    except DecodeError:
        return
    if s.quad_valid:
        assert all(math.isfinite(v) for v in s.quad_p)


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(
    t=_json | st.floats(),
    seq=_json | st.integers(),
    frame=st.sampled_from([*FRAMES, "other"]) | _json,
    quad=st.fixed_dictionaries(
        {"p": st.lists(st.floats() | _json, min_size=0, max_size=4), "valid": st.booleans() | _json}
    )
    | _json,
    payload=_json,
)
def test_arbitrary_json_shapes_never_give_a_non_finite_tracked_position(
    t: object, seq: object, frame: object, quad: object, payload: object
) -> None:
    msg = json.dumps({"t": t, "seq": seq, "frame": frame, "quad": quad, "payload": payload})
    try:
        s = decode_mocap(msg.encode())
    except DecodeError:
        return
    assert math.isfinite(s.t) and isinstance(s.seq, int) and abs(s.seq) < 2**53
    for valid, p in ((s.quad_valid, s.quad_p), (s.payload_valid, s.payload_p)):
        if valid:
            assert all(math.isfinite(v) for v in p)


def _outcome(decode: object, raw: bytes) -> tuple[object, ...]:
    try:
        return ("sample", decode(raw))  # type: ignore[operator]
    except DecodeError as exc:
        return ("error", exc.reason, str(exc))


_number = st.floats(allow_nan=False, allow_infinity=False, width=64) | st.integers(-(10**3), 10**3)
_body = st.fixed_dictionaries(
    {},
    optional={
        "p": st.lists(_number, min_size=3, max_size=3) | st.lists(_number | _json, max_size=4) | _json,
        "valid": st.booleans() | _json,
        "q": st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4) | st.none() | _json,
        "extra": _json,
    },
)


@settings(max_examples=500, deadline=None)
@given(
    t=_number | _json,
    seq=st.integers(-(2**60), 2**60) | _json,
    frame=st.sampled_from(FRAMES) | _json,
    quad=_body | _json,
    payload=_body | _json,
    omit=st.sets(st.sampled_from(["t", "seq", "frame", "quad", "payload"])),
)
def test_the_fast_mocap_decoder_gives_what_the_checked_one_gives(
    t: object, seq: object, frame: object, quad: object, payload: object, omit: set[str]
) -> None:
    # decode_mocap takes well-formed messages through msgspec's typed decoding: for every message, valid or
    # not, it must return the same sample, or raise the same error, as the json-and-Python reference.
    msg = {"t": t, "seq": seq, "frame": frame, "quad": quad, "payload": payload}
    raw = json.dumps({k: v for k, v in msg.items() if k not in omit}).encode()
    assert _outcome(decode_mocap, raw) == _outcome(decode_mocap_checked, raw)


_good_body = st.fixed_dictionaries(
    {"p": st.lists(_number, min_size=3, max_size=3)},
    optional={
        "valid": st.booleans(),
        "q": st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4) | st.none(),
    },
)


@settings(max_examples=300, deadline=None)
@given(
    t=_number,
    seq=st.integers(-(2**53) - 2, 2**53 + 2),
    frame=st.sampled_from(FRAMES),
    quad=_good_body,
    payload=_good_body | st.none(),
)
def test_well_formed_mocap_decodes_alike_on_both_paths(
    t: float, seq: int, frame: str, quad: dict[str, object], payload: dict[str, object] | None
) -> None:
    msg: dict[str, object] = {"t": t, "seq": seq, "frame": frame, "quad": quad}
    if payload is not None:
        msg["payload"] = payload
    raw = json.dumps(msg).encode()
    assert _outcome(decode_mocap, raw) == _outcome(decode_mocap_checked, raw)


def test_the_fast_mocap_decoder_takes_the_usual_message() -> None:
    raw = _msg(quad={"p": [0.1, 0.2, -1.6], "q": [0.0, 1.0, 0.0, 0.0]}, frame="ned")
    assert decode_mocap(raw) == decode_mocap_checked(raw)
    assert decode_mocap(memoryview(raw)) == decode_mocap_checked(raw)
    assert decode_mocap(raw.decode()) == decode_mocap_checked(raw)


def test_cmd_round_trips_and_carries_the_fields_of_the_interface() -> None:
    cmd = Command(
        t=12.3461,
        seq=77,
        mocap_seq=1234,
        mode="track",
        force=(0.1, -0.2, 10.6),
        q=(1.0, 0.0, 0.0, 0.0),
        thrust=0.55,
    )
    raw = encode_cmd(cmd)
    assert set(json.loads(raw)) == {"t", "seq", "mocap_seq", "mode", "force", "q", "thrust"}
    assert decode_cmd(raw) == cmd
    none = Command(
        t=1.0, seq=1, mocap_seq=None, mode="hold", force=(0.0, 0.0, 10.0), q=(1, 0, 0, 0), thrust=0.5
    )
    assert json.loads(encode_cmd(none))["mocap_seq"] is None
    assert decode_cmd(encode_cmd(none)) == none


def test_cmd_never_encodes_a_nan_and_bad_cmds_are_rejected() -> None:
    bad = Command(
        t=1.0, seq=1, mocap_seq=None, mode="track", force=(math.nan, 0, 0), q=(1, 0, 0, 0), thrust=0.5
    )
    with pytest.raises(ValueError):
        encode_cmd(bad)
    good = json.loads(encode_cmd(Command(1.0, 1, 3, "track", (0.0, 0.0, 1.0), (1, 0, 0, 0), 0.5)))
    for key, value in (("mode", "fly"), ("thrust", 1.5), ("force", [0, 0]), ("mocap_seq", "3"), ("q", None)):
        with pytest.raises(DecodeError):
            decode_cmd(json.dumps({**good, key: value}))


def test_gains_answer_and_partial_set() -> None:
    assert json.loads(encode_gains(Gains())) == as_dict(Gains())
    assert decode_gains_set(b'{"k_px": 5.2}') == {"k_px": 5.2}
    for bad in (b"{}", b"[1]", b"k_px=5"):
        with pytest.raises(DecodeError):
            decode_gains_set(bad)
    with pytest.raises(ParameterError):  # the values are checked as the sliders check them
        with_values(Gains(), decode_gains_set(b'{"k_px": NaN}'))


def test_operator_and_state_messages() -> None:
    assert decode_operator(encode_operator("kill")) == "kill"
    assert decode_operator(b'{"action": "confirm"}') == "confirm"
    for bad in (b'{"action": "explode"}', b"kill", b"{}"):
        with pytest.raises(DecodeError):
            decode_operator(bad)
    state = json.loads(encode_state({"mode": "track", "q": (1.0, math.nan), "est": {"mp_hat": math.inf}}))
    assert state == {"mode": "track", "q": [1.0, None], "est": {"mp_hat": None}}
