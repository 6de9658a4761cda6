"""Small everyday things: simplified forms without float noise, Wilson bounds without rounding
noise, gymnasium's warnings once and plain, pluralisation, the --quick help, the symmetric-log
axis's tick labels, and worker processes started from a script read on stdin."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_simplified_forms_round_float_noise_but_trees_keep_their_constants() -> None:
    from symreward.expr import parse_expr, simplify_tree, to_prefix

    tree = parse_expr("mul(sub(0.52, 0.5), v)")
    info = simplify_tree(tree)
    assert info.simplified == "0.02 * v" and info.simplified_prefix == "mul(0.02, v)"
    assert info.agrees and to_prefix(tree) == "mul(sub(0.52, 0.5), v)"
    assert simplify_tree(parse_expr("mul(1.2345678901234567, x)")).simplified == \
        "1.23456789012 * x"


def test_wilson_bounds_carry_no_rounding_noise() -> None:
    from symreward.analysis.stats import wilson_interval

    low, high = wilson_interval(0, 7)  # statsmodels: 2.7755575615628914e-17
    assert low == 0.0 and 0.35 < high < 0.36
    low, high = wilson_interval(7, 7)  # statsmodels: 0.9999999999999999
    assert high == 1.0 and 0.64 < low < 0.65
    assert wilson_interval(3, 7) == wilson_interval(3, 7) and 0 < wilson_interval(3, 7)[0] < 1


def test_gymnasium_warnings_are_shown_once_without_ansi_codes(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "cli.py"), "train", "--env", "gym:CartPole-v0",
         "--steps", "512", "--seeds", "0", "--eval-every", "512"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "out of date" in ln]
    assert lines == ["warning: gymnasium: The environment CartPole-v0 is out of date. You should "
                     "consider upgrading to version `v1`."]
    assert "\x1b" not in proc.stderr


def test_counts_are_pluralised(tmp_path) -> None:
    from analysis_fixtures import evolution_store

    db = evolution_store(tmp_path / "e.db", groups={"default": 1}, generations=1, pop=1)
    out = CliRunner().invoke(main, ["analyze", str(db), "--no-semantic", "--no-simplify"]).stdout
    assert out.splitlines()[0].endswith(": 1 run, 1 evaluation, 0 trainings, groups: default")
    out = CliRunner().invoke(main, ["inspect", str(db), "--no-simplify"]).stdout
    assert ": 1 evaluation, best 1 distinct expression" in out
    assert "; 1 evaluation of this key" in out


def test_quick_help_says_what_it_does() -> None:
    text = " ".join(CliRunner().invoke(main, ["evolve", "--help"]).stdout.split())
    assert "in seconds" not in text
    assert "population 48 x 6 generations" in text and "25 PPO phases" in text


def test_symlog_axis_labels_several_ticks_over_a_short_range() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from symreward.analysis.figures import _symlog_if_outlying

    rng = np.random.default_rng(0)
    values = np.concatenate([-9000 + rng.normal(0, 10, 40), [-30000.0]])
    fig, ax = plt.subplots()
    ax.plot(np.arange(values.size), values, "o")
    assert _symlog_if_outlying(ax, values)
    fig.canvas.draw()
    low, high = ax.get_ylim()
    shown = [t.get_text() for t, v in zip(ax.get_yticklabels(), ax.get_yticks())
             if low <= v <= high and t.get_text()]
    plt.close(fig)
    assert len(shown) >= 3, shown


def test_worker_processes_start_from_a_script_read_on_stdin(tmp_path) -> None:
    script = (
        "from symreward.backends.processes import ProcessEvaluator\n"
        "from symreward.backends.payload import synthetic_spec\n"
        "from symreward.search.evaluation import TrainJob\n"
        "from symreward.expr import parse_expr\n"
        "ev = ProcessEvaluator(spec=synthetic_spec(phase_steps=512, n_phases=4), workers=2)\n"
        "out = ev.train([TrainJob(parse_expr('add(x, 1)'), 3), TrainJob(parse_expr('x'), 4)])\n"
        "ev.close()\n"
        "print('trained', len(out))\n")
    proc = subprocess.run([sys.executable, "-"], input=script, capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "trained 2"
    assert "FileNotFoundError" not in proc.stderr
