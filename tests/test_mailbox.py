"""The station's mailbox: bounded for mocap, the oldest dropped and counted, nothing else ever dropped."""

from __future__ import annotations

import threading

from app.station.mailbox import GatedMailbox, Mailbox


def test_a_full_box_drops_the_oldest_mocap_and_counts_it_but_keeps_every_request() -> None:
    box = Mailbox(capacity=3)
    box.put_gains(0.0, b"g0")
    for i in range(5):
        box.put_mocap(float(i), f"m{i}".encode())
    box.put_operator(9.0, b"op")
    box.put_local(("kill", None))
    assert box.dropped == 2
    got = []
    while (item := box.get(0.0)) is not None:
        got.append((item[0], item[2]))
    # In order; the two oldest payloads went, the gains, operator and local request all stayed.
    assert got == [
        ("gains", b"g0"),
        ("mocap", b"m2"),
        ("mocap", b"m3"),
        ("mocap", b"m4"),
        ("operator", b"op"),
        ("local", ("kill", None)),
    ]
    assert len(box) == 0
    # The tokens the dropped payloads left behind are no items: the box is empty.
    assert box.get(0.0) is None
    assert box.get(0.01) is None
    box.put_mocap(10.0, b"again")  # and it still counts its room right after them
    assert box.get(0.0) == ("mocap", 10.0, b"again")
    assert box.dropped == 2


def test_a_loop_waiting_on_the_box_takes_what_another_thread_puts() -> None:
    box = Mailbox()
    taken: list[object] = []
    waiting = threading.Event()

    def loop() -> None:
        waiting.set()
        for _ in range(3):
            taken.append(box.get(30.0))

    t = threading.Thread(target=loop)
    t.start()
    waiting.wait(30.0)
    for i in range(3):
        box.put_mocap(float(i), bytes([i]))
    t.join(30.0)
    assert not t.is_alive()
    assert taken == [("mocap", 0.0, b"\x00"), ("mocap", 1.0, b"\x01"), ("mocap", 2.0, b"\x02")]


def test_a_closed_gate_keeps_the_latest_payload_but_passes_nothing_to_the_loop() -> None:
    box = GatedMailbox()
    box.put_mocap(1.0, b"a")
    assert box.latest == (1.0, b"a") and box.fresh.is_set()
    assert box.get(0.0) is None
    box.gate.set()
    box.put_mocap(2.0, b"b")
    assert box.get(0.0) == ("mocap", 2.0, b"b")
