"""Fixtures shared by the browser tests, and the lock that lets paced tests run alone under pytest-xdist.

The suite runs on two xdist workers (``-n 2 --dist loadfile``: a module's tests stay together, in file
order, on one worker). Tests paced against the wall clock (real-time flights, message rates, failsafe
timings) are marked ``realtime``; while one of them runs, the other worker waits between its tests, so a
paced test has the machine to itself as in a serial run. Everything else runs two at a time.
"""

from __future__ import annotations

import fcntl
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import pytest
from chromium import CHROMIUM, CHROMIUM_ARGS, require_chromium

#: Whole modules paced against the wall clock (their module-scoped fixtures fly in real time too). The two
#: browser modules compare what a browser shows with the loop flying in real time: a busy CPU delays the page.
#: The operator and per-client browser modules keep a ground station and software-rendered pages alive for
#: the whole module, between their tests too: a paced test beside them starves (a zenoh flight went to hold
#: for 150 ticks of 1907 in CI), so they take the machine as paced modules do.
REALTIME_MODULES = {
    "test_cable_status",
    "test_dashboard_browser",
    "test_fault_buttons_browser",
    "test_gain_guard_browser",
    "test_gain_guard_live",
    "test_floor_live",
    "test_floor_mavlink",
    "test_foxglove_live",
    "test_mavlink_link",
    "test_mission_browser",
    "test_mocap_bridge",
    "test_natnet_fake",
    "test_operator_browser",
    "test_playback_browser",
    "test_replay_live",
    "test_ros2_fly",
    "test_ros2_mocap",
    "test_serve_live",
    "test_session",
    "test_view_per_client",
    "test_zenoh_live",
    "test_zenoh_secure",
}
#: Single paced tests in modules that are otherwise not (node name without parameters).
REALTIME_TESTS = {("test_rec_journal", "test_kill_9_mid_flight_loses_at_most_one_second")}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1] if isinstance(item, pytest.Function) else ""
        name = item.originalname if isinstance(item, pytest.Function) else item.name
        if module in REALTIME_MODULES or (module, name) in REALTIME_TESTS:
            item.add_marker(pytest.mark.realtime)


class _WorkerLock:
    """A writer-preferring reader/writer lock over ``flock`` shared by the xdist workers of one run: paced
    tests hold it exclusively, the others shared; a waiting exclusive holder stops new shared ones."""

    def __init__(self, stem: Path) -> None:
        self._main: IO[bytes] = open(f"{stem}.main", "ab")  # noqa: SIM115 (held for the worker's life)
        self._turn: IO[bytes] = open(f"{stem}.turn", "ab")  # noqa: SIM115
        self.held: str | None = None

    def acquire(self, mode: str) -> None:
        if self.held == mode:
            return
        self.release()
        fcntl.flock(self._turn, fcntl.LOCK_EX)
        try:
            fcntl.flock(self._main, fcntl.LOCK_EX if mode == "ex" else fcntl.LOCK_SH)
        finally:
            fcntl.flock(self._turn, fcntl.LOCK_UN)
        self.held = mode

    def release(self) -> None:
        if self.held is not None:
            fcntl.flock(self._main, fcntl.LOCK_UN)
            self.held = None


_LOCK = pytest.StashKey[_WorkerLock]()
_STEM = pytest.StashKey[Path]()


def _lock_stem(testrunuid: str) -> Path:
    return Path(tempfile.gettempdir()) / f"swingfree-tests-{testrunuid}"


def pytest_configure(config: pytest.Config) -> None:
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None:
        config.stash[_LOCK] = _WorkerLock(_lock_stem(workerinput["testrunuid"]))
    elif getattr(config.option, "numprocesses", None):
        # The controller names the run, so that it can remove the lock files once the workers are done.
        if not getattr(config.option, "testrunuid", None):
            config.option.testrunuid = uuid.uuid4().hex
        config.stash[_STEM] = _lock_stem(config.option.testrunuid)


def pytest_unconfigure(config: pytest.Config) -> None:
    lock = config.stash.get(_LOCK, None)
    if lock is not None:  # a worker whose session stopped early (-x, a crash) holding a paced module's turn
        lock.release()
    stem = config.stash.get(_STEM, None)
    if stem is not None:
        for suffix in (".main", ".turn"):
            Path(f"{stem}{suffix}").unlink(missing_ok=True)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    lock = item.config.stash.get(_LOCK, None)
    if lock is None:
        yield
        return
    paced = item.get_closest_marker("realtime") is not None
    lock.acquire("ex" if paced else "sh")
    try:
        yield
    finally:
        # A paced module keeps the machine until its last test (and its module fixtures) are done; a shared
        # hold ends with each test, so that a waiting paced test gets its turn.
        same_paced_module = (
            paced
            and nextitem is not None
            and nextitem.get_closest_marker("realtime") is not None
            and nextitem.module is item.module  # type: ignore[attr-defined]
        )
        if not same_paced_module:
            lock.release()


@pytest.fixture(scope="session")
def _chromium() -> Iterator[Any]:
    """Debian's headless chromium through Playwright, launched once per test session (each launch costs
    seconds on a busy machine); the modules get it through ``browser``."""
    require_chromium()
    from playwright import sync_api

    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def browser(_chromium: Any) -> Iterator[Any]:
    """The session's chromium for one test module. Every page a module opens has its own context (cookies,
    storage, viser client); whatever the module leaves open is closed when it ends, so no module sees
    another's pages or pays for their rendering."""
    yield _chromium
    for context in list(_chromium.contexts):
        context.close()
