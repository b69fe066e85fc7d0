"""Paired comparison of two runs (train.paired; ``evaluate --against``, ``compare``)."""

from __future__ import annotations

import json
import math

import pytest

from train.cli import main
from train.paired import load_run, mcnemar_p, paired

TINY = ["--scenario", "hover-terminal", "--set", "time_limit=1.5", "--quiet"]


@pytest.mark.parametrize("won,lost,p", [
    (0, 0, 1.0),
    (1, 1, 1.0),
    (10, 0, 2 / 1024),                          # every discordant pair one way
    (7, 3, 2 * (1 + 10 + 45 + 120) / 1024),     # 0.344: a 95-against-91 kind of result
    (3, 7, 2 * (1 + 10 + 45 + 120) / 1024),     # symmetric
    (5, 5, 1.0),
])
def test_mcnemar_exact_p(won, lost, p):
    assert mcnemar_p(won, lost) == pytest.approx(p)


def test_mcnemar_p_falls_with_a_lopsided_split_of_more_pairs():
    assert mcnemar_p(14, 6) < mcnemar_p(7, 3) < mcnemar_p(6, 4)
    assert mcnemar_p(30, 10) < 0.01
    with pytest.raises(ValueError, match="counts >= 0"):
        mcnemar_p(-1, 2)


def test_paired_counts_only_the_seeds_both_flew():
    now = {1: True, 2: True, 3: False, 4: True, 9: True}
    before = {1: True, 2: False, 3: True, 4: False, 5: False}
    r = paired(now, before)
    assert r["episodes"] == 4 and r["won"] == [2, 4] and r["lost"] == [3]
    assert r["successes"] == 3 and r["successes_before"] == 2
    assert math.isclose(r["p_value"], mcnemar_p(2, 1))
    with pytest.raises(ValueError, match="share no seed"):
        paired({1: True}, {2: True})


def _run(folder, rows, scenario="hover-terminal"):
    folder.mkdir()
    (folder / "episodes.csv").write_text("seed,success\n" + "".join(
        f"{s},{ok}\n" for s, ok in rows))
    (folder / "summary.json").write_text(json.dumps({"scenario": scenario,
                                                     "observation": "state"}))
    return folder


def test_load_run_reads_a_folder_or_its_csv(tmp_path):
    run = _run(tmp_path / "a", [(5, True), (6, False)])
    assert load_run(run) == {5: True, 6: False} == load_run(run / "episodes.csv")
    with pytest.raises(ValueError, match="scenario 'hover-terminal', this one 'hover'"):
        load_run(run, scenario="hover")
    with pytest.raises(ValueError, match="no episodes.csv"):
        load_run(tmp_path / "missing")


@pytest.mark.parametrize("text,message", [
    ("seed,reward\n1,2.0\n", "no success column"),
    ("seed,success\nx,True\n", "line 2: seed must be an integer"),
    ("seed,success\n1,yes\n", "success must be True or False"),
    ("seed,success\n", "no episodes"),
])
def test_load_run_rejects_a_malformed_csv(tmp_path, text, message):
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_run(bad)


def test_evaluate_against_a_previous_run(tmp_path, capsys):
    first = tmp_path / "first"
    assert main(["evaluate", "--policy", "reference", "--episodes", "2", "--seed", "5",
                 "--out", str(first), *TINY]) == 0
    # the same episodes again: nothing won or lost
    again = tmp_path / "again"
    assert main(["evaluate", "--policy", "reference", "--episodes", "2", "--seed", "5",
                 "--out", str(again), "--against", str(first), *TINY]) == 0
    s = json.loads((again / "summary.json").read_text())
    assert s["paired"]["won"] == [] and s["paired"]["lost"] == []
    assert s["paired"]["episodes"] == 2 and s["paired"]["p_value"] == 1.0
    assert "McNemar exact p" in capsys.readouterr().out
    # against a doctored run that landed neither: both count as won
    doctored = _run(tmp_path / "doctored", [(5, False), (6, False)])
    out = tmp_path / "vs"
    assert main(["evaluate", "--policy", "reference", "--episodes", "2", "--seed", "5",
                 "--out", str(out), "--against", str(doctored), *TINY]) == 0
    landed = [int(s) for s, ok in (line.split(",")[:2] for line in
                                   (out / "episodes.csv").read_text().splitlines()[1:])
              if ok == "True"]
    assert json.loads((out / "summary.json").read_text())["paired"]["won"] == landed


@pytest.mark.parametrize("against,message", [
    ("missing", "no episodes.csv"),
    ("other", "scenario 'hover', this one 'hover-terminal'"),
    ("elsewhere", "shares no seed with seeds 5..5"),
])
def test_evaluate_against_bad_runs_fails_clearly_and_writes_nothing(tmp_path, capsys,
                                                                    against, message):
    _run(tmp_path / "other", [(5, True)], scenario="hover")
    _run(tmp_path / "elsewhere", [(900, True)])
    out = tmp_path / "out"
    assert main(["evaluate", "--policy", "reference", "--episodes", "1", "--seed", "5",
                 "--out", str(out), "--against", str(tmp_path / against), *TINY]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not out.exists()  # checked before any episode flew
