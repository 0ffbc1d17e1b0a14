"""The Library tab: the flight library as a table, and 3D playback of one flight.

The table lists every flight of the ``Library`` port (date, scenario, controller, source, duration, ``T_a``
per axis in s) with each re-flown flight under its original. Opening a flight loads it in a worker thread
(never in the publisher) and switches the 3D view to it (with ``client``: that browser's view only, see
``web.client_playback``; other browsers keep theirs): a time slider with the log's events as marks,
Play / Pause, a speed, the trail, and charts of the whole flight with a cursor at the slider's time. The
loop keeps flying and recording meanwhile; ``Back to live`` returns the 3D view to it. ``Re-fly with
current gains`` (an operator action, behind the ``guard``) runs the counterfactual replay of the flight with
the gains the loop uses now, and opens the new flight with both flights' paths overlaid.

Threads: viser callbacks and the workers only swap the immutable ``PlaybackLog`` / ``PlayerState`` under
``_lock``; the dashboard's publisher calls ``step`` (what the scene draws) and ``render`` (panel sync).
"""

from __future__ import annotations

import html
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import viser
from viser._messages import GuiSliderMark

from web.playback import (
    SPEEDS,
    PlaybackLog,
    PlayerState,
    advance,
    decimate,
    event_marks,
    events_until,
    play,
    playback_log,
    pose_at,
    seek,
)
from web.plots import GX_COLOR, GY_COLOR, X_COLOR, Y_COLOR, Z_COLOR, _axes, _series, legend_html
from web.ports import FlightRow, Library
from web.scene import ScenePose
from web.style import num

GuiCallback = Callable[[viser.GuiEvent[Any]], Any]
#: ``guard(action, callback) -> callback``: the operator check of ``web.operator_gate`` (identity: none).
Guard = Callable[[str, GuiCallback], GuiCallback]
AXIS_NAMES = ("x", "y", "z", "gamma_x", "gamma_y")
AXIS_HEADS = ("x", "y", "z", "&gamma;<sub>x</sub>", "&gamma;<sub>y</sub>")
REPLAY_MARK = "\u21b3 "
NO_EVENT = "(jump to an event)"
#: Points per chart series; the trail is sent at most this often while playing (s).
CHART_POINTS = 600
TRAIL_PERIOD = 0.1
PATH_POINTS = 1500
ORIGINAL_PATH = (150, 156, 168)
REPLAY_PATH = (90, 170, 255)


def no_guard(action: str, callback: GuiCallback) -> GuiCallback:
    return callback


def grouped(rows: Sequence[FlightRow]) -> list[tuple[FlightRow, bool]]:
    """Rows in time order with each replay right under its original: ``(row, is_replay)``. A replay whose
    original is not in the library stands on its own."""
    names = {r.folder.name for r in rows}
    children: dict[str, list[FlightRow]] = {}
    for r in rows:
        if r.replay_of and r.replay_of in names:
            children.setdefault(r.replay_of, []).append(r)
    out: list[tuple[FlightRow, bool]] = []
    for r in rows:
        if r.replay_of and r.replay_of in names:
            continue
        out.append((r, False))
        out += [(c, True) for c in children.get(r.folder.name, [])]
    return out


def option_name(row: FlightRow, replay: bool) -> str:
    return (REPLAY_MARK if replay else "") + row.folder.name


def library_html(rows: Sequence[tuple[FlightRow, bool]], selected: str | None = None) -> str:
    """The table of flights (``T_a`` in s; n.s.: not settled)."""
    if not rows:
        return (
            '<div class="sf-note" data-testid="library-empty">No flights in the library yet: fly one (Flight '
            "tab, or <code>swingfree fly</code>) and Refresh.</div>"
        )
    head = "".join(f"<th>{h}</th>" for h in AXIS_HEADS)
    body = []
    for row, replay in rows:
        date = (row.started_at or "")[:16].replace("T", " ")
        what = " ".join(html.escape(v or "?") for v in (row.scenario, row.controller, row.source))
        cells = "".join(
            "<td>n.s.</td>" if row.T_a.get(a) is None else f"<td>{num(row.T_a.get(a), 2)}</td>"
            for a in AXIS_NAMES
        )
        mark = "&#8627; re-flown " if replay else ""
        style = ' style="background:rgba(56,132,255,0.15)"' if row.folder.name == selected else ""
        status = (
            "" if row.status == "ok" else f' <span style="color:#f5a524">{html.escape(row.status)}</span>'
        )
        body.append(
            f'<tr data-folder="{html.escape(row.folder.name)}" data-replay="{int(replay)}"{style}>'
            f'<td title="{html.escape(row.folder.name)}">{mark}{html.escape(date)}<br>'
            f'<span class="k">{what} &middot; {num(row.duration, 1)} s</span>{status}</td>{cells}</tr>'
        )
    return (
        '<table class="sf-table" data-testid="library-table"><thead><tr><th>flight</th>'
        f"{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
        '<div class="sf-note">T<sub>a</sub> per axis in s, from the metrics window\'s t<sub>0</sub> '
        "(n.s.: not settled).</div>"
    )


def cursor_axis(t: float) -> dict[str, Any]:
    """An x axis without labels whose one grid line is at flight time ``t`` (s): the playback cursor."""
    return {
        "scale": "x",
        "side": 2,
        "size": 0,
        "gap": 0,
        "stroke": "rgba(0,0,0,0)",
        "splits": (t,),
        "grid": {"show": True, "stroke": "rgba(255,255,255,0.85)", "width": 1.5},
        "ticks": {"show": False},
    }


class LibraryPanel:
    """The Library tab's widgets, in the current GUI container. ``gains()`` gives the gains the loop flies
    now (for Re-fly); ``guard`` wraps operator actions. ``client``: the widgets and the overlay are that
    browser's own (viser's per-client scope), so its playback is its alone; None: the server's, shared."""

    def __init__(
        self,
        server: viser.ViserServer,
        library: Library,
        gains: Callable[[], Mapping[str, float]],
        guard: Guard = no_guard,
        client: viser.ClientHandle | None = None,
    ) -> None:
        self.server = server
        self.client = client
        self.library = library
        self._gains = gains
        self._guard = guard
        self._lock = threading.Lock()
        self._rows: list[tuple[FlightRow, bool]] = []
        self._log: PlaybackLog | None = None
        self._state: PlayerState | None = None
        self._shown: tuple[int, PlayerState] | None = None  # (id of the log, state) last drawn
        self._synced: PlayerState | None = None
        self._last_wall = time.monotonic()
        self._last_trail = 0.0
        self._last_flight: int | None = None
        self._busy = False
        self.loads = 0
        gui = client.gui if client is not None else server.gui
        scene = client.scene if client is not None else server.scene
        self.table = gui.add_html(library_html([]))
        # The options change with the library: a dropdown of str, not of its first literal (viser infers that).
        none: tuple[str, ...] = ("(none)",)
        self.choice = cast(
            "viser.GuiDropdownHandle[str]", gui.add_dropdown("Flight", none, initial_value=none[0])
        )
        self.open_button = gui.add_button("Open", icon=viser.Icon.PLAYER_PLAY)
        self.open_button.on_click(self._on_open)
        self.refresh_button = gui.add_button("Refresh", icon=viser.Icon.REFRESH, color="gray")
        self.refresh_button.on_click(lambda _: self.refresh())
        self.message = gui.add_html("")
        self.playback = gui.add_folder("Playback", expand_by_default=True, visible=False)
        with self.playback:
            self.header = gui.add_html("")
            self.time = gui.add_slider("Time (s)", 0.0, 1.0, 0.01, 0.0)
            self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.pause_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, color="gray")
            self.speed = gui.add_dropdown("Speed", tuple(f"{s:g}x" for s in SPEEDS), initial_value="1x")
            jumps: tuple[str, ...] = (NO_EVENT,)
            self.jump = cast(
                "viser.GuiDropdownHandle[str]", gui.add_dropdown("Events", jumps, initial_value=jumps[0])
            )
            self.events = gui.add_html("")
            self.live_button = gui.add_button("Back to live", icon=viser.Icon.LIVE_VIEW)
            self.refly_button = gui.add_button(
                "Re-fly with current gains", icon=viser.Icon.REPEAT, color="gray"
            )
            gui.add_html(
                legend_html(
                    [
                        ("e<sub>x</sub>", X_COLOR, False),
                        ("e<sub>y</sub>", Y_COLOR, False),
                        ("e<sub>z</sub>", Z_COLOR, False),
                    ]
                )
            )
            z = np.zeros(2)
            self.error_chart = gui.add_uplot(
                (np.array([0.0, 1.0]), z, z, z),
                (
                    {"label": "t (s)"},
                    _series("e_x", X_COLOR),
                    _series("e_y", Y_COLOR),
                    _series("e_z", Z_COLOR),
                ),
                title="Position error (m)",
                scales={"x": {"time": False}},
                axes=(*_axes("m"), cursor_axis(0.0)),  # type: ignore[arg-type]
                legend={"show": False},
                height=130,
            )
            self.swing_chart = gui.add_uplot(
                (np.array([0.0, 1.0]), z, z),
                ({"label": "t (s)"}, _series("gamma_x", GX_COLOR), _series("gamma_y", GY_COLOR)),
                title="Swing angles (deg)",
                scales={"x": {"time": False}},
                axes=(*_axes("deg"), cursor_axis(0.0)),  # type: ignore[arg-type]
                legend={"show": False},
                height=130,
            )
        self.time.on_update(self._on_time)
        self.play_button.on_click(lambda e: self.set_playing(True))
        self.pause_button.on_click(lambda e: self.set_playing(False))
        self.speed.on_update(self._on_speed)
        self.jump.on_update(self._on_jump)
        self.live_button.on_click(lambda e: self.back_to_live())
        self.refly_button.on_click(guard("re-fly with current gains", self._on_refly))
        self.overlay = scene.add_line_segments(
            "/playback/paths", points=np.zeros((1, 2, 3), np.float32), colors=ORIGINAL_PATH, thickness=0.006,
            visible=False,
        )  # fmt: skip
        self.refresh()

    # -- state read by the publisher -------------------------------------------------------------------
    @property
    def active(self) -> bool:
        """A flight is open: the 3D view shows it instead of the loop."""
        return self._log is not None

    def state(self) -> tuple[PlaybackLog, PlayerState] | None:
        with self._lock:
            if self._log is None or self._state is None:
                return None
            return self._log, self._state

    def step(self) -> tuple[ScenePose, bool] | None:
        """Advance a playing flight by the wall time since the last call; ``(pose, trails)`` to draw when it
        changed (``trails``: send the trails too, at most every ``TRAIL_PERIOD`` s while playing), None when
        unchanged or no flight is open. Publisher thread only."""
        now = time.monotonic()
        wall, self._last_wall = now - self._last_wall, now
        with self._lock:
            log, state = self._log, self._state
            if log is None or state is None:
                self._shown = None
                return None
            state = advance(state, log, wall)
            self._state = state
        if self._shown is not None and self._shown == (id(log), state):
            return None
        self._shown = (id(log), state)
        trails = not state.playing or now - self._last_trail >= TRAIL_PERIOD
        if trails:
            self._last_trail = now
        return pose_at(log, state.t)[1], trails

    def render(self, flight: int | None) -> None:
        """Panel sync (publisher thread, panel rate): slider, cursor and events follow playback; the list is
        read again when the loop has saved a new flight (``flight``: the last saved flight's number)."""
        if flight != self._last_flight:
            self._last_flight = flight
            if flight is not None:
                self.refresh()
        current = self.state()
        if current is None:
            return
        log, state = current
        if state == self._synced:
            return
        self._synced = state
        if abs(float(self.time.value) - state.t) > 0.5 * self.time.step:
            self.time.value = round(state.t / self.time.step) * self.time.step
        self.error_chart.axes = (*_axes("m"), cursor_axis(state.t))  # type: ignore[assignment]
        self.swing_chart.axes = (*_axes("deg"), cursor_axis(state.t))  # type: ignore[assignment]
        self.events.content = self._events_html(log, state.t)
        self.play_button.disabled = state.playing
        self.pause_button.disabled = not state.playing

    # -- the list ----------------------------------------------------------------------------------------
    def refresh(self) -> None:
        """Read the library again, in a worker thread."""
        threading.Thread(target=self._refresh, name="library-list", daemon=True).start()

    def _refresh(self, select: Path | None = None) -> None:
        try:
            rows = grouped(self.library.list_flights())
        except Exception as exc:  # an unreadable library is a message, never a dead panel
            self._say(f"Cannot read the flight library: {exc}", bad=True)
            return
        with self._lock:
            self._rows = rows
            opened = self._log.folder.name if self._log is not None else None
        options = tuple(option_name(r, rep) for r, rep in rows) or ("(none)",)
        chosen = select.name if select is not None else None
        current = next((o for o in options if chosen and o.endswith(chosen)), None)
        if current is None:
            current = self.choice.value if self.choice.value in options else options[-1]
        try:
            self.choice.options = options
            self.choice.value = current
            self.table.content = library_html(rows, opened)
        except RuntimeError:  # viser: the panel was removed (the station closed) while the library was read
            return

    def _folder(self, option: str) -> Path | None:
        with self._lock:
            return next((r.folder for r, rep in self._rows if option_name(r, rep) == option), None)

    # -- opening and playing -------------------------------------------------------------------------------
    def _on_open(self, event: viser.GuiEvent[Any]) -> None:
        folder = self._folder(self.choice.value)
        if folder is None:
            self._say("Choose a flight first (Refresh reads the library again).", bad=True)
            return
        self.open(folder)

    def open(self, folder: Path) -> None:
        """Load ``folder`` in a worker thread and play it back from its start (paused)."""
        self._say(f"Loading {html.escape(folder.name)} ...")
        threading.Thread(target=self._load, args=(folder,), name="library-load", daemon=True).start()

    def _load(self, folder: Path) -> None:
        try:
            log = playback_log(self.library.load(folder))
        except Exception as exc:  # a broken log is a message on the page
            self._say(f"Cannot open {html.escape(folder.name)}: {html.escape(str(exc))}", bad=True)
            return
        original = self._original_of(folder)
        self._show_flight(log)
        self._overlay(log, original)
        with self._lock:
            self._log, self._state, self._shown, self._synced = log, PlayerState(log.t_start), None, None
            opened = folder.name
            rows = self._rows
        self.table.content = library_html(rows, opened)
        self.loads += 1
        self._say(
            f"Playing back {html.escape(log.label)}: the loop keeps flying; Back to live returns to it."
        )

    def _original_of(self, folder: Path) -> PlaybackLog | None:
        with self._lock:
            row = next((r for r, _ in self._rows if r.folder == folder), None)
            original = next((r.folder for r, _ in self._rows if row and r.folder.name == row.replay_of), None)
        if original is None:
            return None
        try:
            return playback_log(self.library.load(original))
        except Exception:  # the overlay is a help; a broken original only loses it
            return None

    def _show_flight(self, log: PlaybackLog) -> None:
        """Rebuild the time slider for ``log`` (its range and event marks are fixed at creation)."""
        slider = self.time
        slider.min = min(log.t_start, float(slider.min))  # never momentarily min > max
        slider.max = log.t_end
        slider.min = log.t_start
        slider.step = max(0.01, round(log.dt, 6))
        slider.value = log.t_start
        # viser sets marks only at creation in its public API; its props field takes the same marks.
        slider._marks = tuple(GuiSliderMark(value=t, label=name) for t, name in event_marks(log)) or None
        self.jump.options = (NO_EVENT, *(f"{e.t:.2f} s  {e.text}" for e in log.events))
        self.jump.value = NO_EVENT
        index = decimate(log.t, CHART_POINTS)
        t = log.t[index]
        e = log.quad[index] - log.target[index]
        g = np.degrees(log.gamma[index])
        self.error_chart.data = (t, e[:, 0], e[:, 1], e[:, 2])
        self.swing_chart.data = (t, g[:, 0], g[:, 1])
        self.header.content = (
            f'<div class="sf-msg" data-testid="playback" data-folder="{html.escape(log.folder.name)}">'
            f"<b>Playback</b>: {html.escape(log.label)}, {log.t_end - log.t_start:.1f} s, "
            f"{len(log.events)} events. The 3D view shows this flight; the loop keeps flying.</div>"
        )
        self.playback.visible = True

    def _overlay(self, log: PlaybackLog, original: PlaybackLog | None) -> None:
        """Both flights' quad paths when ``log`` re-flies ``original``; hidden otherwise."""
        if original is None:
            self.overlay.visible = False
            return
        segs, colors = [], []
        for flight, color in ((original, ORIGINAL_PATH), (log, REPLAY_PATH)):
            p = flight.quad[decimate(flight.t, PATH_POINTS)].astype(np.float32)
            segs.append(np.stack((p[:-1], p[1:]), axis=1))
            colors.append(np.broadcast_to(np.array(color, np.uint8), (len(p) - 1, 2, 3)))
        self.overlay.points = np.concatenate(segs)
        self.overlay.colors = np.concatenate(colors)
        self.overlay.visible = True

    def back_to_live(self) -> None:
        """Close the flight: the 3D view follows the loop again."""
        with self._lock:
            self._log, self._state = None, None
            rows = self._rows
        self.playback.visible = False
        self.overlay.visible = False
        self.table.content = library_html(rows)
        self._say("")

    def _update(self, change: Callable[[PlayerState, PlaybackLog], PlayerState]) -> None:
        with self._lock:
            if self._log is not None and self._state is not None:
                self._state = change(self._state, self._log)

    def seek(self, t: float) -> None:
        """Move playback to flight time ``t`` (s)."""
        self._update(lambda s, log: seek(s, log, t))

    def set_playing(self, playing: bool) -> None:
        self._last_wall = time.monotonic()
        self._update(lambda s, log: play(s, log, playing))

    def _on_time(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is None:  # the publisher moving the slider along with playback
            return
        self.seek(float(event.target.value))

    def _on_speed(self, event: viser.GuiEvent[Any]) -> None:
        speed = float(str(self.speed.value).rstrip("x"))
        self._update(lambda s, log: PlayerState(s.t, s.playing, speed))

    def _on_jump(self, event: viser.GuiEvent[Any]) -> None:
        value = str(self.jump.value)
        if event.client is None or value == NO_EVENT:
            return
        self.seek(float(value.split(" s", 1)[0]))

    # -- re-fly ------------------------------------------------------------------------------------------
    def _on_refly(self, event: viser.GuiEvent[Any]) -> None:
        current = self.state()
        if current is None or self._busy:
            return
        self._busy = True
        gains = dict(self._gains())
        folder = current[0].folder
        self._say(f"Re-flying {html.escape(folder.name)} with the current gains ...")
        threading.Thread(target=self._refly, args=(folder, gains, event.client), daemon=True).start()

    def _refly(self, folder: Path, gains: Mapping[str, float], client: viser.ClientHandle | None) -> None:
        try:
            new = self.library.refly(folder, gains)
        except Exception as exc:  # replay missing or failed: say so, keep playing the original
            self._say(f"Re-fly: {html.escape(str(exc))}", bad=True)
            if client is not None:
                client.add_notification("Re-fly failed", str(exc), color="red", auto_close_seconds=8.0)
            return
        finally:
            self._busy = False
        self._refresh(select=new)
        self._load(new)

    # -- text --------------------------------------------------------------------------------------------
    def _say(self, text: str, bad: bool = False) -> None:
        cls = "sf-msg bad" if bad else "sf-msg"
        self.message.content = (
            f'<div class="{cls}" data-testid="library-message">{text}</div>' if text else ""
        )

    @staticmethod
    def _events_html(log: PlaybackLog, t: float) -> str:
        happened = events_until(log, t)
        if not log.events:
            return '<div class="sf-note">No events in this flight.</div>'
        last = happened[-3:]
        lines = "".join(f"<div>{e.t:.2f} s &nbsp;{html.escape(e.text)}</div>" for e in last)
        return (
            f'<div class="sf-note">{len(happened)} of {len(log.events)} events by t = {t:.2f} s{lines}</div>'
        )
