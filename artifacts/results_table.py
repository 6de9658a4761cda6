"""Print the README's Results numbers from the committed summaries (``symreward analyze --stats --json``).

Usage: ``python artifacts/results_table.py > artifacts/results.txt``

Reads ``<root>/<dir>/summary.json`` for each dir of :data:`DIRS` (root: this file's folder, or
the ``SYMREWARD_ARTIFACTS`` environment variable); a dir without one prints ``<dir>: not
present``. Every other line starts with the dir and a section word (``design``, ``search``,
``best``, ``cluster``, ``training``, ``reward-scale``, ``compare``, ``converge``) and states one
fact, in the summary's own order, so a README number can be found with grep.

Number formatting, all through :func:`fmt`:

* ``stat``: 3 significant digits (``0.732``, ``1.18``, ``461``); values of 1000 or more as
  integers (``6977``), never in exponent form.
* ``p``: ``%.2g`` (``0.16``, ``1``, ``1.4e-05``).
* ``steps``: integer steps and the same in thousands (or millions) to 3 significant digits:
  ``264608 (265k)``, ``47500 (47.5k)``, ``1250000 (1.25M)``.
* ``int``: an integer (``47500``).

A missing value (None, NaN) prints as ``n/a`` in every kind.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

#: Artifact dirs, in print order.
DIRS: tuple[str, ...] = ("b_ppo", "b_dqn", "c_evolved", "c_thesis", "a",
                         "d_ppo", "d_dqn_mc", "d_dqn_ac")

#: Arm pairs compared besides every arm against its family's ``none`` arm.
EXTRA_PAIRS: frozenset[frozenset[str]] = frozenset({frozenset({"evolved", "random"}),
                                                     frozenset({"shaped", "shaped_const"})})

#: The arm every other arm of a training family is compared with.
BASELINE_ARM = "none"

Rec = Mapping[str, Any]


# ------------------------------------------------------------------------------- formatting
def fmt(value: Any, kind: str = "stat") -> str:
    """One number as text; ``kind`` is ``stat``, ``p``, ``steps`` or ``int`` (see the module
    docstring). None and NaN give ``n/a``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    x = float(value)
    if kind == "p":
        return f"{x:.2g}"
    if kind == "int":
        return f"{x:.0f}"
    if kind == "steps":
        short = f"{x / 1e6:.3g}M" if abs(x) >= 999_500 else f"{x / 1e3:.3g}k"
        return f"{x:.0f} ({short})"
    if kind != "stat":
        raise ValueError(f"unknown number kind {kind!r}")
    return f"{x:.0f}" if abs(x) >= 1000 else f"{x:.3g}"


def ci(estimate: Any, low: Any, high: Any) -> str:
    """``'6992 [6875, 7155]'``: an estimate and its CI (the estimate alone without one)."""
    if low is None or high is None or (isinstance(low, float) and math.isnan(low)):
        return fmt(estimate)
    return f"{fmt(estimate)} [{fmt(low)}, {fmt(high)}]"


def speedup_text(c: Rec) -> str:
    """A convergence comparison's median speedup, as ``analysis.stats.Estimate.text`` words
    it: ``'1.18 [0.82, 1.5]'``, ``'> 1.6'`` (CI unbounded above), ``'at least 2.1'`` (the
    estimate itself is at the largest speedup the metric's floor lets it show: the true one
    may be larger) or ``'1.4 [0.9, 2] (CI capped at max)'`` (a CI end cut back to that
    largest speedup). A slowdown is never "at least". Summaries exported before this rule
    flagged ``floor_limited`` where only the CI reached the limit; the rule is applied to the
    numbers here, whatever the flag says."""
    est, low = c.get("speedup_median_estimate"), c.get("speedup_median_ci_low")
    if est is None:
        return str(c.get("speedup_median", "n/a"))
    limit = c.get("max_speedup_median")
    if limit is not None and est > 1.0 and est >= limit * (1.0 - 1e-9):
        return "at least " + fmt(est)
    if not c.get("speedup_median_bounded", True):
        return "> " + fmt(c.get("speedup_median_lower_bound"))
    high = c.get("speedup_median_ci_high")
    if limit is not None and high is not None and not math.isnan(high) and high > limit:
        return ci(est, low, limit) + " (CI capped at max)"
    return ci(est, low, high)


def seeds_text(seeds: Iterable[int]) -> str:
    """``'162..181'`` for a run of consecutive seeds (more than two), else ``'42, 50'``."""
    s = sorted(set(int(x) for x in seeds))
    if len(s) > 2 and s[-1] - s[0] == len(s) - 1:
        return f"{s[0]}..{s[-1]}"
    return ", ".join(map(str, s))


def label(group: str, setting: str | None) -> str:
    """A group with the setting that tells it apart: ``'A2-0 [population = 250]'``."""
    return f"{group} [{setting}]" if setting else group


def arm(group: str) -> str:
    """A group's arm: the last part of its label (``B/ppo/evolved`` -> ``evolved``)."""
    return group.rsplit("/", 1)[-1]


def holm_text(r: Rec) -> str:
    """``'Holm p=1 (B, 15)'``: a record's Holm-corrected p with its family and size."""
    fam = r.get("holm_family")
    where = f" ({fam}, {r['holm_family_size']})" if fam and r.get("holm_family_size") else ""
    return f"Holm p={fmt(r.get('p_holm'), 'p')}{where}"


def measure_word(summary_row: Rec) -> str:
    """``'return'`` or ``'length'``: the unshaped measure a training group's ``final`` is in
    (the summary's ``measure`` field, ``'return >= -110'``, is present only off CartPole)."""
    return str(summary_row.get("measure") or "length").split()[0]


# ---------------------------------------------------------------------------------- sections
def design_lines(name: str, rep: Rec) -> list[str]:
    """Store totals, and per group its runs, seeds, population x generations (searches) or
    trainings, budget, env and algo (trainings)."""
    st = rep.get("store", {})
    out = [f"{name}  design  store  runs {st.get('n_runs')}  evaluations {st.get('n_evaluations')}"
           f"  trainings {st.get('n_trainings')}"]
    runs = rep.get("runs", [])
    pop = {d["group_label"]: d.get("pop_size") for d in rep.get("diversity_by_group", [])
           if d.get("generation") == 0}
    train = {s["group"]: s for s in rep.get("training", {}).get("summary", [])}
    for g in rep.get("groups", []):
        mine = [r for r in runs if r["group"] == g["group"]]
        line = (f"{name}  design  {label(g['group'], g.get('setting'))}  {g.get('kinds')}"
                f"  runs {g.get('n_runs')}  run seeds {seeds_text(r['seed'] for r in mine)}")
        if g.get("n_evaluations"):
            gens = ",".join(str(x) for x in sorted({r["n_generations"] for r in mine}))
            line += (f"  population {fmt(pop.get(g['group']), 'int')} x generations {gens}"
                     f"  evaluations {g['n_evaluations']}")
        if g.get("n_trainings"):
            line += f"  trainings {g['n_trainings']}"
        if g["group"] in train:
            s = train[g["group"]]
            line += f"  budget {fmt(s.get('budget'), 'steps')} steps  env {s.get('env')}  algo {s.get('algo')}"
        out.append(line)
    return out


def search_lines(name: str, rep: Rec) -> list[str]:
    """Per search group its best-of-run fitness (median, IQM [CI], mean, max) and every
    search comparison (evolution vs random; A's settings pairwise)."""
    evo = rep.get("evolution") or {}
    out = [f"{name}  search  {label(s['group'], s.get('setting'))}  n {s['n']}"
           f"  median {fmt(s['median'])}  IQM {ci(s['iqm'], s.get('iqm_ci_low'), s.get('iqm_ci_high'))}"
           f"  mean {fmt(s['mean'])}  max {fmt(s['max'])}" for s in evo.get("summary", [])]
    for c in evo.get("comparisons", []):
        out.append(f"{name}  search  {label(c['a'], c.get('a_setting'))} vs "
                   f"{label(c['b'], c.get('b_setting'))}  {c['measure']}  {test_text(c)}")
    return out


def test_text(c: Rec) -> str:
    """A two-group test's result: test, p, Holm p, A12, median difference and both medians."""
    return (f"{c.get('test', 'Mann-Whitney U')}  p={fmt(c.get('p'), 'p')}  {holm_text(c)}"
            f"  A12 {fmt(c.get('a12'))} ({c.get('magnitude')})  median diff {fmt(c.get('median_diff'))}"
            f"  medians {fmt(c.get('median_a'))} vs {fmt(c.get('median_b'))}")


def best_lines(name: str, rep: Rec) -> list[str]:
    """The best stored expression of each search group (raw, infix, simplified) and the
    behaviour and structure clusters' best and representative expressions."""
    out: list[str] = []
    best = rep.get("best_expressions", [])
    for s in rep.get("evolution", {}).get("summary", []):
        rows = sorted((b for b in best if b.get("group_label") == s["group"]), key=lambda b: b["rank"])
        if not rows:
            out.append(f"{name}  best  {s['group']}  not among the {len(best)} best expressions")
            continue
        b, head = rows[0], f"{name}  best  {s['group']}  rank {rows[0]['rank']}"
        out.append(f"{head}  fitness {fmt(b.get('fitness'))}  size {b.get('size')}  raw {b.get('expr')}")
        out.append(f"{head}  infix {b.get('infix')}")
        out.append(f"{head}  simplified {b.get('simplified')}")
    for kind, clusters in (rep.get("clusters") or {}).items():
        for c in clusters:
            out.append(f"{name}  cluster  {kind} {c['cluster']}  size {c['size']}"
                       f"  best fitness {fmt(c.get('best_fitness'))}  mean fitness {fmt(c.get('mean_fitness'))}"
                       f"  best {c.get('best') or c.get('best_expr')}"
                       f"  representative {c.get('representative') or c.get('representative_expr')}")
    return out


def training_lines(name: str, rep: Rec) -> list[str]:
    """Per training group its final measure (median, IQM [CI]) and AUC, and per metric its
    floor, successes/n, KM median and ERT of steps to threshold."""
    tr = rep.get("training") or {}
    conv = tr.get("convergence") or tr.get("summary", [])
    out: list[str] = []
    for s in tr.get("summary", []):
        g = label(s["group"], s.get("setting"))
        thr = f"  measure {s['measure']}" if s.get("measure") else ""
        out.append(f"{name}  training  {g}  final median {measure_word(s)} {fmt(s.get('final_median'))}"
                   f"  IQM {ci(s.get('final_iqm'), s.get('final_iqm_ci_low'), s.get('final_iqm_ci_high'))}"
                   f"  AUC median {fmt(s.get('auc_median'))}{thr}")
        for c in (c for c in conv if c["group"] == s["group"]):
            km = (f"not reached (> {fmt(c.get('budget'), 'int')})" if c.get("km_median_censored")
                  else fmt(c.get("km_median"), "steps"))
            out.append(f"{name}  training  {g}  {metric_text(c)}  successes {c['successes']}/{c['n']}"
                       f"  KM median {km}  ERT {fmt(c.get('ert'), 'steps')}")
    return out


def metric_text(r: Rec) -> str:
    """``'trailing-100 (floor 47500)'``: a record's metric and the floor it can measure."""
    floor = f" (floor {fmt(r['floor'], 'int')})" if r.get("floor") is not None else ""
    return f"{r.get('metric', 'trailing-100')}{floor}"


def reward_scale_lines(name: str, rep: Rec) -> list[str]:
    """The reward-scale controls: a shaped arm against its constant control and the baseline."""
    out = []
    for r in (rep.get("training") or {}).get("reward_scale", []):
        out.append(f"{name}  reward-scale  {r['metric']}  {label(r['group'], r.get('setting'))} vs control "
                   f"{r['control']}, baseline {r['baseline']}  KM medians "
                   f"{fmt(r.get('km_median_group'), 'steps')} / {fmt(r.get('km_median_control'), 'steps')}"
                   f" / {fmt(r.get('km_median_baseline'), 'steps')}  log-rank Holm p vs baseline "
                   f"{fmt(r.get('logrank_p_holm_baseline'), 'p')}, vs control "
                   f"{fmt(r.get('logrank_p_holm_control'), 'p')}  verdict {r.get('verdict')}")
    return out


def relevant(a: str, b: str, family_arms: set[str]) -> bool:
    """Whether a comparison of groups ``a`` and ``b`` is printed: against the family's
    ``none`` arm, a pair of :data:`EXTRA_PAIRS`, or any pair of a family without ``none``."""
    pair = {arm(a), arm(b)}
    return BASELINE_ARM not in family_arms or BASELINE_ARM in pair or frozenset(pair) in EXTRA_PAIRS


def _family_arms(rep: Rec) -> dict[str, set[str]]:
    """Training family -> the arms of its groups."""
    out: dict[str, set[str]] = {}
    for s in (rep.get("training") or {}).get("summary", []):
        out.setdefault(s["family"], set()).add(arm(s["group"]))
    return out


def comparison_lines(name: str, rep: Rec) -> list[str]:
    """Final-training comparisons (final, auc, time) and convergence comparisons per metric
    (median speedup [CI], p, Holm p, the largest speedup the metric can show)."""
    tr = rep.get("training") or {}
    arms = _family_arms(rep)
    out = []
    for c in tr.get("comparisons", []):
        if relevant(c["a"], c["b"], arms.get(c["family"], set())):
            out.append(f"{name}  compare  {label(c['a'], c.get('a_setting'))} vs "
                       f"{label(c['b'], c.get('b_setting'))}  {c['measure']}  {test_text(c)}")
    for c in tr.get("convergence_comparisons", []):
        if relevant(c["base"], c["new"], arms.get(c["family"], set())):
            out.append(f"{name}  converge  {label(c['new'], c.get('new_setting'))} vs "
                       f"{label(c['base'], c.get('base_setting'))}  {metric_text(c)}"
                       f"  speedup {speedup_text(c)}  {c.get('test', 'test')} p={fmt(c.get('p'), 'p')}"
                       f"  {holm_text(c)}  max speedup {fmt(c.get('max_speedup_median'))}"
                       f"  log-rank p={fmt(c.get('logrank_p'), 'p')} Holm {fmt(c.get('logrank_p_holm'), 'p')}")
    return out


SECTIONS = (design_lines, search_lines, best_lines, training_lines, reward_scale_lines,
            comparison_lines)


def dir_lines(name: str, rep: Rec) -> list[str]:
    """Every line of one artifact dir's summary."""
    return [f"== {name} =="] + [line for section in SECTIONS for line in section(name, rep)]


def artifacts_root() -> Path:
    """``SYMREWARD_ARTIFACTS`` where set, else the folder this script is in."""
    env = os.environ.get("SYMREWARD_ARTIFACTS")
    return Path(env) if env else Path(__file__).resolve().parent


def main(root: Path | None = None, dirs: Iterable[str] = DIRS) -> int:
    """Print the lines of every dir of ``dirs`` under ``root`` (:func:`artifacts_root`);
    ``<dir>: not present`` for one without a summary.json. Returns the exit status (0)."""
    root = artifacts_root() if root is None else Path(root)
    for name in dirs:
        path = root / name / "summary.json"
        if not path.is_file():
            print(f"{name}: not present")
            continue
        print("\n".join(dir_lines(name, json.loads(path.read_text()))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
