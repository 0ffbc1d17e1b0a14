"""The dashboard session's gains (app/station/session_gains.py) behind its operator port: previews and guarded
changes on the ground and in the air, the gain sets, and *Suggest gains* on a saved flight, then *Apply
suggested* through the guard. The simulated plant, flown as fast as possible."""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from test_session import _write, read_log, saved, wait_for

from app.batch.suggest import suggest
from app.recording.library import flight_folder
from app.station.sim_session import Session
from core.gain_sets import Suggestion
from core.params import Gains, as_dict, with_values
from core.scenarios import case

TUNED = tomllib.loads((Path(__file__).parents[1] / "docs" / "tuned-gains.toml").read_text())["gains"]


def quick_suggest(flights: list[Path], out: Path, progress: Callable[[float, str], None]) -> Suggestion:
    """The dashboard's *Suggest gains* (``app.ground.dashboard.suggest_gains``) with a short time limit, for a test."""
    r = suggest(flights, out, time_limit_s=8.0, samples=2, progress=progress)
    return Suggestion("done", 1.0, r.message, r.gains if r.proposed else None, dict(r.predicted), str(out))


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Session]:
    s = Session(tmp_path, _write, flight_folder, speed="as fast as possible", suggest=quick_suggest)
    s.run_in_thread()
    yield s
    s.close()


def test_on_the_ground_a_preview_predicts_and_an_unsafe_change_is_refused(session: Session) -> None:
    session.set_gains(TUNED, "file:tuned")
    snap = wait_for(lambda v: v.gains.k_py == TUNED["k_py"], session)
    assert "file:tuned" in snap.gain_sets.sets and {"paper", "tuned", "last good"} <= set(snap.gain_sets.sets)
    session.preview_gains({"k_py": 10.0})
    snap = wait_for(lambda v: v.gain_preview is not None and v.gain_preview.prediction is not None, session)
    pred = snap.gain_preview.prediction
    assert pred.refused is not None and "unstable" in pred.refused and snap.gains.k_py == TUNED["k_py"]
    assert pred.step[0].t_a["x"] is not None and pred.margin[0].stable  # the current gains' side too
    session.set_gains({"k_py": 10.0})
    snap = wait_for(lambda v: v.gain_decision is not None and v.gain_decision.outcome == "refused", session)
    assert snap.gains.k_py == TUNED["k_py"] and "refused" in snap.message
    # the sets switch through the guard: paper, then back to the tuned file; A stores the gains in force
    session.apply_gain_set("paper")
    wait_for(lambda v: v.gains == Gains(), session)
    session.store_gain_set("A")
    session.apply_gain_set("tuned")
    snap = wait_for(lambda v: v.gains.k_py == TUNED["k_py"], session)
    assert snap.gain_sets.sets["A"] == as_dict(Gains())
    session.apply_gain_set("no such set")
    wait_for(lambda v: "no gain set" in v.message, session)


def test_in_the_air_a_refused_change_never_flies_and_a_sound_one_is_watched(session: Session) -> None:
    sc = dataclasses.replace(case(1), gains=with_values(Gains(), TUNED), duration=12.0)
    session.prepare(sc, "adaptive")
    session.set_gains(TUNED)
    session.start_flight()
    wait_for(lambda v: v.phase == "flying" and v.t > 3.0, session)
    session.set_gains({"k_py": 10.0})
    wait_for(lambda v: v.gain_decision is not None and v.gain_decision.outcome == "refused", session)
    session.set_gains({"k_dgy": 2.0})
    wait_for(lambda v: v.gain_decision is not None and v.gain_decision.outcome == "confirmed", session)
    snap = wait_for(saved(1), session)
    df, meta = read_log(snap.last.folder)
    kinds = [e["kind"] for e in meta["events"]]
    assert "gain_refused" in kinds and "gain_confirmed" in kinds and "gain_revert" not in kinds
    assert set(df["gain_k_py"]) == {TUNED["k_py"]} and df["gain_k_dgy"].iloc[-1] == 2.0
    assert snap.gain_sets.sets["last good"]["k_dgy"] == 2.0  # carried to the next flight
    assert [c.source for c in snap.gain_history.changes][-1] == "dashboard"


def test_suggest_gains_on_a_saved_flight_then_apply_them_through_the_guard(session: Session) -> None:
    session.prepare(dataclasses.replace(case(1), duration=15.0), "adaptive")  # the paper's gains
    session.start_flight()
    wait_for(saved(1), session)
    session.suggest_gains()
    snap = wait_for(lambda v: v.suggestion is not None and v.suggestion.state != "running", session, 240.0)
    s = snap.suggestion
    assert s.state == "done" and s.gains is not None, s.message
    assert s.predicted["suggested"]["T_a"]["gamma_y"] is not None
    session.apply_suggested()
    snap = wait_for(lambda v: v.gain_decision is not None and v.gain_decision.source == "suggested", session)
    assert snap.gain_decision.outcome == "applied" and as_dict(snap.gains) == pytest.approx(s.gains)
