"""The landing state machine's rules beyond the paper's: the low-passed steady test and the
filter's confidence through a short tag gap."""

from __future__ import annotations

import numpy as np

from baselines.mission import Mission
from baselines.settings import PolicyConfig

P = np.array([0.0, 0.0, 10.0])


def _tracking(cfg):
    m = Mission(cfg)
    m.phase = "track"
    m.tracked = True
    return m


def _steps_to_land(cfg, speeds):
    """Control steps until ``land`` under a relative speed that swings as ``speeds``."""
    m = _tracking(cfg)
    for k, s in enumerate(speeds):
        m.advance(P, P, 0.1, 2.5, 0.0, s)
        if m.phase == "land":
            return k + 1
    return None


def test_the_steady_test_on_low_passed_values_sees_through_gust_swings():
    # the relative speed swings 0.1 <-> 0.8 m/s each half second (mean 0.45 < 0.5)
    swing = [0.1 if (k // 50) % 2 == 0 else 0.8 for k in range(2000)]
    assert _steps_to_land(PolicyConfig(), swing) is None          # the raw test never holds
    k = _steps_to_land(PolicyConfig(steady_filter=1.0), swing)
    assert k is not None and k < 600
    # a steadily fast child is not steady either way
    assert _steps_to_land(PolicyConfig(steady_filter=1.0), [0.8] * 2000) is None


def _landing(cfg, since_fix, est_std, height=1.5):
    m = _tracking(cfg)
    m.phase = "land"
    m.attempts = 1
    m.offset = height
    m.advance(P, P, 0.1, height, since_fix, 0.1, est_std)
    return m


def test_a_short_tag_gap_is_flown_through_while_the_filter_is_confident():
    paper = PolicyConfig()
    assert _landing(paper, paper.tag_timeout + 0.05, 0.02).phase == "climb"
    cfg = PolicyConfig(lost_std=0.1, lost_timeout=1.0)
    m = _landing(cfg, 0.6, 0.02)
    assert m.phase == "land" and m.aborts == []
    m = _landing(cfg, 0.6, 0.2)                                   # unsure: broken off
    assert m.phase == "climb" and m.aborts == ["tag_lost"]
    assert _landing(cfg, 1.1, 0.02).phase == "climb"             # too long, however sure
