"""artifacts/results_table.py: the README's Results numbers, printed from the summaries."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "artifacts" / "results_table.py"


def _module():
    spec = importlib.util.spec_from_file_location("results_table", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


rt = _module()


@pytest.mark.parametrize("value, kind, text", [
    (6977.076832667948, "stat", "6977"),
    (0.7321336, "stat", "0.732"),
    (1.179937214611872, "stat", "1.18"),
    (461.42999999999995, "stat", "461"),
    (-11.799999999999983, "stat", "-11.8"),
    (1.414879700842589e-05, "p", "1.4e-05"),
    (0.16, "p", "0.16"),
    (1.0, "p", "1"),
    (264608.0, "steps", "264608 (265k)"),
    (47500, "steps", "47500 (47.5k)"),
    (1_250_000, "steps", "1250000 (1.25M)"),
    (47500, "int", "47500"),
    (None, "stat", "n/a"),
    (math.nan, "p", "n/a"),
])
def test_fmt(value, kind, text):
    assert rt.fmt(value, kind) == text


def test_seeds_text():
    assert rt.seeds_text([164, 162, 163]) == "162..164"
    assert rt.seeds_text([42, 42]) == "42"
    assert rt.seeds_text([1, 5, 3]) == "1, 3, 5"


def _fixture() -> dict:
    """A tiny D-like summary: one return-measured family with a none and an evolved arm."""
    summary = [{"group": f"D/mc/{a}", "family": "D/mc", "metric": "trailing-100", "algo": "ppo",
                "env": "MountainCar", "measure": "return >= -110", "budget": 1_000_000, "n": 4,
                "final_median": -123.456, "final_iqm": -120.0, "final_iqm_ci_low": -130.04,
                "final_iqm_ci_high": -110.0, "auc_median": 0.41234, "setting": None}
               for a in ("none", "evolved")]
    conv = {"group": "D/mc/evolved", "family": "D/mc", "metric": "eval", "floor": 5120,
            "budget": 1_000_000, "n": 4, "successes": 3, "km_median": 266000.0,
            "km_median_censored": False, "ert": 300400.0}
    cc = {"family": "D/mc", "metric": "eval", "base": "D/mc/none", "new": "D/mc/evolved",
          "floor": 5120, "test": "paired sign test", "p": 0.5, "p_holm": 1.0,
          "holm_family": "D", "holm_family_size": 3, "max_speedup_median": 9.0,
          "speedup_median_estimate": 1.5, "speedup_median_ci_low": 0.9,
          "speedup_median_ci_high": 2.25, "speedup_median_bounded": True,
          "speedup_median_floor_limited": False, "logrank_p": 0.25, "logrank_p_holm": 0.75}
    comp = {"family": "D/mc", "measure": "final", "a": "D/mc/none", "b": "D/mc/evolved",
            "test": "Wilcoxon signed-rank", "p": 0.0123, "p_holm": 0.0369, "holm_family": "D",
            "holm_family_size": 3, "a12": 0.25, "magnitude": "large", "median_diff": -20.0,
            "median_a": -140.0, "median_b": -120.0}
    return {"store": {"n_runs": 2, "n_evaluations": 0, "n_trainings": 8},
            "runs": [{"group": "D/mc/none", "seed": 7}, {"group": "D/mc/evolved", "seed": 7}],
            "groups": [{"group": "D/mc/none", "kinds": "train", "n_runs": 1, "n_evaluations": 0,
                        "n_trainings": 4}],
            "training": {"summary": summary, "convergence": [conv], "comparisons": [comp],
                         "convergence_comparisons": [cc]}}


def test_fixture_lines(tmp_path, capsys):
    (tmp_path / "d_ppo").mkdir()
    (tmp_path / "d_ppo" / "summary.json").write_text(json.dumps(_fixture()))
    assert rt.main(tmp_path, ["d_ppo", "d_dqn_mc"]) == 0
    lines = capsys.readouterr().out.splitlines()
    expected = [
        "d_ppo  design  store  runs 2  evaluations 0  trainings 8",
        "d_ppo  design  D/mc/none  train  runs 1  run seeds 7  trainings 4"
        "  budget 1000000 (1M) steps  env MountainCar  algo ppo",
        "d_ppo  training  D/mc/evolved  final median return -123  IQM -120 [-130, -110]"
        "  AUC median 0.412  measure return >= -110",
        "d_ppo  training  D/mc/evolved  eval (floor 5120)  successes 3/4"
        "  KM median 266000 (266k)  ERT 300400 (300k)",
        "d_ppo  compare  D/mc/none vs D/mc/evolved  final  Wilcoxon signed-rank  p=0.012"
        "  Holm p=0.037 (D, 3)  A12 0.25 (large)  median diff -20  medians -140 vs -120",
        "d_ppo  converge  D/mc/evolved vs D/mc/none  eval (floor 5120)  speedup 1.5 [0.9, 2.25]"
        "  paired sign test p=0.5  Holm p=1 (D, 3)  max speedup 9  log-rank p=0.25 Holm 0.75",
        "d_dqn_mc: not present",
    ]
    for line in expected:
        assert line in lines


def test_speedup_text_words_bounds():
    base = {"speedup_median_estimate": 2.0, "speedup_median_ci_low": 1.6,
            "speedup_median_ci_high": math.inf, "speedup_median_lower_bound": 1.6}
    assert rt.speedup_text({**base, "speedup_median_bounded": False}) == "> 1.6"
    capped = {**base, "speedup_median_bounded": True, "speedup_median_floor_limited": True,
              "max_speedup_median": 2.0}
    assert rt.speedup_text(capped) == "at least 2"  # the estimate is at the limit
    # only the CI reaches the limit: the estimate with its CI, cut back to the limit
    assert rt.speedup_text({**capped, "max_speedup_median": 3.0}) == "2 [1.6, 3] (CI capped at max)"
    # a slowdown whose CI reaches the limit is never "at least" (it once read "at least 0.667")
    slow = {**capped, "speedup_median_estimate": 0.8, "speedup_median_ci_low": 0.667,
            "speedup_median_ci_high": 1.2, "max_speedup_median": 1.0}
    assert rt.speedup_text(slow) == "0.8 [0.667, 1] (CI capped at max)"


def test_comparisons_filtered_to_baseline_and_extra_pairs():
    arms = {"none", "manual", "random", "evolved", "random_const"}
    assert rt.relevant("B/ppo/none", "B/ppo/manual", arms)
    assert rt.relevant("B/ppo/random", "B/ppo/evolved", arms)
    assert not rt.relevant("B/ppo/manual", "B/ppo/random_const", arms)
    assert rt.relevant("A1-0", "A1-1", {"A1-0", "A1-1"})


B_PPO = REPO / "artifacts" / "b_ppo" / "summary.json"


@pytest.mark.skipif(not B_PPO.is_file(), reason="artifacts/b_ppo not committed")
def test_committed_artifacts():
    env = {**os.environ, "SYMREWARD_ARTIFACTS": str(REPO / "artifacts")}
    res = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True,
                         env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    out = res.stdout.splitlines()
    rep = json.loads(B_PPO.read_text())
    evo = next(s for s in rep["evolution"]["summary"] if s["group"] == "B/ppo/search-evolve")
    assert any(line.startswith(f"b_ppo  search  B/ppo/search-evolve  n {evo['n']}"
                               f"  median {evo['median']:.0f}  ") for line in out)
    # the speedups read as analyze words them (its own 3-significant-digit text)
    for c in rep["training"]["convergence_comparisons"]:
        if "none" in (c["base"].rsplit("/", 1)[-1], c["new"].rsplit("/", 1)[-1]):
            assert any(line.startswith(f"b_ppo  converge  {c['new']} vs {c['base']}  {c['metric']}")
                       and f"speedup {c['speedup_median']}  " in line for line in out)
    for name in rt.DIRS:
        present = (REPO / "artifacts" / name / "summary.json").is_file()
        assert (f"{name}: not present" in out) is not present


def test_a_groups_labelled_by_their_setting():
    rep = {"evolution": {"summary": [
        {"group": "A2-0", "setting": "population = 250", "n": 3, "median": 10.0, "iqm": 10.0,
         "iqm_ci_low": None, "iqm_ci_high": None, "mean": 10.0, "max": 12.0}],
        "comparisons": [{"a": "A2-0", "b": "A2-1", "a_setting": "population = 250",
                         "b_setting": "population = 500", "measure": "best_of_run_fitness",
                         "test": "Mann-Whitney U", "p": 0.5, "p_holm": 1.0, "a12": 0.5,
                         "magnitude": "negligible", "median_a": 10.0, "median_b": 11.0}]}}
    lines = rt.search_lines("a", rep)
    assert lines[0] == "a  search  A2-0 [population = 250]  n 3  median 10  IQM 10  mean 10  max 12"
    assert lines[1].startswith("a  search  A2-0 [population = 250] vs A2-1 [population = 500]"
                               "  best_of_run_fitness  Mann-Whitney U  p=0.5  Holm p=1  A12 0.5")
