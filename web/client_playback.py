"""Playback per browser: each browser's own Library tab and, while it plays a flight back, its own 3D view.

Every browser that connects gets a ``LibraryPanel`` of its own (viser's client-scoped widgets, inside the
shared Library tab): its flight choice, time slider, Play / Pause and charts are its alone. Opening a flight
adds a ``SceneView`` on that browser's ``client.scene``: nodes named like the live ones, which shadow the
live nodes in that browser only, so every other browser keeps the live view and the loop is never touched.
``Back to live`` removes them; the browser then shows the server's live nodes again, in their latest state,
and gets the live camera back. The camera preset and the force arrow of a browser's playback are that
browser's own choices (``web.client_view``).

Threads: viser's connect and disconnect callbacks and the dashboard's publisher share the table of browsers
under ``_lock``; only the publisher calls ``render`` and ``draw`` (and so creates and removes the views).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import viser

from web.client_view import ClientViews
from web.library_panel import LibraryPanel
from web.scene import SceneView


@dataclass(slots=True)
class _Browser:
    """One connected browser: its panel and, while it plays a flight back, its own scene (publisher only)."""

    client: viser.ClientHandle
    panel: LibraryPanel
    view: SceneView | None = None


class ClientPlaybacks:
    """The per-browser Library panels of a dashboard. ``make_panel(client)`` builds a browser's panel (in the
    Library tab); ``live`` is the shared live view, whose camera a browser gets back after playback;
    ``views``: each browser's camera preset and force arrow."""

    def __init__(
        self,
        server: viser.ViserServer,
        make_panel: Callable[[viser.ClientHandle], LibraryPanel],
        live: SceneView,
        views: ClientViews,
    ) -> None:
        self.server = server
        self.live = live
        self.views = views
        self._make_panel = make_panel
        self._lock = threading.Lock()
        self._browsers: dict[int, _Browser] = {}

    def connect(self, client: viser.ClientHandle) -> LibraryPanel:
        """Build ``client``'s panel (viser's connect callback)."""
        panel = self._make_panel(client)
        with self._lock:
            self._browsers[client.client_id] = _Browser(client, panel)
        return panel

    def disconnect(self, client: viser.ClientHandle) -> None:
        """Forget ``client`` (its widgets and scene nodes go with its connection)."""
        with self._lock:
            self._browsers.pop(client.client_id, None)

    def _all(self) -> list[_Browser]:
        with self._lock:
            return list(self._browsers.values())

    def panel(self, client_id: int) -> LibraryPanel | None:
        with self._lock:
            browser = self._browsers.get(client_id)
        return browser.panel if browser is not None else None

    def playing(self) -> set[int]:
        """Ids of the browsers that have a flight open."""
        return {b.client.client_id for b in self._all() if b.panel.active}

    def view(self, client_id: int) -> SceneView | None:
        """The scene of its own that the browser ``client_id`` draws its playback into (None: live)."""
        with self._lock:
            browser = self._browsers.get(client_id)
        return browser.view if browser is not None else None

    def own_scenes(self) -> set[int]:
        """Ids of the browsers that draw a scene of their own (publisher)."""
        return {b.client.client_id for b in self._all() if b.view is not None}

    def live_clients(self) -> list[viser.ClientHandle]:
        """The connected browsers that show the live view (whose cameras the live view moves)."""
        playing = self.playing()
        return [c for cid, c in self.server.get_clients().items() if cid not in playing]

    def render(self, last_flight: int | None) -> None:
        """Panel sync of every browser (publisher, panel rate); ``last_flight``: the last saved flight."""
        for b in self._all():
            b.panel.render(last_flight)

    def draw(self) -> None:
        """Each browser's playback frame (publisher): its recorded instant into its own scene while a flight
        is open; its own scene removed once it went back to live."""
        for b in self._all():
            pose = b.panel.step()
            client = b.client
            if b.panel.active:
                show_force = self.views.show_force(client.client_id)
                if b.view is None:
                    self.views.release(client.client_id)  # its own arrow takes the name of the shadow
                    b.view = SceneView(
                        self.server,
                        scene=client.scene,
                        cameras=lambda c=client: [c],
                        presets=self.views.preset,
                    )
                    b.view.show_force = show_force
                elif b.view.show_force != show_force:
                    with client.atomic():
                        b.view.set_show_force(show_force)
                if pose is not None:
                    with client.atomic():
                        b.view.show(*pose)
            elif b.view is not None:
                with client.atomic():
                    b.view.remove()
                b.view = None
                self.live.apply_camera([client])
