"""``swingfree suggest``: gains proposed from a flight, predicted on the plant identified from it, and flown.

A case-1 flight with the paper's gains (20 s, vehicle limits: the swing does not settle) is the input; the
suggestion's predicted swing ``T_a`` must be below the flown one, and the suggested gains flown on the same
plant must do what was predicted (each axis within 10 % or 0.3 s). Short time limits keep the module fast.
"""

from __future__ import annotations

import json
import threading
import tomllib
from pathlib import Path
from typing import Any

import pytest
from cli_process import run_cli, run_cli_in_process

from app.batch.suggest import SuggestResult, suggest
from app.cli import main
from core.metrics import AXES

ROOT = Path(__file__).resolve().parents[1]
SWING = ("gamma_x", "gamma_y")
FLY_CASE_1 = ["fly", "--case", "1", "--duration", "20", "--no-report"]


def fly(out: Path, *extra: str) -> dict[str, Any]:
    """Case 1 for 20 s (in process), its ``metrics.json``."""
    assert main([*FLY_CASE_1, *extra, "--out", str(out)]) == 0
    return json.loads((out / "metrics.json").read_text())


def t_a(metrics: dict[str, Any]) -> dict[str, float | None]:
    return {a: metrics["axes"][a]["T_a"] for a in AXES}


def as_predicted(predicted: float | None, flown: float | None) -> bool:
    """``flown`` (s) within 10 % or 0.3 s of ``predicted`` (s); an unsettled axis only matches one."""
    if predicted is None or flown is None:
        return predicted is None and flown is None
    return abs(flown - predicted) <= max(0.1 * abs(predicted), 0.3)


def settles_before(a: float | None, b: float | None) -> bool:
    """``a`` settles strictly before ``b`` (None: not settled, later than any time)."""
    return a is not None and (b is None or a < b)


@pytest.fixture(scope="module")
def paper_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    folder = tmp_path_factory.mktemp("paper") / "flight"
    return folder, fly(folder)


@pytest.fixture(scope="module")
def suggestion(
    paper_flight: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, dict[str, Any], str]:
    """``swingfree suggest`` on the paper's flight, as a shell runs it: its folder, suggest.json, stdout."""
    out = tmp_path_factory.mktemp("suggest")
    args = ("suggest", str(paper_flight[0]), "--time-limit", "10", "--samples", "2", "--out", str(out))
    done = run_cli(*args, cwd=out)
    assert done.returncode == 0, done.stderr
    return out, json.loads((out / "suggest.json").read_text()), done.stdout


@pytest.fixture(scope="module")
def suggested_flight(
    suggestion: tuple[Path, dict[str, Any], str], tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, dict[str, Any]]:
    """Case 1 flown again (the same plant) with the suggested gains: its folder and metrics.json."""
    folder = tmp_path_factory.mktemp("flown") / "flight"
    return folder, fly(folder, "--config", str(suggestion[0] / "suggested.toml"))


def test_suggestion_beats_the_flown_swing_and_writes_its_files(
    paper_flight: tuple[Path, dict[str, Any]], suggestion: tuple[Path, dict[str, Any], str]
) -> None:
    _, metrics = paper_flight
    out, doc, stdout = suggestion
    flown = t_a(metrics)
    assert doc["proposed"] is True and doc["message"] in stdout
    predicted = doc["predicted"]["suggested"]["T_a"]
    for axis in SWING:  # the paper's gains leave the swing unsettled or slow on this flight
        assert settles_before(predicted[axis], flown[axis]), (axis, predicted[axis], flown[axis])
    # the identified plant is the flown one (case 1's), with intervals that hold it
    plant = doc["plant"]
    for name, true in (("m_p", 0.0761), ("l", 1.085)):
        lo, hi = plant[name]["ci"]
        assert plant[name]["identifiable"] and lo <= true <= hi, (name, plant[name])
    assert "attitude_tau" not in plant and doc["plant_model"] == "point"
    # the current gains predicted on the identified plant are the flight itself
    for axis in AXES:
        assert as_predicted(doc["predicted"]["current"]["T_a"][axis], flown[axis]), axis
    cur, sug = doc["predicted"]["current"]["objective_s"], doc["predicted"]["suggested"]["objective_s"]
    assert sug < cur
    # suggested.toml: every gain, the ones in suggest.json, a file fly loads
    gains = tomllib.loads((out / "suggested.toml").read_text())["gains"]
    assert gains == doc["suggested_gains"] and set(gains) == set(doc["current_gains"])
    assert doc["current_gains"]["k_px"] == 4.9  # the paper's, from the flight's metadata
    report = (out / "report.md").read_text()
    assert "| metric | flown (recorded) | current | suggested |" in report
    assert f"| T_a gamma_x (s) | {flown['gamma_x']:.3f} |" in report


def test_suggested_gains_flown_on_the_same_plant_do_what_was_predicted(
    suggestion: tuple[Path, dict[str, Any], str], suggested_flight: tuple[Path, dict[str, Any]]
) -> None:
    _, doc, _ = suggestion
    flown = t_a(suggested_flight[1])
    predicted = doc["predicted"]["suggested"]["T_a"]
    for axis in AXES:
        assert as_predicted(predicted[axis], flown[axis]), (axis, predicted[axis], flown[axis])


def test_suggesting_on_the_suggested_flight_is_never_worse_from_a_worker_thread(
    suggestion: tuple[Path, dict[str, Any], str],
    suggested_flight: tuple[Path, dict[str, Any]],
    tmp_path: Path,
) -> None:
    out, _, _ = suggestion
    flight = suggested_flight[0]
    again = tmp_path / "again"
    again.mkdir()
    (again / "suggested.toml").write_text("# a stale file of an earlier run\n")
    calls: list[tuple[float, str]] = []
    box: list[SuggestResult | BaseException] = []

    def work() -> None:  # as the dashboard calls it
        try:
            box.append(
                suggest(
                    [flight],
                    again,
                    time_limit_s=4.0,
                    samples=2,
                    seed=1,
                    progress=lambda f, line: calls.append((f, line)),
                )
            )
        except BaseException as exc:
            box.append(exc)

    worker = threading.Thread(target=work)
    worker.start()
    worker.join(120)
    result = box[0]
    assert isinstance(result, SuggestResult), result
    cur = result.predicted["current"]
    assert result.current_gains == tomllib.loads((out / "suggested.toml").read_text())["gains"]
    if result.proposed:
        assert result.predicted["suggested"]["objective_s"] < cur["objective_s"]
        assert (again / "suggested.toml").read_text().count("[gains]") == 1
    else:
        assert "already as good" in result.message and result.gains is None
        assert result.predicted["suggested"] is None and not (again / "suggested.toml").exists()
    assert json.loads((again / "suggest.json").read_text())["proposed"] is result.proposed
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    assert any(line.startswith("tuning:") for _, line in calls)
    assert calls[-1][1] == result.message and "\n" not in result.message


def test_a_lagging_attitude_is_identified_and_predicted(tmp_path: Path) -> None:
    """The plant differs from the law's assumption: the attitude follows the force 0.1 s behind."""
    lag = ("--set", "scenario.plant_model=attitude", "--set", "scenario.attitude_tau=0.1")
    flown = t_a(fly(tmp_path / "lag", *lag))
    result = suggest([tmp_path / "lag"], tmp_path / "s", time_limit_s=5.0, samples=2)
    tau = result.plant["attitude_tau"]
    assert tau["identifiable"] and tau["ci"][0] <= 0.1 <= tau["ci"][1], tau
    assert json.loads((tmp_path / "s" / "suggest.json").read_text())["plant_model"] == "attitude"
    for axis in AXES:  # the identified lag plant predicts the flight it came from
        assert as_predicted(result.predicted["current"]["T_a"][axis], flown[axis]), axis
    assert result.proposed
    again = t_a(fly(tmp_path / "flown", *lag, "--config", str(tmp_path / "s" / "suggested.toml")))
    predicted = result.predicted["suggested"]["T_a"]
    for axis in AXES:
        assert as_predicted(predicted[axis], again[axis]), (axis, predicted[axis], again[axis])


def test_a_mission_is_tuned_leg_by_leg(paper_flight: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    mission = tmp_path / "legs.toml"
    mission.write_text(
        "[[leg]]\ntarget = [0.5, -1.0, -1.7]\nhold_s = 10.0\n[[leg]]\ntarget = [0.0, -1.0, -1.7]\nhold_s = 6.0\n"
    )
    result = suggest([paper_flight[0]], tmp_path / "s", mission=mission, time_limit_s=4.0, samples=1)
    cur = result.predicted["current"]
    assert set(cur["legs"]) == {"1", "2"} and cur["mission_done"] is True
    assert result.flown == {}  # another scenario than the one flown: nothing to set beside it
    if result.proposed:
        assert result.predicted["suggested"]["objective_s"] < cur["objective_s"]
    assert "| leg 2 T_a gamma_y (s) |" in (tmp_path / "s" / "report.md").read_text()


@pytest.mark.parametrize(
    "args",
    [
        ("NOT_A_FLIGHT",),  # a folder without flight.parquet
        ("FLIGHT", "--mission", "BAD_MISSION"),
        ("FLIGHT", "--time-limit", "-5"),
        ("FLIGHT", "--time-limit", "soon"),
        ("FLIGHT", "--samples", "0"),
        ("FLIGHT",),  # without --out
    ],
)
def test_bad_input_gives_one_line_and_exit_2(
    args: tuple[str, ...], paper_flight: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "bad.toml").write_text("[[leg]]\ntarget = [0.5, -1.0]\nhold_s = 5.0\n")
    names = {"NOT_A_FLIGHT": str(tmp_path / "empty"), "FLIGHT": str(paper_flight[0])}
    names["BAD_MISSION"] = str(tmp_path / "bad.toml")
    argv = [names.get(a, a) for a in args]
    out = [] if args == ("FLIGHT",) else ["--out", str(tmp_path / "o")]
    done = run_cli_in_process("suggest", *argv, *out, cwd=tmp_path)
    assert done.returncode == 2, done
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert not (tmp_path / "o" / "suggest.json").exists()


def test_bad_input_from_a_shell_is_one_line_too(tmp_path: Path) -> None:
    done = run_cli("suggest", str(tmp_path), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "flight.parquet" in done.stderr
