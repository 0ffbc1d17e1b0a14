"""The Library tab without a browser: the port on real flight folders, replays grouped under their original,
the panel on a real viser server (open, seek, back to live, re-fly)."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import viser
from cli_process import run_cli

from app.recording.library_port import FlightLibrary, ReplayUnavailableError, app_replay
from core.log_schema import METADATA_KEY
from web.library_panel import LibraryPanel, grouped, library_html

pytestmark = [pytest.mark.network]
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("flights")
    done = run_cli("fly", "--flights", str(root), "--case", "1", "--duration", "3", "--no-report", cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return root


def copy_as_replay(original: Path, root: Path, name: str) -> Path:
    """A copy of ``original`` marked as its re-flight (the metadata key ``replay_of``)."""
    table = pq.read_table(original / "flight.parquet")
    meta = json.loads(table.schema.metadata[METADATA_KEY.encode()])
    meta["replay_of"] = original.name
    meta["started_at"] = "2099-01-01T00:00:00.000+00:00"
    folder = root / name
    folder.mkdir()
    table = table.replace_schema_metadata({METADATA_KEY: json.dumps(meta)})
    pq.write_table(table, folder / "flight.parquet")
    shutil.copy(original / "metrics.json", folder / "metrics.json")
    return folder


def wait(pred: object, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():  # type: ignore[operator]
            return
        time.sleep(0.02)
    raise AssertionError("timed out")


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_port_lists_and_loads_real_flights(library: Path) -> None:
    lib = FlightLibrary(library)
    (row,) = lib.list_flights()
    assert row.scenario == "case1" and row.controller == "adaptive" and row.source == "sim"
    assert (
        row.duration == pytest.approx(3.0)
        and row.replay_of is None
        and set(row.T_a)
        == {
            "x",
            "y",
            "z",
            "gamma_x",
            "gamma_y",
        }
    )
    data = lib.load(row.folder)
    assert len(data.columns["t"]) == 3001 and data.columns["x"][0] == -0.5
    assert data.metadata["plant"]["l"] == pytest.approx(1.085)


def test_replays_are_grouped_under_their_original(library: Path, tmp_path: Path) -> None:
    root = tmp_path / "lib"
    (original,) = [p for p in library.iterdir() if p.is_dir()]
    shutil.copytree(original, root / original.name)
    run_cli("fly", "--flights", str(root), "--case", "2", "--duration", "2", "--no-report", cwd=ROOT)
    replay = copy_as_replay(root / original.name, root, "zz_replay")
    rows = grouped(FlightLibrary(root).list_flights())
    names = [(r.folder.name, is_replay) for r, is_replay in rows]
    assert names[0] == (original.name, False) and names[1] == (replay.name, True)  # newest, yet under it
    assert len(names) == 3 and names[2][1] is False
    page = library_html(rows)
    assert page.index(original.name) < page.index('data-folder="zz_replay" data-replay="1"')


def test_refly_without_the_replay_module_says_so(library: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("app.recording.library_port.REPLAY_MODULE", "app.no_such_replay")
    with pytest.raises(ReplayUnavailableError, match="replay not available"):
        app_replay(library, {}, library)


def test_panel_opens_seeks_and_goes_back_to_live(library: Path, server: viser.ViserServer) -> None:
    panel = LibraryPanel(server, FlightLibrary(library), gains=dict)
    wait(lambda: panel.choice.value != "(none)")
    folder = panel._folder(panel.choice.value)
    assert folder is not None
    panel.open(folder)
    wait(lambda: panel.loads == 1)
    assert panel.active and panel.time.max == pytest.approx(3.0)
    drawn = panel.step()
    assert drawn is not None and drawn[0].quad == (-0.5, 1.5, -1.6)
    assert panel.step() is None  # paused and unchanged: nothing to send
    panel.seek(2.5)
    pose, trails = panel.step() or (None, False)
    data = FlightLibrary(library).load(folder)
    assert pose is not None and trails
    assert pose.quad == pytest.approx(
        (data.columns["x"][2500], data.columns["y"][2500], data.columns["z"][2500])
    )
    panel.render(None)
    assert panel.time.value == pytest.approx(2.5)
    panel.back_to_live()
    assert not panel.active and panel.step() is None


class Refly(FlightLibrary):
    """The real library, with a replay that copies the flight as its re-flight and records the gains."""

    def __init__(self, root: Path) -> None:
        super().__init__(root, replay=self._copy)
        self.calls: list[Mapping[str, float]] = []

    def _copy(self, folder: Path, gains: Mapping[str, float], out: Path) -> Path:
        self.calls.append(dict(gains))
        return copy_as_replay(folder, out, f"{folder.name}_replay{len(self.calls)}")


def test_refly_opens_the_new_flight_with_both_paths(
    library: Path, tmp_path: Path, server: viser.ViserServer
) -> None:
    root = tmp_path / "lib"
    (original,) = [p for p in library.iterdir() if p.is_dir()]
    shutil.copytree(original, root / original.name)
    lib = Refly(root)
    refused: list[str] = []

    def guard(action: str, callback: object) -> object:
        def guarded(event: viser.GuiEvent) -> None:  # type: ignore[type-arg]
            if event.client_id is None:
                refused.append(action)
                return
            callback(event)  # type: ignore[operator]

        return guarded

    panel = LibraryPanel(server, lib, gains=lambda: {"k_px": 6.0}, guard=guard)  # type: ignore[arg-type]
    wait(lambda: panel.choice.value != "(none)")
    panel.open(root / original.name)
    wait(lambda: panel.loads == 1)
    # The button's callback goes through the guard: a click without a browser behind it is refused.
    panel.refly_button.value = True
    assert refused == ["re-fly with current gains"] and lib.calls == []
    panel._on_refly(viser.GuiEvent(client=None, client_id=7, target=panel.refly_button))
    wait(lambda: panel.loads == 2)
    assert lib.calls == [{"k_px": 6.0}]
    current = panel.state()
    assert current is not None and current[0].folder.name == f"{original.name}_replay1"
    assert panel.choice.value == "\u21b3 " + f"{original.name}_replay1"
    assert panel.overlay.visible  # the original's path and the re-flight's, overlaid
