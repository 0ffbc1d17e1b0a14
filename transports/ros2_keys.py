"""Zenoh key expressions of ROS 2 topics, in the two layouts ROS 2 reaches zenoh with (pure).

- ``bridge`` (zenoh-bridge-ros2dds): the topic name without its leading slash, behind the bridge's
  ``--namespace`` if one is set: ``/vrpn_mocap/quad/pose`` -> ``vrpn_mocap/quad/pose`` (or
  ``lab1/vrpn_mocap/quad/pose`` with namespace ``/lab1``).
- ``rmw`` (rmw_zenoh): ``<domain>/<topic>/<dds type>/<type hash>``, e.g.
  ``0/vrpn_mocap/quad/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_<64 hex>`` under Jazzy and
  ``.../TypeHashNotSupported`` under Humble; subscribers use ``*`` for the hash chunk so both match. The
  payload is plain CDR; rmw_zenoh sends its sequence number and source timestamp in the zenoh attachment.
"""

from __future__ import annotations

from core.params import ParameterError

LAYOUTS = ("bridge", "rmw")
HUMBLE_TYPE_HASH = "TypeHashNotSupported"


def _strip(name: str) -> str:
    return name.strip("/")


def check_topic(topic: str) -> str:
    """``topic`` if it is a ROS 2 topic name zenoh can carry; ``ParameterError`` otherwise."""
    inner = _strip(topic)
    if not inner or "//" in inner or set(inner) & set("*$?#@ \t\r\n"):
        raise ParameterError(f"ROS 2 topic {topic!r} must look like /vrpn_mocap/quad/pose")
    return topic


def dds_type(msgtype: str) -> str:
    """``geometry_msgs/msg/PoseStamped`` -> ``geometry_msgs::msg::dds_::PoseStamped_`` (rmw_zenoh's name)."""
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def topic_key(
    topic: str, msgtype: str, layout: str, *, namespace: str = "", domain: int = 0, type_hash: str = "*"
) -> str:
    """The key expression of ``topic`` carrying ``msgtype`` in ``layout``; ``type_hash`` ``*`` subscribes
    to any hash (rmw only). ``namespace`` is the bridge's ``--namespace`` (bridge only)."""
    check_topic(topic)
    if layout == "bridge":
        return "/".join(filter(None, (_strip(namespace), _strip(topic))))
    if layout == "rmw":
        if not 0 <= domain <= 232:
            raise ParameterError(f"ROS 2 domain id must lie in [0, 232], got {domain}")
        return f"{domain}/{_strip(topic)}/{dds_type(msgtype)}/{type_hash}"
    raise ParameterError(f"--ros2-keys must be one of {', '.join(LAYOUTS)}, got {layout!r}")
