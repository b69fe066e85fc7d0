"""Behaviour guard: the golden episodes (see ``tests/golden.py``) are reproduced bit for bit."""

from __future__ import annotations

import json

import pytest

from tests.golden import CASES, GOLDEN_FILE, fly

GOLDEN = json.loads(GOLDEN_FILE.read_text())


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_golden_episode_is_reproduced_bit_for_bit(case):
    assert case.name in GOLDEN, f"no recording for {case.name}; run python -m tests.golden --record"
    assert fly(case) == GOLDEN[case.name]
