"""``--ros2-publish``: the ground station's target and force as ROS 2 messages over zenoh.

``swingfree/<vehicle>/state`` gives the target (``geometry_msgs/msg/PoseStamped`` on ROS 2 topic
``/swingfree/<vehicle>/target``, identity attitude) and ``swingfree/<vehicle>/cmd`` the force
(``geometry_msgs/msg/Vector3Stamped`` on ``/swingfree/<vehicle>/force``, N, world frame z up), both
stamped with the wall clock (ns) and frame ``world``, in the ``bridge`` or ``rmw`` key layout (rmw keys
carry the Jazzy type hash that rosbags computes). Messages that do not decode are skipped.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

from transports.codec import DecodeError, decode_cmd, decode_json_object
from transports.ros2_cdr import (
    POSE_STAMPED,
    TYPESTORE,
    VECTOR3_STAMPED,
    encode_pose_stamped,
    encode_vector3_stamped,
)
from transports.ros2_keys import topic_key
from transports.zenoh_link import Keys, declare_raw_publisher, rmw_attachment, subscribe_keyed


class Ros2Out:
    """The subscriptions and publishers of ``--ros2-publish``; undeclare ``entities`` to stop."""

    def __init__(
        self, session: Any, vehicle: str, layout: str, *, namespace: str = "", domain: int = 0
    ) -> None:
        keys = Keys(vehicle)
        self.published = {"target": 0, "force": 0}
        self._seq = {"target": itertools.count(1), "force": itertools.count(1)}

        def publisher(name: str, msgtype: str) -> Any:
            key = topic_key(
                f"/swingfree/{vehicle}/{name}", msgtype, layout, namespace=namespace, domain=domain,
                type_hash=TYPESTORE.hash_rihs01(msgtype),
            )  # fmt: skip
            if layout != "rmw":
                return declare_raw_publisher(session, key)
            seq = self._seq[name]
            return declare_raw_publisher(session, key, lambda: rmw_attachment(next(seq), time.time_ns()))

        self._target = publisher("target", POSE_STAMPED)
        self._force = publisher("force", VECTOR3_STAMPED)
        self.entities = [
            subscribe_keyed(session, keys.state, self._on_state),
            subscribe_keyed(session, keys.cmd, self._on_cmd),
        ]

    def _on_state(self, arrival: float, key: str, payload: bytes, attachment: bytes | None) -> None:
        try:
            target = decode_json_object(payload, "state").get("target")
        except DecodeError:
            return
        if not isinstance(target, list) or len(target) < 3:
            return
        p = target[:3]
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in p):
            return
        self._target(encode_pose_stamped(time.time_ns(), "world", (p[0], p[1], p[2]), (1.0, 0.0, 0.0, 0.0)))
        self.published["target"] += 1

    def _on_cmd(self, arrival: float, key: str, payload: bytes, attachment: bytes | None) -> None:
        try:
            cmd = decode_cmd(payload)
        except DecodeError:
            return
        self._force(encode_vector3_stamped(time.time_ns(), "world", cmd.force))
        self.published["force"] += 1
