"""The MAVLink 2 dialect and the protocol values swingfree uses: the only module that imports pymavlink.

Importing pymavlink through here guarantees MAVLink 2 (signing, extensions): ``MAVLINK20`` must be set before
pymavlink is first imported, and a pymavlink imported earlier without it is switched to the 2.0 dialect.
Also here: the ``SET_ATTITUDE_TARGET`` mask, the forced-disarm magic, the PX4 and ArduPilot mode numbers
(docs/interfaces.md section 5), the link's error, and the conversion of a NED body sample to the world frame.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

os.environ["MAVLINK20"] = "1"  # MAVLink 2 (signing, extensions); must be set before pymavlink is imported
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

from pymavlink import mavutil

from core.attitude import vector_ned_to_world
from core.autopilot import BodySample

if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "") != "2.0":  # imported before us without MAVLINK20
    mavutil.set_dialect(mavutil.current_dialect)

mav: Any = mavutil.mavlink

#: ``SET_ATTITUDE_TARGET.type_mask``: ignore the three body rates, use attitude and thrust.
TYPE_MASK_ATTITUDE_THRUST = 7
#: ``MAV_CMD_COMPONENT_ARM_DISARM`` param2 that forces a disarm in flight (both PX4 and ArduPilot).
FORCE_DISARM_MAGIC = 21196.0
PX4_MAIN_MODE = {"offboard": 6, "land": 4, "hold": 4, "position": 3}
PX4_SUB_MODE = {"offboard": 0, "land": 6, "hold": 3, "position": 0}
ARDUPILOT_MODE = {"offboard": 20, "land": 9, "hold": 5, "position": 5}  # GUIDED_NOGPS, LAND, LOITER, LOITER
AUTOPILOTS = ("auto", "px4", "ardupilot")


class MavlinkLinkError(ConnectionError):
    """A link that cannot be opened or a signing key that cannot be read (the CLI prints it on one line)."""


def autopilot_family(code: int) -> str:
    """``px4``, ``ardupilot`` or ``unknown`` from a heartbeat's ``MAV_AUTOPILOT`` value."""
    if code == mav.MAV_AUTOPILOT_PX4:
        return "px4"
    if code == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    return "unknown"


def body_from_ned(t: float, p_ned: Sequence[float], v_ned: Sequence[float]) -> BodySample | None:
    """A body sample at ``t`` (s) in the world frame from a NED position (m) and velocity (m/s); None if
    any value is not finite."""
    if not all(math.isfinite(c) for c in (*p_ned, *v_ned)):
        return None
    return BodySample(t=t, p=vector_ned_to_world(p_ned), v=vector_ned_to_world(v_ned))


def enum_name(enum: str, value: int) -> str:
    """The dialect's name of ``value`` in ``enum`` (e.g. ``MAV_RESULT_ACCEPTED``), else the number."""
    entry = mav.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else str(value)
