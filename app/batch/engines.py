"""Where batches of flights run: here (``local``) or on an existing Dask cluster (``dask``), one interface.

``submit(specs)`` hands one chunk of flights over and returns a job; ``completed(jobs)`` yields
``(job, BatchSummary)`` as chunks finish. Both engines run the same compiled batch (``core.engine.run_batch``)
with per-flight seeds fixed by the caller, so the rows do not depend on the engine or on how the flights are
chunked. The local engine needs no server; the Dask one connects to a running scheduler
(``dask scheduler`` / ``dask worker tcp://HOST:8786``) through ``distributed.Client``.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from app.errors import ConfigError

if TYPE_CHECKING:  # the engine (numba) loads when a batch first runs, not when the CLI starts
    from core.engine import BatchSummary, FlightSpec

ENGINES = ("local", "dask")
#: Flights per chunk: locally small enough to report progress (and stop on Ctrl-C) often, on a cluster a
#: few thousand so that each task is worth shipping.
LOCAL_CHUNK = 256
DASK_CHUNK = 2000


def cpu_count() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


#: One compiled batch at a time per process: a Dask worker with several threads may run several tasks at
#: once, and each batch already uses every core (numba's default threading layer is not reentrant).
_BATCH_LOCK = threading.Lock()


def run_chunk(specs: Sequence[FlightSpec]) -> BatchSummary:
    """One chunk on this machine's cores: what a Dask worker runs (numba threads = the worker's CPUs)."""
    from core.engine import run_batch

    with _BATCH_LOCK:
        return run_batch(list(specs), threads=cpu_count())


class Engine(Protocol):
    name: str
    chunk: int

    def submit(self, specs: Sequence[FlightSpec]) -> Any: ...

    def completed(self, jobs: Sequence[Any]) -> Iterator[tuple[Any, BatchSummary]]: ...

    def describe(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


@dataclass
class LocalJob:
    specs: Sequence[FlightSpec]


@dataclass
class LocalEngine:
    """Runs each chunk in this process when its result is asked for (in submission order)."""

    threads: int | None = None
    chunk: int = LOCAL_CHUNK
    name: str = "local"

    def submit(self, specs: Sequence[FlightSpec]) -> LocalJob:
        return LocalJob(specs)

    def completed(self, jobs: Sequence[LocalJob]) -> Iterator[tuple[LocalJob, BatchSummary]]:
        from core.engine import run_batch

        for job in jobs:
            yield job, run_batch(list(job.specs), threads=self.threads)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "threads": self.threads or cpu_count(), "chunk": self.chunk}

    def close(self) -> None:
        pass


@dataclass
class DaskEngine:
    """Ships chunks to the cluster behind ``scheduler`` (``tcp://HOST:8786``) and collects them as they finish."""

    scheduler: str
    chunk: int = DASK_CHUNK
    name: str = "dask"
    client: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        import dask.config
        from dask.utils import parse_timedelta
        from distributed import Client

        # How long to try: Dask's own setting (30 s unless its config files or the environment, e.g.
        # DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s, say otherwise).
        timeout = parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"), default="s")
        try:
            self.client = Client(self.scheduler, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {self.scheduler}: {exc}") from None

    def submit(self, specs: Sequence[FlightSpec]) -> Any:
        return self.client.submit(run_chunk, list(specs), pure=False)

    def completed(self, jobs: Sequence[Any]) -> Iterator[tuple[Any, BatchSummary]]:
        from distributed import as_completed

        try:
            with self.client.as_current():  # as_completed looks for the client of this context
                completed = as_completed(list(jobs))
            for future in completed:
                yield future, future.result()
        finally:  # interrupted or failed: the cluster need not finish the rest
            pending = [f for f in jobs if not f.done()]
            if pending:
                self.client.cancel(pending)

    def describe(self) -> dict[str, Any]:
        workers = self.client.scheduler_info().get("workers", {})
        return {
            "name": self.name,
            "scheduler": self.scheduler,
            "chunk": self.chunk,
            "workers": len(workers),
            "threads": sum(int(w.get("nthreads", 0)) for w in workers.values()),
        }

    def close(self) -> None:
        self.client.close()


def make_engine(name: str, scheduler: str | None, threads: int | None = None) -> Engine:
    """The engine called ``name``; ``ConfigError`` for an unknown one or dask without ``--scheduler``."""
    if name == "local":
        if scheduler:
            raise ConfigError("--scheduler needs --engine dask")
        return LocalEngine(threads=threads)
    if name == "dask":
        if not scheduler:
            raise ConfigError("--engine dask needs --scheduler ADDRESS (e.g. tcp://HOST:8786)")
        return DaskEngine(scheduler)
    raise ConfigError(f"unknown engine {name!r} (known: {', '.join(ENGINES)})")


def run_all(
    engine: Engine, specs: Sequence[FlightSpec], on_chunk: Any = None, chunk: int | None = None
) -> Iterator[tuple[range, BatchSummary]]:
    """Every flight of ``specs`` in chunks of ``chunk`` (default ``engine.chunk``): yields ``(indices, summary)``
    as chunks finish. ``on_chunk(n_done)`` is called after each chunk (progress).
    """
    size = max(1, chunk or engine.chunk)
    ranges = [range(i, min(i + size, len(specs))) for i in range(0, len(specs), size)]
    jobs = [engine.submit([specs[i] for i in r]) for r in ranges]
    by_job = {id(job): r for job, r in zip(jobs, ranges, strict=True)}
    done = 0
    for job, summary in engine.completed(jobs):
        r = by_job[id(job)]
        done += len(r)
        yield r, summary
        if on_chunk is not None:
            on_chunk(done)
