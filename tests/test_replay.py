"""``swingfree replay`` on simulated flights: re-flown unchanged it reproduces the flight; with changes it is
a new flight beside the original; open loop, the law on the recorded measurements gives the recorded forces.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.recording.logfile import read_log, read_metadata
from app.replay.closed_loop import recorded_scenario, replay_flight
from core.scenario_record import scenario_from_record, scenario_record
from core.scenarios import CASES, apply_overrides
from tests.cli_process import run_cli, run_cli_in_process

LONG = 900  # s: an upper bound for a hang on a busy machine, not a speed requirement


def leaves(d: Any, prefix: str = "") -> dict[str, Any]:
    """Every number (or None) of a nested metrics dict by its dotted path."""
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(leaves(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A flight library with one case-4 flight (kick at 19.5 s), shortened to 22 s, at 250 Hz to be quick."""
    root = tmp_path_factory.mktemp("replay")
    result = run_cli(
        *("fly", "--case", "4", "--duration", "22", "--set", "scenario.control_rate=250"),
        *("--flights", str(root / "flights"), "--no-report"),
        cwd=root,
        timeout=LONG,
    )
    assert result.returncode == 0, result.stderr
    return root / "flights"


def original(library: Path) -> Path:
    return next(p for p in sorted(library.iterdir()) if "replay_of" not in read_metadata(p))


def test_scenario_record_round_trips_every_case_and_fault() -> None:
    faulty = apply_overrides(CASES[4], {"scenario.mocap_noise": "0.001", "scenario.mocap_loss": "3:0.5"})
    for sc in (*CASES.values(), faulty):
        assert scenario_from_record(json.loads(json.dumps(scenario_record(sc)))) == sc


def test_unchanged_replay_reproduces_the_recorded_metrics(library: Path, tmp_path: Path) -> None:
    orig = original(library)
    out = tmp_path / "again"
    result = run_cli("replay", str(orig), "--out", str(out), cwd=tmp_path, timeout=LONG)
    assert result.returncode == 0, result.stderr
    want, got = (
        leaves(json.loads((orig / "metrics.json").read_text())),
        leaves(json.loads((out / "metrics.json").read_text())),
    )
    assert want.keys() == got.keys()
    for key, value in want.items():
        if isinstance(value, float) and isinstance(got[key], float):
            assert got[key] == pytest.approx(value, abs=1e-6, rel=0), key
        else:
            assert got[key] == value, key
    meta = read_metadata(out)
    assert meta["replay_of"] == orig.name
    assert meta["replay"]["plant"] == {"source": "logged"}  # a simulated flight flies its own plant
    assert recorded_scenario(meta) == recorded_scenario(read_metadata(orig))
    page = (out / "report.html").read_text()
    assert "Model error: re-flown against recorded" in page
    assert [e["kind"] for e in meta["events"]].count("disturbance") == 1  # the kick is re-flown


def test_replay_with_new_gains_is_a_new_flight_in_the_library(library: Path) -> None:
    orig = original(library)
    new = replay_flight(orig, {"gains.k_px": 7.0, "gains.k_dx": 10.0})
    assert new.parent == library and new != orig
    meta = read_metadata(new)
    assert meta["replay_of"] == orig.name
    assert meta["gains"]["k_px"] == 7.0 and meta["replay"]["overrides"] == {
        "gains.k_px": 7.0,
        "gains.k_dx": 10.0,
    }
    assert (new / "flight.parquet").exists() and (new / "metrics.json").exists()
    # Three flights in the report: recorded, recorded gains re-flown (the model error), new gains.
    base = read_log(new / "recorded_gains")
    assert base.metadata["gains"]["k_px"] == read_metadata(orig)["gains"]["k_px"]
    page = (new / "report.html").read_text()
    assert "re-flown, recorded gains" in page and "re-flown, new gains" in page
    recorded, changed = read_log(orig), read_log(new)
    assert np.allclose(base.frame["x"].to_numpy(), recorded.frame["x"].to_numpy(), rtol=0, atol=1e-9)
    assert not np.allclose(changed.frame["x"].to_numpy(), recorded.frame["x"].to_numpy())


def test_open_loop_on_a_simulated_flight_gives_the_recorded_forces(library: Path, tmp_path: Path) -> None:
    orig = original(library)
    result = run_cli("replay", str(orig), "--open-loop", "--json", cwd=tmp_path, timeout=LONG)
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert set(got) == {"ticks", "max_force_diff_N"}
    assert got["ticks"] == len(read_log(orig).frame)
    assert got["max_force_diff_N"] <= 1e-9
    # The same command with other options in this process (its real process: the first one above).
    changed = json.loads(
        run_cli_in_process(
            "replay", str(orig), "--open-loop", "--json", "--set", "gains.k_px=6", cwd=tmp_path
        ).stdout
    )
    # k_px acts on e_x (at most 1 m, at the start): the force differs by at most (6 - 4.9) N x 1 m.
    assert 0.5 < changed["max_force_diff_N"] <= 1.1 + 1e-9
    text = run_cli_in_process("replay", str(orig), "--open-loop", "--controller", "lqr", cwd=tmp_path).stdout
    assert "max |f_replayed - f_recorded|" in text and float(text.split("= ")[1].split()[0]) > 0.01


def test_replay_of_a_flight_with_another_plant_file(library: Path, tmp_path: Path) -> None:
    orig = original(library)
    plant = tmp_path / "plant.toml"
    plant.write_text("[plant]\nm_p = 0.15\nl = 0.8\n")
    out = tmp_path / "heavier"
    result = run_cli(
        "replay", str(orig), "--plant", str(plant), "--out", str(out), "--no-report", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    meta = read_metadata(out)
    assert meta["plant"]["m_p"] == 0.15 and meta["plant"]["l"] == 0.8
    assert meta["replay"]["plant"]["source"] == "file"
    assert "difference from the recorded flight" in result.stdout


def test_bad_replay_input_is_one_line(library: Path, tmp_path: Path) -> None:
    orig = original(library)
    for i, args in enumerate(
        (
            ("--controller", "pid"),
            ("--set", "gains.k_px=-1"),
            ("--plant", str(tmp_path / "missing.toml")),
            ("--open-loop", "--set", "plant.m_p=0.2"),
        )
    ):
        replay = ("replay", str(orig), *args, "--out", str(tmp_path / "x"))
        # One real process; the rest in this one, without an interpreter's start-up each.
        result = (
            run_cli(*replay, cwd=tmp_path, timeout=LONG)
            if i == 0
            else run_cli_in_process(*replay, cwd=tmp_path)
        )
        assert result.returncode == 2, (args, result.stderr)
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
