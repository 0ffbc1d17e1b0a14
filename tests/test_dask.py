"""``--engine dask``: a real scheduler and worker on 127.0.0.1 (subprocesses), the same rows as local."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tests.cli_process import run_cli

ROOT = Path(__file__).resolve().parents[1]
DASK = str(Path(sys.executable).with_name("dask"))
pytestmark = pytest.mark.network


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=30)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    workdir = tmp_path_factory.mktemp("dask")
    procs: list[subprocess.Popen[bytes]] = []
    try:
        procs.append(
            subprocess.Popen(
                [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
                cwd=workdir,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        procs.append(
            subprocess.Popen(
                [
                    DASK,
                    "worker",
                    address,
                    "--host",
                    "127.0.0.1",
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--local-directory",
                    str(workdir),
                    "--death-timeout",
                    "60",
                ],
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=120)
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)


def test_sweep_on_a_cluster_gives_the_same_rows_as_local(scheduler: str, tmp_path: Path) -> None:
    args = [
        "--case",
        "2",
        "--duration",
        "3",
        "--vary",
        "gains.k_dgx=0.5,1.5",
        "--random",
        "plant.m_p=U(0.05,0.3)",
        "--samples",
        "4",
        "--seed",
        "11",
        "--no-report",
    ]
    local = run_cli("sweep", *args, "--out", str(tmp_path / "local"), cwd=ROOT)
    assert local.returncode == 0, local.stderr
    dask = run_cli(
        "sweep",
        *args,
        "--engine",
        "dask",
        "--scheduler",
        scheduler,
        "--chunk",
        "3",
        "--out",
        str(tmp_path / "dask"),
        cwd=ROOT,
    )
    assert dask.returncode == 0, dask.stderr
    a = pq.read_table(tmp_path / "local" / "sweep.parquet").to_pandas()
    b = pq.read_table(tmp_path / "dask" / "sweep.parquet").to_pandas()
    assert len(a) == 8 and a["flight"].tolist() == list(range(8))
    assert a.equals(b)  # same values, same nulls, same order, although three chunks came back in any order
    info = (tmp_path / "dask" / "sweep.json").read_text()
    assert '"name": "dask"' in info and '"workers": 1' in info and '"distributed"' in info


def test_tune_on_a_cluster_evaluates_the_same_candidates_as_local(scheduler: str, tmp_path: Path) -> None:
    args = [
        "--cases",
        "1",
        "--duration",
        "3",
        "--samples",
        "2",
        "--trials",
        "8",
        "--popsize",
        "4",
        "--seed",
        "3",
    ]
    tables = []
    for name, extra in (("local", []), ("dask", ["--engine", "dask", "--scheduler", scheduler])):
        r = run_cli("tune", *args, *extra, "--out", str(tmp_path / name), cwd=ROOT)
        assert r.returncode == 0, r.stderr
        tables.append(pq.read_table(tmp_path / name / "trials.parquet").to_pandas().drop(columns=["wall_s"]))
    assert len(tables[0]) == 8
    assert tables[0].equals(tables[1])
    assert (tmp_path / "dask" / "tuned.toml").read_text().split("[gains]")[1] == (
        (tmp_path / "local" / "tuned.toml").read_text().split("[gains]")[1]
    )


def test_unreachable_scheduler_is_one_line_and_exit_2(tmp_path: Path) -> None:
    r = run_cli(
        "sweep",
        "--duration",
        "2",
        "--engine",
        "dask",
        "--scheduler",
        f"tcp://127.0.0.1:{_free_port()}",
        "--out",
        str(tmp_path / "x"),
        cwd=ROOT,
        timeout=180,
        env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"},  # Dask's own setting, honoured
    )
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "scheduler" in r.stderr
    assert "after 2 s" in r.stderr
