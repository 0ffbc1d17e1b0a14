"""Where batches of flights run: here (``local``) or on an existing Dask cluster (``dask``), one interface.

``submit(specs)`` hands one chunk of flights over and returns a job; ``completed(jobs)`` yields
``(job, BatchSummary)`` as chunks finish; ``stream(chunks)`` takes ``(key, specs)`` chunks from an iterator
only as it needs them (a few ahead on a cluster, one locally) and yields ``(key, BatchSummary)``, so that a
sweep of any number of flights holds a few chunks at a time. Both engines run the same compiled batch
(``core.engine.run_batch``) with per-flight seeds fixed by the caller, so the rows do not depend on the
engine, on how the flights are chunked or on the order they are dealt to the threads in. The local engine needs no server; the Dask one connects to a running scheduler
(``dask scheduler`` / ``dask worker tcp://HOST:8786``) through ``distributed.Client``.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Generator, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from app.errors import ConfigError

if TYPE_CHECKING:  # the engine (numba) loads when a batch first runs, not when the CLI starts
    from core.engine import BatchSummary, FlightSpec

ENGINES = ("local", "dask")
#: Flights per chunk: locally small enough to report progress (and stop on Ctrl-C) often, on a cluster a
#: few thousand so that each task is worth shipping.
LOCAL_CHUNK = 256
DASK_CHUNK = 2000
#: Chunks a cluster holds per worker: one running and one queued, so that no worker waits between tasks.
DASK_AHEAD_PER_WORKER = 2

K = TypeVar("K")
Stream = Generator[tuple[K, "BatchSummary"], None, None]


def cpu_count() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


#: One compiled batch at a time per process: a Dask worker with several threads may run several tasks at
#: once, and each batch already uses every core (numba's default threading layer is not reentrant).
_BATCH_LOCK = threading.Lock()


def dealt(n: int, threads: int) -> NDArray[np.intp]:
    """The order in which ``n`` flights go to a batch on ``threads`` threads: flight ``r``, ``r + threads``,
    ``r + 2 threads``, ... for each thread ``r`` in turn.

    Why: the compiled batch hands each thread one contiguous block of its rows, and the flights of a sweep
    come in grid order, so neighbours cost alike and one block may cost more than the other (5 % lost in
    chunks of 256 on 2 threads, measured from single-flight timings). Dealt in turn, every block is a sample
    of the whole chunk (0.4 % lost).
    """
    return np.concatenate([np.arange(r, n, threads) for r in range(max(1, threads))]) if n else np.arange(0)


def run_balanced(specs: Sequence[FlightSpec], threads: int | None = None) -> BatchSummary:
    """``core.engine.run_batch`` of ``specs`` with the flights dealt to the threads (``dealt``); the rows come
    back in the order of ``specs`` (each flight's seed is its own, so its row does not depend on the order)."""
    from core.engine import BatchSummary, run_batch

    order = dealt(len(specs), threads or cpu_count())
    summary = run_batch([specs[i] for i in order], threads=threads)
    back = np.empty_like(order)
    back[order] = np.arange(order.size)
    return BatchSummary(columns={name: np.asarray(col)[back] for name, col in summary.columns.items()})


def run_chunk(specs: Sequence[FlightSpec]) -> BatchSummary:
    """One chunk on this machine's cores: what a Dask worker runs (numba threads = the worker's CPUs)."""
    with _BATCH_LOCK:
        return run_balanced(list(specs), threads=cpu_count())


class Engine(Protocol):
    name: str
    chunk: int

    def submit(self, specs: Sequence[FlightSpec]) -> Any: ...

    def completed(self, jobs: Sequence[Any]) -> Iterator[tuple[Any, BatchSummary]]: ...

    def stream(self, chunks: Iterable[tuple[K, Sequence[FlightSpec]]]) -> Stream[K]: ...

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
        for job in jobs:
            yield job, run_balanced(job.specs, threads=self.threads)

    def stream(self, chunks: Iterable[tuple[K, Sequence[FlightSpec]]]) -> Stream[K]:
        for key, specs in chunks:  # one chunk at a time: the next is built after this one has flown
            for _, summary in self.completed([LocalJob(specs)]):
                yield key, summary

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

    def stream(self, chunks: Iterable[tuple[K, Sequence[FlightSpec]]]) -> Stream[K]:
        from distributed import as_completed

        source = iter(chunks)
        keys: dict[str, K] = {}
        live: list[Any] = []
        with self.client.as_current():  # as_completed looks for the client of this context
            finished = as_completed()
        workers = len(self.client.scheduler_info().get("workers", {}))

        def submit_next() -> None:
            item = next(source, None)
            if item is not None:
                future = self.submit(item[1])
                keys[future.key] = item[0]
                live.append(future)
                finished.add(future)

        try:
            for _ in range(DASK_AHEAD_PER_WORKER * max(1, workers)):
                submit_next()
            for future in finished:
                summary = future.result()
                live.remove(future)
                submit_next()  # before the caller writes the rows: the cluster keeps working meanwhile
                yield keys.pop(future.key), summary
        finally:  # interrupted or failed: the cluster need not finish the rest
            pending = [f for f in live if not f.done()]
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
    ranges = (range(i, min(i + size, len(specs))) for i in range(0, len(specs), size))
    done = 0
    for r, summary in engine.stream((r, [specs[i] for i in r]) for r in ranges):
        done += len(r)
        yield r, summary
        if on_chunk is not None:
            on_chunk(done)
