"""The 3D scene: ground, target and barrier, the quadrotor, cable, payload, trails, force arrow, cameras.

World frame of docs/interfaces.md 1 (z up, m). The quadrotor of the 5-DOF model has no attitude state; it is
drawn with its thrust axis along the commanded force and yaw 0 (Remark 1 of the paper, within the tilt limit
of ``core.attitude``), which is how the real vehicle tracks a force. Only the publisher thread of ``web.dashboard`` calls ``SceneView.render``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import viser

from core.attitude import attitude_from_force
from web.ports import SampleView, SessionView, Vec3

#: Colours (RGB 0-255) shared with the plots: x red, y green, z blue, payload amber.
QUAD_COLOR = (70, 76, 88)
ARM_COLOR = (110, 116, 128)
FRONT_ROTOR = (229, 72, 77)
REAR_ROTOR = (150, 156, 168)
PAYLOAD_COLOR = (245, 159, 0)
CABLE_COLOR = (200, 200, 205)
TARGET_COLOR = (48, 164, 108)
BARRIER_COLOR = (48, 164, 108)
BARRIER_EDGE = (38, 110, 80)
QUAD_TRAIL = (90, 170, 255)
PAYLOAD_TRAIL = (245, 159, 0)
FORCE_COLOR = (255, 212, 59)
BACKGROUND = (26, 27, 30)
CELL_COLOR = (60, 62, 70)
SECTION_COLOR = (92, 96, 106)
#: Side of the square ground, m.
GROUND_SIZE = 12.0
FLOOR_COLOR = (58, 52, 44)
#: A cable shorter than this fraction of its length between its ends is drawn slack; its points.
SLACK_FRACTION = 0.97
SLACK_POINTS = 16

#: Length of the trails, s of flight time; time between their points, s; their updates per wall second.
TRAIL_SECONDS = 4.0
TRAIL_SPACING = 0.06
TRAIL_RATE = 10.0
#: Arrow length per newton of commanded force, m/N (hover, about 10.6 N, gives 0.4 m).
FORCE_SCALE = 0.04
#: Arm half-span (centre to rotor), m; a ~1 kg quadrotor is about 0.45 m across its rotors.
ARM = 0.23
CAMERA_PRESETS: tuple[str, ...] = ("overview", "follow", "top", "side")


def thrust_attitude(force: Sequence[float]) -> tuple[float, float, float, float]:
    """Quaternion ``[w, x, y, z]`` (body FLU to world) the vehicle flies for the world force ``force`` (N):
    thrust axis along the force within the tilt limit, yaw 0 (``core.attitude``, the one implementation
    the live command uses too)."""
    return attitude_from_force(force, yaw=0.0).q


def fade_colors(
    n: int, color: tuple[int, int, int], background: tuple[int, int, int] = BACKGROUND
) -> np.ndarray:
    """Colours of ``n`` trail segments, oldest first, from the background to ``color``: shape (n, 2, 3)."""
    if n <= 0:
        return np.zeros((0, 2, 3), dtype=np.uint8)
    a = np.linspace(0.0, 1.0, n + 1) ** 1.5
    c = (
        np.asarray(background, float)[None, :] * (1.0 - a[:, None])
        + np.asarray(color, float)[None, :] * a[:, None]
    )
    seg = np.stack((c[:-1], c[1:]), axis=1)
    return np.clip(seg, 0, 255).astype(np.uint8)


def box_edges(dims: Sequence[float]) -> np.ndarray:
    """The 12 edges of a box of size ``dims`` (m) centred on the origin, as segments (12, 2, 3)."""
    h = np.asarray(dims, dtype=float) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) * h
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([[corners[a], corners[b]] for a, b in pairs], dtype=np.float32)


def cable_points(
    quad: Sequence[float] | np.ndarray,
    payload: Sequence[float] | np.ndarray,
    length: float,
    slack: bool,
    floor: float | None = None,
) -> np.ndarray:
    """The cable as segments (n, 2, 3), m: one straight segment when taut; slack, a polyline hanging from its
    ends (a parabola whose arc is about ``length``: sag ``sqrt(3 c (L - c) / 8)`` for the chord ``c``), never
    below ``floor`` (m; the part that reaches it lies on it)."""
    a, b = np.asarray(quad[:3], dtype=float), np.asarray(payload[:3], dtype=float)
    chord = float(np.linalg.norm(b - a))
    if not slack or not math.isfinite(length) or chord >= length:
        return np.array([[a, b]], dtype=np.float32)
    sag = math.sqrt(3.0 * max(chord, 1e-3) * (length - chord) / 8.0)
    s = np.linspace(0.0, 1.0, SLACK_POINTS + 1)
    pts = a[None, :] + s[:, None] * (b - a)[None, :]
    pts[:, 2] -= 4.0 * sag * s * (1.0 - s)
    if floor is not None:
        pts[:, 2] = np.maximum(pts[:, 2], floor)
    return trail_segments(pts)


def trail_segments(points: np.ndarray) -> np.ndarray:
    """Consecutive points (n, 3) as line segments (n - 1, 2, 3)."""
    if len(points) < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    return np.stack((points[:-1], points[1:]), axis=1).astype(np.float32)


def ground_height(start: Vec3, target: Vec3, cable: float) -> float:
    """Where to draw the ground, m: half a metre below the lowest hanging payload, on a 0.5 m step."""
    low = min(start[2], target[2]) - cable - 0.5
    return math.floor(low * 2.0) / 2.0


def scene_center(start: Vec3, target: Vec3, cable: float) -> np.ndarray:
    """Middle of the flight: between start and target, half a cable below, m."""
    c = 0.5 * (np.asarray(start, float) + np.asarray(target, float))
    c[2] -= 0.5 * cable
    return c


def camera_pose(preset: str, center: np.ndarray, quad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera ``(position, look_at)`` in m for a preset (``follow`` starts behind and above the quad)."""
    if preset == "top":
        return center + np.array([0.0, -0.01, 9.0]), center
    if preset == "side":
        return center + np.array([0.0, -8.5, 0.4]), center
    if preset == "follow":
        return quad + np.array([-1.9, -2.3, 0.9]), quad
    return center + np.array([-3.3, -4.3, 2.1]), center


class Trail:
    """The last ``TRAIL_SECONDS`` s of one body's positions (m) with flight time (s), a point every
    ``spacing`` s at most (each point is a segment the browser draws every frame)."""

    def __init__(self, seconds: float = TRAIL_SECONDS, spacing: float = TRAIL_SPACING) -> None:
        self.seconds = seconds
        self.spacing = spacing
        self._t: deque[float] = deque()
        self._p: deque[tuple[float, float, float]] = deque()

    def clear(self) -> None:
        self._t.clear()
        self._p.clear()

    def add(self, t: float, p: tuple[float, float, float]) -> None:
        if not all(math.isfinite(v) for v in p) or (self._t and t - self._t[-1] < self.spacing - 1e-9):
            return
        self._t.append(t)
        self._p.append(p)
        while self._t and self._t[0] < t - self.seconds:
            self._t.popleft()
            self._p.popleft()

    def points(self) -> np.ndarray:
        return np.asarray(self._p, dtype=np.float32).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class ScenePose:
    """The scene at one instant of a recorded flight (``web.playback``): layout (start, target in m, cable
    length in m, barrier half-widths ``eps`` in m), quad and payload positions (m), commanded force (N,
    world frame), payload mass (kg, sizes the sphere; None: keep), and the trails as points (n, 3) in m."""

    start: Vec3
    target: Vec3
    cable: float
    eps: Vec3
    quad: Vec3
    payload: Vec3
    force: Vec3
    m_p: float | None
    quad_trail: np.ndarray
    payload_trail: np.ndarray


class SceneView:
    """Scene nodes on a viser server, updated from snapshots by ``render`` (the live loop) or from a recorded
    flight by ``show`` (playback).

    ``scene`` None: the server's scene, which every browser sees (the live view; it also sets the lights and
    the initial camera). A client's ``client.scene``: nodes of the same names that shadow the server's in
    that one browser (viser's per-client scope) until ``remove()``, when that browser shows the server's
    nodes again, in their latest state. ``cameras()`` gives the browsers whose cameras this view moves
    (presets, follow, a new layout); default every connected one. ``presets(client)`` is that browser's own
    camera preset (``web.client_view``; default ``overview`` for all). ``show_force``: draw the force arrow
    (the live view always does; a browser that hides it shadows it, ``web.client_view``).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scene: viser.SceneApi | None = None,
        cameras: Callable[[], Iterable[viser.ClientHandle]] | None = None,
        presets: Callable[[viser.ClientHandle], str] | None = None,
    ) -> None:
        self.server = server
        self.shared = scene is None
        scene = server.scene if scene is None else scene
        self._cameras = cameras if cameras is not None else lambda: server.get_clients().values()
        if self.shared:
            scene.set_up_direction("+z")
            # Shadows and image-based lighting cost most of a frame in a software-rendered browser (a laptop
            # without GPU, or CI): a hemisphere light and a key light without shadows look as good here.
            scene.configure_default_lights(enabled=True, cast_shadow=False)
            scene.configure_environment_map(None)
            scene.add_light_hemisphere(
                "/lights/sky", sky_color=(200, 210, 230), ground_color=(40, 40, 48), intensity=1.4
            )
        self._presets = presets if presets is not None else lambda _client: CAMERA_PRESETS[0]
        self._arrow: tuple[np.ndarray, np.ndarray] | None = None  # quad (m), force (N) last drawn
        self._flight = -1
        self._layout: tuple[Vec3, Vec3, float] | None = None
        self._eps: tuple[float, float, float] | None = None
        self._last_quad = np.zeros(3)
        self._next_trail = 0.0
        self._center = np.zeros(3)
        self.quad_trail = Trail()
        self.payload_trail = Trail()
        self.grid = scene.add_grid(
            "/ground",
            width=GROUND_SIZE,
            height=GROUND_SIZE,
            cell_size=0.5,
            section_size=1.0,
            cell_color=CELL_COLOR,
            section_color=SECTION_COLOR,
            plane_opacity=0.0,
            shadow_opacity=0.0,
            fade_distance=30.0,
        )
        self.floor = scene.add_box(
            "/floor", color=FLOOR_COLOR, dimensions=(GROUND_SIZE, GROUND_SIZE, 0.01), opacity=0.6,
            cast_shadow=False, receive_shadow=False, visible=False,
        )  # fmt: skip
        self._floor_z: float | None = None
        self._cable_l = math.nan
        self._slack = False
        self.target = scene.add_icosphere("/target/point", radius=0.035, color=TARGET_COLOR, subdivisions=2)
        self.target_axes = scene.add_frame(
            "/target/axes", axes_length=0.18, axes_radius=0.006, origin_radius=0.0
        )
        self.barrier_edges = scene.add_line_segments(
            "/target/barrier", points=box_edges((1.0, 1.0, 1.0)), colors=BARRIER_EDGE, thickness=0.006
        )
        self.start_marker = scene.add_icosphere("/start", radius=0.03, color=(120, 124, 132), subdivisions=2)
        self.quad = scene.add_frame("/quad", show_axes=False)
        self._build_quadrotor(scene)
        self.cable = scene.add_line_segments(
            "/cable", points=np.zeros((1, 2, 3), np.float32), colors=CABLE_COLOR, thickness=0.008
        )
        self.payload = scene.add_icosphere("/payload", radius=0.06, color=PAYLOAD_COLOR, subdivisions=2)
        self.quad_trail_node = scene.add_line_segments(
            "/trails/quad", points=np.zeros((1, 2, 3), np.float32), colors=QUAD_TRAIL, thickness=0.012
        )
        self.payload_trail_node = scene.add_line_segments(
            "/trails/payload", points=np.zeros((1, 2, 3), np.float32), colors=PAYLOAD_TRAIL, thickness=0.012
        )
        self.force_arrow = scene.add_arrows(
            "/force",
            points=np.zeros((1, 2, 3), np.float32),
            colors=FORCE_COLOR,
            shaft_radius=0.008,
            head_radius=0.022,
            head_length=0.06,
        )
        self.show_force = True
        self._nodes: tuple[viser.SceneNodeHandle, ...] = (
            self.grid, self.floor, self.target, self.target_axes, self.barrier_edges, self.start_marker, self.quad,
            self.cable, self.payload, self.quad_trail_node, self.payload_trail_node, self.force_arrow,
        )  # fmt: skip

    def remove(self) -> None:
        """Remove this view's nodes (a client's view: that browser shows the server's nodes again)."""
        for node in self._nodes:
            node.remove()  # the quadrotor's parts go with ``/quad``

    def _build_quadrotor(self, scene: viser.SceneApi) -> None:
        scene.add_box("/quad/body", color=QUAD_COLOR, dimensions=(0.14, 0.14, 0.05))
        for i, angle in enumerate((45.0, -45.0)):
            half = math.radians(angle) / 2.0
            scene.add_box(
                f"/quad/arm{i}",
                color=ARM_COLOR,
                dimensions=(2.0 * ARM, 0.022, 0.016),
                wxyz=(math.cos(half), 0.0, 0.0, math.sin(half)),
            )
        d = ARM / math.sqrt(2.0)
        for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            color = FRONT_ROTOR if sx > 0 else REAR_ROTOR
            scene.add_cylinder(
                f"/quad/rotor{i}",
                radius=0.095,
                height=0.006,
                color=color,
                radial_segments=24,
                position=(sx * d, sy * d, 0.022),
                cast_shadow=False,
            )
            scene.add_cylinder(
                f"/quad/hub{i}",
                radius=0.014,
                height=0.03,
                color=(40, 42, 48),
                radial_segments=10,
                position=(sx * d, sy * d, 0.01),
                cast_shadow=False,
            )

    # ------------------------------------------------------------------------------------------------
    def apply_camera(self, clients: Iterable[viser.ClientHandle], quad: np.ndarray | None = None) -> None:
        """Put each client's camera at its own preset."""
        q = self._last_quad if quad is None else quad
        for client in clients:
            position, look_at = camera_pose(self._presets(client), self._center, q)
            with client.atomic():
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position = tuple(position)
                client.camera.look_at = tuple(look_at)

    def _layout_changed(self, start: Vec3, target: Vec3, cable: float) -> None:
        layout = (start, target, cable)
        if layout == self._layout:
            return
        self._layout = layout
        self._center = scene_center(start, target, cable)
        ground = ground_height(*layout) if self._floor_z is None else self._floor_z
        self.grid.position = (float(self._center[0]), float(self._center[1]), ground)
        self.floor.position = (float(self._center[0]), float(self._center[1]), ground - 0.006)
        self.target.position = target
        self.target_axes.position = target
        self.barrier_edges.position = target
        self.start_marker.position = start
        if self.shared:
            self.server.initial_camera.position = tuple(
                camera_pose("overview", self._center, self._center)[0]
            )
            self.server.initial_camera.look_at = tuple(self._center)
        self.apply_camera(c for c in self._cameras() if self._presets(c) != "follow")

    def render(self, view: SessionView, samples: Sequence[SampleView]) -> None:
        """Update every node from ``view`` and the new ``samples``; call inside ``server.atomic()``."""
        cable = view.plant.l if view.plant is not None else 1.0
        self._set_floor(view.ground_z)
        self._cable_l, self._slack = cable, view.cable_slack
        self._layout_changed(view.start, view.target, cable)
        g = view.gains
        self._set_barrier((g.eps_x, g.eps_y, g.eps_z))
        if view.flight != self._flight:
            self._flight = view.flight
            self.quad_trail.clear()
            self.payload_trail.clear()
        for s in samples:
            if s.flight != self._flight:
                continue
            self.quad_trail.add(s.t, (s.x, s.y, s.z))
            self.payload_trail.add(s.t, (s.p_x, s.p_y, s.p_z))
        m_p = view.plant.m_p if view.plant is not None else None
        self._draw(view.q[:3], view.payload, view.force, view.phase != "ready", m_p)
        now = time.monotonic()
        if now >= self._next_trail:
            self._next_trail = now + 1.0 / TRAIL_RATE
            self._render_trail(self.quad_trail.points(), self.quad_trail_node, QUAD_TRAIL)
            self._render_trail(self.payload_trail.points(), self.payload_trail_node, PAYLOAD_TRAIL)

    def show(self, pose: ScenePose, trails: bool = True) -> None:
        """Draw a recorded instant (playback) instead of the loop's state; call inside ``server.atomic()``.
        ``trails``: send the trails too (they are the heavy part). The next ``render`` starts the live trails
        afresh."""
        self._flight = -1
        self.quad_trail.clear()
        self.payload_trail.clear()
        self._cable_l, self._slack = pose.cable, False
        self._layout_changed(pose.start, pose.target, pose.cable)
        self._set_barrier(pose.eps)
        self._draw(pose.quad, pose.payload, pose.force, True, pose.m_p)
        if trails:
            self._render_trail(pose.quad_trail, self.quad_trail_node, QUAD_TRAIL)
            self._render_trail(pose.payload_trail, self.payload_trail_node, PAYLOAD_TRAIL)

    def _set_floor(self, ground_z: float | None) -> None:
        """The floor (m, world z; None: none, the ground grid drawn below the lowest hanging payload)."""
        if ground_z == self._floor_z:
            return
        self._floor_z = ground_z
        self._layout = None  # the grid moves with it
        self.floor.visible = ground_z is not None

    def _set_barrier(self, eps: tuple[float, float, float]) -> None:
        if eps != self._eps:
            self._eps = eps
            self.barrier_edges.points = box_edges((2.0 * eps[0], 2.0 * eps[1], 2.0 * eps[2]))

    def _draw(
        self, q: Sequence[float], p: Sequence[float], force: Sequence[float], flying: bool, m_p: float | None
    ) -> None:
        """Quad (m), payload (m) and force arrow (N) at one instant; ``flying`` False: level, no arrow."""
        quad = np.array(q[:3], dtype=float)
        payload = np.array(p, dtype=float)
        self.quad.position = tuple(quad)
        self.quad.wxyz = thrust_attitude(force) if flying else (1.0, 0.0, 0.0, 0.0)
        if np.all(np.isfinite(payload)):
            self.payload.position = tuple(payload)
            chord = float(np.linalg.norm(payload - quad))
            slack = self._slack or chord < SLACK_FRACTION * self._cable_l
            self.cable.points = cable_points(quad, payload, self._cable_l, slack, self._floor_z)
            self.payload.visible = True
        else:
            self.payload.visible = False
        if m_p is not None:
            radius = 0.06 * (m_p / 0.0761) ** (1.0 / 3.0)
            self.payload.radius = float(min(max(radius, 0.03), 0.2))
        f = np.asarray(force, dtype=float)
        self._arrow = (quad, f) if flying and bool(np.all(np.isfinite(f))) else None
        self._draw_arrow()
        self._follow(quad)
        self._last_quad = quad

    def set_show_force(self, show: bool) -> None:
        """Show or hide the force arrow now (a paused playback draws no new instant); publisher only."""
        self.show_force = show
        self._draw_arrow()

    def _draw_arrow(self) -> None:
        show = self.show_force and self._arrow is not None
        self.force_arrow.visible = show
        if show and self._arrow is not None:
            quad, f = self._arrow
            self.force_arrow.points = np.array([[quad, quad + FORCE_SCALE * f]], dtype=np.float32)

    def _follow(self, quad: np.ndarray) -> None:
        """Keep the cameras of the browsers on ``follow`` looking at the quadrotor (m), at the orbit offset
        each browser has now. Anchored to the quad, not moved by its steps: a browser's echo of an older
        camera pose (it reports its camera asynchronously) costs no step, and a slow drift is followed."""
        for client in self._cameras():
            if self._presets(client) != "follow":
                continue
            cam = client.camera
            look = np.asarray(cam.look_at, dtype=float)
            if float(np.linalg.norm(look - quad)) <= 1e-3:
                continue
            offset = np.asarray(cam.position, dtype=float) - look
            with client.atomic():
                cam.position = tuple(quad + offset)
                cam.look_at = tuple(quad)

    def _render_trail(
        self, pts: np.ndarray, node: viser.LineSegmentsHandle, color: tuple[int, int, int]
    ) -> None:
        seg = trail_segments(pts)
        if len(seg) == 0:
            node.visible = False
            return
        node.visible = True
        node.points = seg
        node.colors = fade_colors(len(seg), color)
