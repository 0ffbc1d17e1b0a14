"""Motion-capture systems through ``motioncapture`` (libmotioncapture's Python binding); the only module importing it.

What the binding (1.1) gives, and what this module makes of it:

- ``motioncapture.connect(type, cfg)`` takes a dict of strings only; ``backend_config`` builds it.
- ``waitForNextFrame()`` blocks until the next frame (it releases the GIL); ``rigidBodies`` maps a name to a
  body whose ``position`` is in metres in the system's own frame and whose ``rotation`` has ``.w .x .y .z``.
- A body that is not tracked in a frame is absent from ``rigidBodies``.
- There is no timestamp and no point cloud in the Python binding: ``Frame.points`` is filled only where a
  backend object exposes ``pointCloud`` (none does in 1.1).
- ``connect`` of OptiTrack and Vicon blocks without a timeout when no server answers, and it holds the GIL
  while it blocks, so a thread cannot time it out. ``open_system`` therefore first connects in a forked child
  process and waits at most ``timeout`` s for it; only when the child got through does it connect itself.
"""

from __future__ import annotations

import math
import multiprocessing
import multiprocessing.connection
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from core.params import ParameterError

SYSTEMS = ("vicon", "optitrack", "qualisys", "vrpn", "mock")

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class MocapSystemError(ConnectionError):
    """A mocap system that cannot be reached or read (one line)."""


@dataclass(frozen=True, slots=True)
class Body:
    """One tracked rigid body: position ``p`` (m) and attitude ``q`` ``[w, x, y, z]``, in the system's frame."""

    p: Vec3
    q: Quat


@dataclass(frozen=True, slots=True)
class Frame:
    """The rigid bodies tracked in one frame (untracked ones are absent), and the markers where available."""

    bodies: Mapping[str, Body]
    points: tuple[Vec3, ...] | None = None


def _host_port(host: str) -> tuple[str, str | None]:
    name, sep, port = host.rpartition(":")
    if sep and port.isdigit() and name:
        return name, port
    return host, None


def backend_config(
    system: str, host: str, *, mock_bodies: str = "", mock_rate: float = 100.0
) -> dict[str, str]:
    """The ``cfg`` strings of ``motioncapture.connect`` for ``system``.

    ``host`` may carry a port (``HOST:PORT``): the NatNet command port for OptiTrack (default 1510), the RT
    port for Qualisys (default 22222); Vicon and VRPN take ``HOST:PORT`` as it is. ``mock_bodies`` is the mock
    backend's ``name(x,y,z,qw,qx,qy,qz);...`` string (m, quaternion w first) and ``mock_rate`` its rate (Hz).
    """
    if system not in SYSTEMS:
        raise ParameterError(f"unknown mocap system {system!r} (known: {', '.join(SYSTEMS)})")
    if system == "mock":
        if not parse_mock_bodies(mock_bodies):
            raise ParameterError("--mock-bodies needs at least one body like 'quad(0,0,1,1,0,0,0)'")
        if not (math.isfinite(mock_rate) and 1.0 <= mock_rate <= 1000.0):
            raise ParameterError(f"--mock-rate must lie in [1, 1000] Hz, got {mock_rate:g}")
        return {"rigid_bodies": mock_bodies, "frequency": str(round(mock_rate))}
    if not host:
        raise ParameterError(f"--host is required for --system {system}")
    name, port = _host_port(host)
    if system == "optitrack":
        cfg = {"hostname": name}
        if port:
            cfg["port_command"] = port
        return cfg
    if system == "qualisys":
        cfg = {"hostname": name}
        if port:
            cfg["port"] = port
        return cfg
    return {"hostname": host}


def parse_mock_bodies(text: str) -> dict[str, Body]:
    """``name(x,y,z,qw,qx,qy,qz);...`` as bodies; ``ParameterError`` for a part that is not of that form.

    The backend silently stops at the first malformed part; checking here makes a typo an error instead.
    """
    bodies: dict[str, Body] = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        name, sep, rest = part.partition("(")
        numbers = rest.removesuffix(")").split(",")
        try:
            values = [float(v) for v in numbers]
        except ValueError:
            values = []
        if not sep or not rest.endswith(")") or not name or len(values) != 7:
            raise ParameterError(f"mock body {part!r} must look like name(x,y,z,qw,qx,qy,qz)")
        if not all(map(math.isfinite, values)):
            raise ParameterError(f"mock body {part!r} has a number that is not finite")
        x, y, z, qw, qx, qy, qz = values
        bodies[name] = Body((x, y, z), (qw, qx, qy, qz))
    return bodies


def _probe(system: str, cfg: dict[str, str], conn: multiprocessing.connection.Connection) -> None:
    try:
        import motioncapture

        motioncapture.connect(system, cfg)
        conn.send(None)
    except Exception as exc:  # reported by the parent as one line
        conn.send(f"{type(exc).__name__}: {exc}")


def _probe_in_child(system: str, cfg: dict[str, str], timeout: float) -> None:
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_probe, args=(system, cfg, child), daemon=True)
    proc.start()
    child.close()
    try:
        answered = parent.poll(timeout)
        result = parent.recv() if answered else "no answer"
    except EOFError:
        result = "the connecting process died"
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(1.0)
        parent.close()
    if result == "no answer":
        raise MocapSystemError(
            f"no answer from {system} at {cfg.get('hostname', '?')} within {timeout:g} s (--connect-timeout)"
        )
    if result is not None:
        raise MocapSystemError(f"cannot connect to {system} at {cfg.get('hostname', '?')}: {result}")


class MocapSystem:
    """A connected mocap system; ``next_frame()`` blocks until the next frame and returns it."""

    def __init__(self, handle: Any) -> None:
        self._handle = handle

    def next_frame(self) -> Frame:
        """The next frame (blocks; releases the GIL while waiting). Positions in m, the system's frame."""
        mc = self._handle
        mc.waitForNextFrame()
        bodies: dict[str, Body] = {}
        for name, rb in mc.rigidBodies.items():
            p, r = rb.position, rb.rotation
            bodies[str(name)] = Body(
                (float(p[0]), float(p[1]), float(p[2])), (float(r.w), float(r.x), float(r.y), float(r.z))
            )
        cloud = getattr(mc, "pointCloud", None)  # not bound in motioncapture 1.1
        points = None if cloud is None else tuple((float(a), float(b), float(c)) for a, b, c in cloud)
        return Frame(bodies, points)


def open_system(system: str, cfg: dict[str, str], timeout: float) -> MocapSystem:
    """Connect to ``system`` with ``cfg`` (see ``backend_config``); ``MocapSystemError`` after ``timeout`` s
    without an answer, or when the backend refuses."""
    if not (math.isfinite(timeout) and timeout > 0):
        raise ParameterError(f"--connect-timeout must be positive, got {timeout:g}")
    if system != "mock":  # the mock answers at once; the others may block forever
        _probe_in_child(system, cfg, timeout)
    import motioncapture

    try:
        return MocapSystem(motioncapture.connect(system, cfg))
    except RuntimeError as exc:
        raise MocapSystemError(f"cannot connect to {system}: {exc}") from None
