"""The failure diagnosis of an evaluation (train/report.py)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from aerial_recovery_env.policy import PolicyDiagnostics
from train.cli import main
from train.report import CAUSES, breakdown, episode_cause

STILL = (0.0, 0.0, 0.0)


@pytest.mark.parametrize("outcome, diag, child_v, platform_v, cause", [
    ("captured", PolicyDiagnostics(), STILL, STILL, "captured"),
    ("timeout", PolicyDiagnostics(tracked=False, attempts=0), STILL, STILL, "never_acquired"),
    ("timeout", PolicyDiagnostics(tracked=True, attempts=0), STILL, STILL, "never_commanded"),
    ("timeout", PolicyDiagnostics(tracked=True, attempts=2, aborts=("drifted", "tag_lost")),
     STILL, STILL, "tag_lost"),
    ("timeout", PolicyDiagnostics(tracked=True, attempts=1, aborts=("drifted",)), STILL,
     STILL, "drifted"),
    ("timeout", PolicyDiagnostics(tracked=True, attempts=2, aborts=("drifted",)), STILL,
     STILL, "landing_timeout"),
    ("timeout", PolicyDiagnostics(), STILL, STILL, "timeout"),  # a policy with no phases
    ("hard_landing", PolicyDiagnostics(), (11.5, 0.0, -0.7), (11.5, 0.0, 0.0),
     "hard_touchdown_sink"),
    ("hard_landing", PolicyDiagnostics(), (11.5, 0.0, -0.1), (11.5, 0.0, 0.6),
     "hard_touchdown_heave"),
    ("hard_landing", PolicyDiagnostics(), (12.2, 0.3, -0.2), (11.5, 0.0, 0.0),
     "hard_touchdown_lateral"),
    ("crashed_platform", PolicyDiagnostics(), STILL, STILL, "off_zone"),
    ("crashed_ground", PolicyDiagnostics(), STILL, STILL, "crashed_ground"),
])
def test_each_end_gets_its_cause(outcome, diag, child_v, platform_v, cause):
    assert episode_cause(outcome, diag, child_v, platform_v) == cause
    assert cause in CAUSES


def _r(success, cause, mode, speed, turb, saturated=0.0):
    return SimpleNamespace(success=success, cause=cause, mother_mode=mode, mother_speed=speed,
                           turbulence=turb, saturated_fraction=saturated)


def test_breakdown_counts_causes_and_the_groupings_that_vary():
    rs = [_r(True, "captured", "hover", 0.0, "none"),
          _r(False, "never_commanded", "circling", 14.0, "none", saturated=0.2),
          _r(True, "captured", "circling", 11.0, "none"),
          _r(False, "tag_lost", "cruise", 9.0, "none")]
    d = breakdown(rs)
    assert d["causes"] == {"captured": 2, "never_commanded": 1, "tag_lost": 1}
    assert d["failures_saturated"] == 1
    assert d["by_mother_mode"]["circling"] == {"success": 1, "episodes": 2}
    assert list(d["by_speed_band"]) == ["hover", "< 10 m/s", "10-13 m/s", ">= 13 m/s"]
    assert "by_turbulence" not in d  # it does not vary


def test_evaluate_diagnose_prints_and_writes_the_breakdown(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["evaluate", "--policy", "reference", "--scenario", "circling", "--episodes",
                 "2", "--seed", "3000", "--set", "time_limit=3", "--quiet", "--diagnose",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| cause | episodes |" in printed
    s = json.loads((out / "summary.json").read_text())
    # three seconds after take-off the child is still on its way to the mother
    assert s["diagnosis"]["causes"] == {"never_acquired": 2}
