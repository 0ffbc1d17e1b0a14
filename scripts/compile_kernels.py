"""Compile the numba kernels once, into their on-disk cache, by flying a tiny flight of every kind.

A fresh clone has no compiled kernels: the first process to call one compiles it (tens of seconds for the
whole set), and processes started at the same moment each compile their own copy. ``make test`` runs this
first, in one process, so that the test workers and the CLI processes the tests start load the kernels from
the cache instead of compiling them two or three times over. It is also what to run after changing a kernel,
before timing anything. Prints the wall time it took (s).

``--if-cold`` (``make run``): only if this source tree's kernels have not all been compiled yet (a full run
leaves a marker in their cache directory), so that a fresh clone's first flight on the dashboard does not
stall while they compile; from a complete cache it returns at once.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.kernels.jit import kernel_cache_dir  # noqa: E402 - after the path is set

#: Left in the cache directory by a full run: every kernel of this source tree is compiled.
MARKER = "compile_kernels.done"

#: One short flight per plant, law, limit and cable path the engine and the station compile.
FLIGHTS: tuple[tuple[str, ...], ...] = (
    ("--case", "1"),
    ("--case", "1", "--controller", "lqr"),
    ("--case", "2", "--set", "scenario.limits=paper"),
    ("--case", "2", "--set", "scenario.limits=paper", "--controller", "lqr"),
    ("--case", "1", "--set", "scenario.plant_model=attitude"),
    ("--case", "1", "--set", "scenario.plant_model=attitude", "--set", "scenario.limits=paper"),
    (
        "--case",
        "slack",
    ),
    ("--case", "slack", "--set", "scenario.limits=paper"),
    ("--case", "1", "--set", "scenario.wind=1,0,0", "--set", "scenario.turbulence=light"),
    ("--case", "1", "--set", "scenario.limits=paper", "--set", "scenario.turbulence=light"),
    ("--case", "1", "--set", "scenario.mocap_noise=0.001"),  # the station on mocap frames (its noise)
)


def run(args: list[str]) -> None:
    """``swingfree ARGS`` in this process, its output swallowed; a failure is printed and ends the script."""
    from app.cli import main as swingfree

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        status = swingfree(args)
    if status not in (0, None):
        sys.exit(f"compile_kernels: swingfree {' '.join(args)} failed ({status}):\n{out.getvalue()}")


def call_public_kernels() -> None:
    """The kernels that the flights above reach only through another kernel, called once from Python."""
    from app.station.feed import MocapFeed
    from app.station.settings import LiveSettings
    from core.attitude import thrust_axis
    from core.controllers.adaptive import error_barrier, rho
    from core.frames import IDENTITY, quat_rotate
    from core.kernels.model import shifted
    from core.model import accelerations
    from core.params import PlantParams

    quat_rotate(IDENTITY, (0.0, 0.0, 1.0))
    thrust_axis(IDENTITY)
    accelerations((0.0,) * 5, (0.0,) * 5, (0.0, 0.0, 10.0), PlantParams())
    rho(0.1)
    error_barrier(0.1, 0.5)
    shifted(0.0, 1.0, 0.0, 1e-3)
    MocapFeed(1.0, LiveSettings())  # a live station's compiled gate and estimator (loaded when it is built)


def main() -> None:
    marker = kernel_cache_dir() / MARKER
    if "--if-cold" in sys.argv[1:]:
        if marker.exists():
            return
        print("compiling the numba kernels of this source tree once (about a minute) ...", flush=True)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for i, flight in enumerate(FLIGHTS):
            run(["fly", *flight, "--duration", "0.3", "--out", f"{tmp}/fly{i}", "--no-report"])
        for controller in ("adaptive", "lqr"):
            sweep = ["sweep", "--controller", controller, "--duration", "0.3", "--vary", "gains.k_px=1:2:2"]
            run([*sweep, "--out", f"{tmp}/sweep-{controller}"])
        # Mocap faults in the engine: the supervised batch, and one supervised flight with every tick.
        faults = ["--set", "scenario.mocap_noise=0.001", "--set", "scenario.mocap_latency=0.01"]
        run(
            [
                "sweep",
                *faults,
                "--duration",
                "0.3",
                "--vary",
                "gains.k_px=1:2:2",
                "--out",
                f"{tmp}/sweep-faults",
            ]
        )
        # A mission (floor to floor) in the supervised batch: the phases' kernels (core.kernels.mission).
        floor = ["sweep", "--case", "floor", "--duration", "3", "--vary", "gains.k_px=1:2:2", "--no-report"]
        run([*floor, "--out", f"{tmp}/sweep-floor"])
        run(
            ["fly", "--from-sweep", f"{tmp}/sweep-faults", "--row", "0", "--out", f"{tmp}/row", "--no-report"]
        )
        # Identification (with the attitude lag) and replay, open and closed loop, call kernels of their own.
        run(["fly", *FLIGHTS[4], "--duration", "3", "--out", f"{tmp}/lag", "--no-report"])
        run(["identify", f"{tmp}/lag/flight.parquet", "--json", "--out", f"{tmp}/lag"])
        run(["replay", f"{tmp}/fly0/flight.parquet", "--open-loop", "--json"])
        run(["replay", f"{tmp}/fly4/flight.parquet", "--out", f"{tmp}/replay", "--no-report"])
    call_public_kernels()
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text("every kernel of this source tree was compiled into this directory\n")
    print(
        f"compile_kernels: kernels compiled or loaded from the cache in {time.perf_counter() - start:.1f} s"
    )


if __name__ == "__main__":
    main()
