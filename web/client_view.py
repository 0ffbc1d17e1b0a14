"""Each browser's own view: its camera preset and whether it draws the force arrow.

The flight and the gains are shared (every browser sees and flies the same loop); how a browser looks at it
is its own. Every browser that connects gets its own ``Camera`` dropdown and ``Force arrow`` checkbox
(viser's client-scoped widgets, placed inside the shared Flight tab), and one browser's choice never moves
another's camera or hides another's arrow.

The camera: ``SceneView`` asks ``preset(client)`` for each browser it moves, so a preset, ``follow`` above
all, applies to that browser only. The force arrow: the live arrow is one node of the server's scene; a
browser that hides it gets a hidden client-scoped node of the same name (``/force``), which shadows the
server's in that browser only (viser's per-client scope); showing it again removes the shadow, and the
browser draws the server's live arrow again. A browser playing a flight back has a scene of its own
(``web.client_playback``), whose arrow it shows or hides itself: no shadow there.

Threads: viser's callbacks set a browser's choice under ``_lock`` (and move its camera at once, through
``on_preset``); the shadows are added and removed by the dashboard's publisher only (``sync``, ``release``),
so they never race the playback scenes, which the publisher also builds.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any

import viser

from web.scene import CAMERA_PRESETS

FORCE_NODE = "/force"


@dataclass(slots=True)
class _View:
    """One browser's choices and its widgets; ``shadow`` (publisher only) hides the server's arrow there."""

    client: viser.ClientHandle
    camera: viser.GuiDropdownHandle[str]
    arrow: viser.GuiCheckboxHandle
    preset: str = CAMERA_PRESETS[0]
    show_force: bool = True
    shadow: viser.SceneNodeHandle | None = None


class ClientViews:
    """The per-browser view settings of a dashboard. ``container``: the GUI container the widgets go into
    (the Flight tab) at ``order``; ``on_preset(client)``: move that browser's camera to its new preset."""

    def __init__(
        self,
        container: AbstractContextManager[Any],
        order: float,
        on_preset: Callable[[viser.ClientHandle], None],
    ) -> None:
        self._container = container
        self._order = order
        self._on_preset = on_preset
        self._lock = threading.Lock()
        self._views: dict[int, _View] = {}

    def connect(self, client: viser.ClientHandle) -> None:
        """Build ``client``'s widgets (viser's connect callback)."""
        gui = client.gui
        with self._container:  # the browser's own widgets, inside the shared tab
            camera = gui.add_dropdown(
                "Camera", CAMERA_PRESETS, initial_value=CAMERA_PRESETS[0], order=self._order
            )
            arrow = gui.add_checkbox(
                "Force arrow", True, hint="commanded force, 0.04 m per N", order=self._order + 0.01
            )
        view = _View(client, camera, arrow)
        with self._lock:
            self._views[client.client_id] = view

        @camera.on_update
        def _(_event: viser.GuiEvent[Any]) -> None:
            preset = camera.value
            if preset not in CAMERA_PRESETS:
                return
            with self._lock:
                view.preset = preset
            self._on_preset(client)

        @arrow.on_update
        def _(_event: viser.GuiEvent[Any]) -> None:
            with self._lock:
                view.show_force = bool(arrow.value)

    def disconnect(self, client: viser.ClientHandle) -> None:
        """Forget ``client`` (its widgets and scene nodes go with its connection)."""
        with self._lock:
            self._views.pop(client.client_id, None)

    def preset(self, client: viser.ClientHandle) -> str:
        """``client``'s camera preset (``overview`` for a browser not, or no longer, connected)."""
        with self._lock:
            view = self._views.get(client.client_id)
            return view.preset if view is not None else CAMERA_PRESETS[0]

    def show_force(self, client_id: int) -> bool:
        """Whether the browser ``client_id`` draws the force arrow."""
        with self._lock:
            view = self._views.get(client_id)
            return view.show_force if view is not None else True

    def _all(self) -> list[_View]:
        with self._lock:
            return list(self._views.values())

    def sync(self, own_scene: set[int]) -> None:
        """Publisher: shadow the server's arrow in each browser that hides it, and stop shadowing it where it
        is shown again; not in the browsers in ``own_scene`` (ids of those drawing a scene of their own)."""
        for view in self._all():
            cid = view.client.client_id
            with self._lock:
                hide = not view.show_force and cid not in own_scene
            if hide and view.shadow is None:
                with view.client.atomic():  # one message to that browser only
                    view.shadow = view.client.scene.add_frame(FORCE_NODE, show_axes=False, visible=False)
            elif not hide and view.shadow is not None:
                with view.client.atomic():
                    view.shadow.remove()
                view.shadow = None

    def release(self, client_id: int) -> None:
        """Publisher: remove the browser's shadow before a scene of its own takes the node's name."""
        with self._lock:
            view = self._views.get(client_id)
        if view is not None and view.shadow is not None:
            view.shadow.remove()
            view.shadow = None
