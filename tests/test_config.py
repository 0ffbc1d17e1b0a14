"""Config files and ``--set``: scenario overrides, and ``--set live.*`` landing in the ``[live]`` table."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from cli_process import run_cli

from app.config import load_config, overrides_from
from app.errors import ConfigError
from app.station.settings import LiveSettings


def test_set_live_lands_in_the_live_table_over_the_file(tmp_path: Path) -> None:
    cfg = tmp_path / "sf.toml"
    cfg.write_text('[live]\nstale_hold_s = 0.3\nresume = "auto"\n[gains]\nk_px = 5.0\n')
    config = load_config(str(cfg), ["live.stale_hold_s=0.2", "live.resume=confirm", "gains.k_py=5.1"])
    assert config["live"] == {"stale_hold_s": 0.2, "resume": "confirm"}
    settings = LiveSettings.from_table(config["live"])
    assert settings.supervision.safety.stale_hold_s == 0.2
    # The live keys are settings, not scenario overrides; the rest still are, command line last.
    assert overrides_from(config, ["live.stale_hold_s=0.2", "gains.k_py=5.1"]) == {
        "gains.k_px": 5.0,
        "gains.k_py": "5.1",
    }


#: The keys of a flight log's ``live.settings`` (``LiveSettings.describe``): one flat object, the station's own
#: settings beside those of its ``core.engine.Supervision``.
DESCRIBED = {
    "watchdog_s", "state_period_s", "wait_for_mocap_s", "realtime_priority", "hover_thrust", "max_tilt_rad",
    "land_fraction", "yaw", "ground_z", "land_speed", "climb_mps", "lift_swing_rad", "on_end", "floor_known",
    "gain_guard", "gain_watch_s", "gain_step_m", "gain_belief", "safety", "estimator", "gate",
}  # fmt: skip


def test_the_logged_settings_are_flat_and_a_log_reads_them_back() -> None:
    table = {"ground_z": -1.9, "max_tilt_deg": 30.0, "resume": "confirm", "on_end": "hold", "max_jump_m": 0.4}
    settings = LiveSettings.from_table(table)
    described = settings.describe()
    assert set(described) == DESCRIBED
    assert described["ground_z"] == -1.9 and described["floor_known"] and described["on_end"] == "hold"
    assert described["max_tilt_rad"] == math.radians(30.0) and described["safety"]["resume"] == "confirm"
    assert described["gate"]["max_jump_m"] == 0.4
    assert LiveSettings.from_described(json.loads(json.dumps(described))) == settings
    assert LiveSettings.from_described({}) == LiveSettings()


def test_a_bad_live_value_is_refused_in_one_line() -> None:
    with pytest.raises(ConfigError):
        LiveSettings.from_table(load_config(None, ["live.stale_hold_s=soon"])["live"])


def test_cli_refuses_a_bad_live_setting_with_status_2(tmp_path: Path) -> None:
    res = run_cli("fly", "--mocap", "zenoh", "--set", "live.stale_hold_s=-1", cwd=tmp_path, timeout=60)
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "stale_hold_s" in res.stderr
