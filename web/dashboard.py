"""The operator dashboard: a viser page with the 3D scene, the Flight / Gains / Plant panels and live plots.

``Dashboard(server, operator, ...)`` builds the page; ``start()`` runs its publisher thread, which at
``FRAME_RATE`` Hz takes the loop's latest snapshot and new plot samples and updates the scene and the plots
inside one ``server.atomic()`` block (panels and status at ``PANEL_RATE`` Hz; the status's slack latch looks
at every frame). The publisher only reads what the loop published; the widgets' callbacks only post to the
``Operator``. The flight's state lives on the server, so every browser sees the same flight and gains and a
reload restores them. How a browser looks is its own: its camera preset and force arrow
(``web.client_view``), and its Library tab (``web.client_playback``): a flight it plays back shows in its
own 3D view only.

Viewers and operators: every browser sees the flight; the flying controls are guarded by ``gate``
(``web.operator_gate.OperatorGate``). In operator mode each browser gets its own ``Operator token`` field
(``OperatorLogin``) and stays a viewer until it signs in; every panel registers its controls through
``gate.guard``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

import viser

from core.params import as_dict
from core.scenarios import Scenario, case
from web.autopilot_panel import AutopilotPanel
from web.client_playback import ClientPlaybacks
from web.client_view import ClientViews
from web.conditions_view import ConditionsView
from web.flight_panel import FlightPanel, StatusBar
from web.library_panel import LibraryPanel
from web.live_panel import LiveControls
from web.mission_panel import MissionFile, MissionPanel, StepTestPanel
from web.operator_gate import OperatorGate, OperatorLogin
from web.plots import LivePlots
from web.ports import Library, Operator
from web.review import ReviewPanel
from web.scene import CAMERA_PRESETS, SceneView
from web.style import BRAND, PAGE_CSS
from web.tuning import GainsPanel, PlantPanel

#: Scene and plot updates per second.
FRAME_RATE = 30.0
#: Panel, status and slider updates per second.
PANEL_RATE = 10.0
MAIN_WIDTH = 430
PLOTS_WIDTH = 470


class Dashboard:
    """The page and its publisher thread. ``controllers`` and ``speeds`` are the names the loop accepts;
    ``initial`` is the flight the loop has prepared (shown in the Flight panel). ``simulated``: the loop
    flies the simulated plant (False: a live vehicle; no Plant tab, KILL and Confirm instead of the kick);
    ``autopilot``: a MAVLink link is configured (the Autopilot panel, wired to the operator's arm, disarm
    and kill). ``gate``: who may fly (default: every browser, as on loopback without a token file).
    ``library``: the flight library (a Library tab per browser plays flights back in that browser's 3D view;
    Re-fly is guarded)."""

    def __init__(
        self,
        server: viser.ViserServer,
        operator: Operator,
        controllers: Sequence[str],
        speeds: Sequence[str],
        initial: Scenario | None = None,
        frame_rate: float = FRAME_RATE,
        simulated: bool = True,
        autopilot: bool = False,
        gate: OperatorGate | None = None,
        library: Library | None = None,
    ) -> None:
        self.server = server
        self.operator = operator
        self.gate = gate if gate is not None else OperatorGate.open()
        self.frame_rate = frame_rate
        self.frames = 0
        self.plot_updates = 0
        self.publish_seconds: list[float] = []
        gui = server.gui
        gui.configure_theme(
            dark_mode=True, control_width="large", show_share_button=False, brand_color=BRAND, show_logo=False
        )
        gui.set_panel_label("swingfree  ground station")
        gui.main_panel.dock_left()
        gui.main_panel.set_width(MAIN_WIDTH)
        gui.add_html(PAGE_CSS)
        self.playbacks: ClientPlaybacks | None = None
        self.views: ClientViews | None = None
        self.scene = SceneView(server, cameras=self._live_clients, presets=self._preset)
        self.status = StatusBar(server)
        # Each browser's own sign-in folder, just below the status (before the tabs).
        self.login = OperatorLogin(server, self.gate, order=self.status.message.order + 0.5)
        tabs = gui.add_tab_group()
        flight_tab = tabs.add_tab("Flight", viser.Icon.DRONE)
        with flight_tab:
            self.flight = FlightPanel(
                server,
                operator,
                controllers,
                speeds,
                initial=initial if initial is not None else case(1),
                on_refused=self._refused,
                gate=self.gate,
            )
            self.live = LiveControls(server, operator, self.gate)
            self.mission = MissionPanel(server, operator, self.gate, self._refused)
            self.autopilot = (
                AutopilotPanel(
                    server,
                    on_arm=operator.arm,
                    on_disarm=operator.disarm,
                    on_kill=operator.kill,
                    gate=self.gate,
                )
                if autopilot
                else None
            )
            with gui.add_folder("After the flight", expand_by_default=True):
                self.review = ReviewPanel(server)
        views = ClientViews(flight_tab, self.flight.view_order, self._apply_preset)
        self.views = views
        self.plots_panel = gui.add_panel()
        with self.plots_panel.add_tab("Live plots (last 20 s)", viser.Icon.CHART_LINE):
            self.plots = LivePlots(server)
        with self.plots_panel.add_tab("Gain conditions", viser.Icon.MATH_FUNCTION):
            self.conditions = ConditionsView(server)
        with tabs.add_tab("Gains", viser.Icon.ADJUSTMENTS):
            self.gains = GainsPanel(server, operator, self._refused, self.conditions, self.gate)
            self.mission_file = MissionFile(server, operator, self.gate, self._refused)
            self.step_test = StepTestPanel(server, operator, self.gate)
        self.plant: PlantPanel | None = None
        if simulated:
            with tabs.add_tab("Plant", viser.Icon.SCALE):
                self.plant = PlantPanel(server, operator, self._refused, self.gate)
        if library is not None:
            library_tab = tabs.add_tab("Library", viser.Icon.BOOKS)

            def make_panel(client: viser.ClientHandle) -> LibraryPanel:
                with library_tab:  # the browser's own widgets, inside the shared tab
                    return LibraryPanel(
                        server, library, lambda: as_dict(operator.snapshot().gains), self.gate.guard, client
                    )

            self.playbacks = ClientPlaybacks(server, make_panel, self.scene, views)
        self.plots_panel.dock_right()
        self.plots_panel.set_width(PLOTS_WIDTH)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self.views is not None:
            self.views.connect(client)
        self.scene.apply_camera([client])
        if self.playbacks is not None:
            self.playbacks.connect(client)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        if self.views is not None:
            self.views.disconnect(client)
        if self.playbacks is not None:
            self.playbacks.disconnect(client)

    def _live_clients(self) -> list[viser.ClientHandle]:
        """The browsers that show the live view (not playing a flight back)."""
        if self.playbacks is None:
            return list(self.server.get_clients().values())
        return self.playbacks.live_clients()

    def _preset(self, client: viser.ClientHandle) -> str:
        return self.views.preset(client) if self.views is not None else CAMERA_PRESETS[0]

    def _apply_preset(self, client: viser.ClientHandle) -> None:
        """``client`` chose a camera preset: move its camera in the view it shows (live or its playback)."""
        own = self.playbacks.view(client.client_id) if self.playbacks is not None else None
        (own if own is not None else self.scene).apply_camera([client])

    def _refused(self, message: str, client: viser.ClientHandle | None) -> None:
        self.status.show(message)
        if client is not None:
            client.add_notification("Value refused", message, color="red", auto_close_seconds=6.0)

    # ------------------------------------------------------------------------------------------------
    def start(self) -> Dashboard:
        """Run the publisher thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="dashboard-publisher", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.gains.close()

    def publish(self, panels: bool = True) -> None:
        """One frame: scene and plots from what the loop published; panels too if ``panels``."""
        view = self.operator.snapshot()
        samples = self.operator.drain_samples()
        self.status.observe(view)  # every frame: a short slack interval is latched between panel renders
        # GUI first, in a batch of its own: the browser applies a batch without 3D content at once, while a
        # batch with scene updates waits for the next rendered frame (slow in a software-rendered browser).
        with self.server.atomic():
            if self.plots.render(samples, view.flight):
                self.plot_updates += 1
            if panels:
                self.status.render(view)
                self.flight.render(view)
                self.gains.render(view)
                if self.plant is not None:
                    self.plant.render(view)
                if self.live is not None:
                    self.live.render(view)
                self.mission.render(view)
                self.step_test.render(view)
                if self.autopilot is not None:
                    self.autopilot.update(view.autopilot)
                self.review.render(view)
                if self.playbacks is not None:
                    self.playbacks.render(view.last.flight if view.last is not None else None)
        self.server.flush()
        with self.server.atomic():
            self.scene.render(view, samples)
        # A browser playing a flight back draws it into its own scene, which shadows the live one there only.
        if self.playbacks is not None:
            self.playbacks.draw()
        if self.views is not None:
            self.views.sync(self.playbacks.own_scenes() if self.playbacks is not None else set())
        self.frames += 1

    def _run(self) -> None:
        period = 1.0 / self.frame_rate
        every = max(1, round(self.frame_rate / PANEL_RATE))
        next_frame = time.monotonic()
        n = 0
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.publish(panels=n % every == 0)
            except Exception as exc:  # a rendering bug must not freeze the page; say it once per second
                if n % int(self.frame_rate) == 0:
                    print(f"swingfree dashboard: {type(exc).__name__}: {exc}", flush=True)
            n += 1
            spent = time.monotonic() - t0
            if len(self.publish_seconds) < 100_000:
                self.publish_seconds.append(spent)
            next_frame += period
            delay = next_frame - time.monotonic()
            if delay < -period:  # fell behind (a slow machine): skip frames rather than burst
                next_frame = time.monotonic()
                delay = 0.0
            self._stop.wait(max(delay, 0.0))
