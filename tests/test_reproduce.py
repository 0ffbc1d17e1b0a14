"""scripts/reproduce.py: its tables and verdicts are built from real (short) flights, its measures are right."""

from __future__ import annotations

import importlib.util
import math
import re
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHORT = {1: 3.0, 2: 3.0, 3: 3.0, 4: 21.0}  # case 4 must outlast its disturbance at 19.5 s


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("reproduce", ROOT / "scripts" / "reproduce.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["reproduce"] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


rp = _load()


@pytest.fixture(scope="module")
def short_runs() -> object:
    return rp.Runs(durations=SHORT)


def test_case_tables_have_rows_for_all_eight_flights(short_runs: object) -> None:
    for number in (1, 2, 3, 4):
        rows = rp.case_table(short_runs, number)
        sources = {source for _, source, _ in rows}
        for who in ("adaptive", "LQR"):
            assert f"sim, {who}" in sources
            assert f"sim, {who}, steady" in sources and f"sim, {who}, last 10 s" in sources
        assert ("paper, LQR" in sources) is (number == 1)
        assert "paper, adaptive" in sources
        assert all(len(cells) == 5 for _, _, cells in rows)
    flown = {(k[0], k[1]) for k in short_runs.cache}
    assert flown == {(n, c) for n in (1, 2, 3, 4) for c in ("adaptive", "lqr")}
    assert short_runs.adaptive(4).scenario.duration == 21.0


def test_paper_rows_carry_the_papers_numbers(short_runs: object) -> None:
    rows = rp.case_table(short_runs, 1)
    t_a_paper = next(cells for name, source, cells in rows if name == "T_a (s)" and source == "paper, LQR")
    assert t_a_paper == [
        f"{v:.4f}" if i < 3 else f"{v:.3f}" for i, v in enumerate(rp.PAPER_TABLES[1]["lqr"].T_a)
    ]
    sim = next(cells for name, source, cells in rows if name == "T_a (s)" and source == "sim, adaptive")
    t_a = short_runs.adaptive(1).metrics["axes"]["x"]["T_a"]
    assert sim[0] == ("not settled" if t_a is None else f"{t_a:.4f}")


def test_report_from_short_flights_has_every_section_and_a_verdict_per_claim(
    short_runs: object, tmp_path: Path
) -> None:
    report = rp.build_report(short_runs)
    for heading in ("# Reproduction", "## The paper's claims", "## Run settings", "## Final mass estimates"):
        assert heading in report
    for number in (1, 2, 3, 4):
        assert f"## Case {number}:" in report
    claims = rp.claims(short_runs)
    assert len(claims) == 9
    assert {c.verdict for c in claims} <= {"Supported", "Partly supported", "Not supported"}
    assert re.search(r"\bnan\b", report, re.IGNORECASE) is None
    assert "git revision" in report
    # Every flight of the report is the paper's unlimited model, and the report says so.
    assert {outcome.scenario.limits for outcome in short_runs.cache.values()} == {"paper"}
    assert "`scenario.limits = paper`" in report


def test_claim_verdicts_follow_the_flights(short_runs: object) -> None:
    a, lq = short_runs.adaptive(1).metrics["axes"], short_runs.lqr(1).metrics["axes"]
    faster = sum(rp.smaller(a[ax]["T_a"], lq[ax]["T_a"]) for ax in ("x", "y"))
    assert rp.claims(short_runs)[0].verdict == rp.verdict(faster, 2)


def test_half_time_of_a_decaying_swing_is_where_the_envelope_halves() -> None:
    tau, omega = 4.0, 2.0 * math.pi
    t = np.arange(0.0, 30.0, 0.001)
    swing = 20.0 * np.exp(-t / tau) * np.cos(omega * t)
    peak, half = rp.half_time(t, swing)
    assert peak == pytest.approx(20.0)
    # The last excursion above 10 deg is the last half-period peak before the envelope crosses 10 deg.
    assert tau * math.log(2.0) - 0.5 <= half <= tau * math.log(2.0) + 0.01
    assert rp.half_time(t, 20.0 * np.cos(omega * t))[1] is None
    peak_late, half_late = rp.half_time(t, swing, t0=10.0)
    assert peak_late < peak and half_late is not None


def test_comparisons_treat_unsettled_as_worst() -> None:
    assert rp.smaller(1.0, None) and not rp.smaller(None, 1.0) and not rp.smaller(None, None)
    assert rp.within_factor(3.0, 2.0, 1.5) and not rp.within_factor(3.1, 2.0, 1.5)
    assert not rp.within_factor(None, 2.0, 1.5)
    assert rp.verdict(2, 2) == "Supported" and rp.verdict(1, 2) == "Partly supported"
    assert rp.verdict(0, 2) == "Not supported"


def test_tuned_section_flies_the_committed_tuned_gains_beside_the_papers_numbers() -> None:
    sys.path.insert(0, str(ROOT / "scripts"))
    from tuned_section import DEFAULT_GAINS_FILE, tuned_section

    assert DEFAULT_GAINS_FILE.exists()  # docs/tuned-gains.toml, written by swingfree tune
    text = tuned_section(durations=SHORT)
    assert text.startswith("## With tuned gains (vehicle limits)")
    for number in (1, 2, 3, 4):
        assert f"| {number} | tuned, sim |" in text and f"| {number} | paper (published) |" in text
    assert "| 1 | LQR, sim |" in text
    m = re.search(r"Targets met: \*\*(\d+) of 25\*\*", text)
    assert m is not None and 0 <= int(m.group(1)) <= 25
