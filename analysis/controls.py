"""Controls for what shaping is not: does a function beat its own constant?

A constant-control arm (group ``<arm>_const``, written by experiments B and C) trains with the
shaping replaced by a constant equal to the arm's recorded mean shaping term: same reward scale,
no information about the states. For every arm with such a control and an unshaped baseline in
its family (:func:`analysis.grouping.is_baseline`), a two-sided test (Holm over the family's
tests) says whether the arm reaches the threshold sooner than the baseline and than its
control: the paired sign test over the shared seeds where the two groups are paired by seed
(:func:`analysis.stats.pairing`: B's and C's final trainings share their seeds by design), else
the log-rank test (which the rows also carry, as ``logrank_*``, in either case). The verdict
is:

* ``shaping``: it beats both: the gain is more than reward scale;
* ``reward scale``: it beats no shaping but not its own constant: the gain is reward scale;
* ``no gain``: it does not beat no shaping;
* ``n/a``: no training of the three groups reached the threshold (the tests have no data).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from . import stats

__all__ = ["CONST_SUFFIX", "reward_scale_controls", "shaping_mode_of"]

#: Suffix of a constant-control group: ``B/ppo/evolved_const`` controls ``B/ppo/evolved``.
CONST_SUFFIX = "_const"


def shaping_mode_of(config: Mapping[str, Any]) -> str:
    """The shaping mode a stored run config names (``additive`` where it names none: the only
    mode before potential-based shaping existed). Reads a search config
    (``training.shaping_mode``) or a train run's (``shaping_mode``)."""
    training = config.get("training")
    if isinstance(training, Mapping) and isinstance(training.get("shaping_mode"), str):
        return str(training["shaping_mode"])
    mode = config.get("shaping_mode")
    return str(mode) if isinstance(mode, str) else "additive"


def _beats(test: tuple[float, float], p_holm: float, alpha: float) -> bool:
    """``test``: (direction, p), direction > 0 where the arm reaches the threshold sooner."""
    z, _ = test
    return bool(p_holm < alpha and z > 0)


Sample = tuple[np.ndarray, np.ndarray, np.ndarray | None]


def _test(a: Sample, b: Sample, declared: bool | None) -> dict[str, Any]:
    """The test of arm ``a`` against group ``b`` (times, reached, seeds or None): the paired
    sign test over the shared seeds where :func:`analysis.stats.pairing` pairs them, else the
    log-rank test. ``direction`` > 0 where a reaches the threshold sooner (the log-rank z; the
    pairs a reached first minus those b did)."""
    z, p_logrank = stats.logrank(a[0], a[1], b[0], b[1])
    pair = (stats.pairing(a[2], b[2], declared=declared) if a[2] is not None
            and b[2] is not None else stats.Pairing(False, (), "unpaired: no seeds"))
    out = {"logrank": (z, p_logrank), "paired": pair.paired, "reason": pair.reason,
           "n_pairs": len(pair.seeds), "test": stats.LOGRANK, "direction": z, "p": p_logrank,
           "first": None}
    if pair.paired:
        arm = [stats.matched(v, a[2], pair.seeds) for v in a[:2]]
        other = [stats.matched(v, b[2], pair.seeds) for v in b[:2]]
        first_a, first_b, p = stats.paired_sign_test(*arm, *other)
        out.update(test=stats.SIGN, direction=float(first_a - first_b), p=p,
                   first=(first_a, first_b))
    return out


def reward_scale_controls(
    measures: pd.DataFrame, *, family_of: Callable[[str], str],
    is_baseline: Callable[[str], bool], alpha: float = 0.05, time: str = "time",
    reached: str = "reached", seed: str = "seed",
    declared: Callable[[str, str], bool | None] | None = None,
) -> list[dict[str, Any]]:
    """One row per (arm, its constant control, the family's baseline), see the module docstring.

    Args:
        measures: one row per training with columns ``group``, ``time`` (steps to threshold,
            the budget where never reached), ``reached`` and, optionally, ``seed`` (names
            configurable); without seeds every test is the log-rank test.
        family_of, is_baseline: the report's grouping rules.
        alpha: family-wise error rate of Holm's correction.
        declared: (a, b) -> the design's pairing flag (:func:`analysis.comparisons.
            declared_pairing`), None where it says nothing.
    """
    groups = list(dict.fromkeys(measures["group"]))
    with_seeds = seed in measures.columns

    def sample(label: str) -> Sample:
        part = measures[measures["group"] == label]
        return (part[time].to_numpy(dtype=float), part[reached].to_numpy(dtype=bool),
                part[seed].to_numpy(dtype=np.int64) if with_seeds else None)

    def flag(a: str, b: str) -> bool | None:
        return None if declared is None else declared(a, b)

    triples = _triples(groups, family_of, is_baseline)
    tests = []
    for arm, control, baseline in triples:
        a = sample(arm)
        tests.append((_test(a, sample(baseline), flag(arm, baseline)),
                      _test(a, sample(control), flag(arm, control))))
    rows = []
    for family in dict.fromkeys(family_of(t[0]) for t in triples):
        mine = [i for i, t in enumerate(triples) if family_of(t[0]) == family]
        # the verdict's tests (paired where paired), and the log-rank tests on their own
        adjusted, _ = stats.holm([tests[i][j]["p"] for i in mine for j in (0, 1)], alpha=alpha)
        logrank, _ = stats.holm([tests[i][j]["logrank"][1] for i in mine for j in (0, 1)],
                                alpha=alpha)
        for n, i in enumerate(mine):
            rows.append({"family": family, **_row(
                triples[i], tests[i], (adjusted[2 * n], adjusted[2 * n + 1]),
                (logrank[2 * n], logrank[2 * n + 1]), sample, alpha)})
    return rows


def _triples(groups: Sequence[str], family_of: Callable[[str], str],
             is_baseline: Callable[[str], bool]) -> list[tuple[str, str, str]]:
    """(arm, control, baseline) for every arm whose control and family baseline are present."""
    out = []
    for control in groups:
        if not control.endswith(CONST_SUFFIX):
            continue
        arm = control[: -len(CONST_SUFFIX)]
        baseline = next((g for g in groups if family_of(g) == family_of(control)
                         and is_baseline(g)), None)
        if arm in groups and baseline is not None:
            out.append((arm, control, baseline))
    return out


def _row(triple: tuple[str, str, str], tests: tuple[dict[str, Any], dict[str, Any]],
         p_holm: tuple[float, float], logrank_holm: tuple[float, float],
         sample: Callable[[str], Sample], alpha: float) -> dict[str, Any]:
    arm, control, baseline = triple
    medians = {g: stats.km_median(*sample(g)[:2]) for g in triple}
    any_reached = any(sample(g)[1].any() for g in triple)
    beats_base = _beats((tests[0]["direction"], tests[0]["p"]), p_holm[0], alpha)
    beats_const = _beats((tests[1]["direction"], tests[1]["p"]), p_holm[1], alpha)
    if not any_reached:
        verdict = "n/a"
    elif not beats_base:
        verdict = "no gain"
    else:
        verdict = "shaping" if beats_const else "reward scale"
    row: dict[str, Any] = {"group": arm, "control": control, "baseline": baseline}
    for name, value in zip(("group", "control", "baseline"), medians.values()):
        # null where the median is not reached (half or more censored), flagged separately
        row[f"km_median_{name}"] = None if math.isinf(value) else value
        row[f"km_median_{name}_censored"] = math.isinf(value)
    for name, test, p_adj in (("baseline", tests[0], p_holm[0]),
                              ("control", tests[1], p_holm[1])):
        row.update({f"test_{name}": test["test"], f"test_reason_{name}": test["reason"],
                    f"paired_{name}": test["paired"], f"n_pairs_{name}": test["n_pairs"],
                    f"p_{name}": float(test["p"]), f"p_holm_{name}": float(p_adj),
                    f"arm_first_{name}": None if test["first"] is None else test["first"][0],
                    f"other_first_{name}": None if test["first"] is None else test["first"][1]})
    return {
        **row,
        "logrank_z_baseline": tests[0]["logrank"][0],
        "logrank_p_holm_baseline": float(logrank_holm[0]),
        "logrank_z_control": tests[1]["logrank"][0],
        "logrank_p_holm_control": float(logrank_holm[1]),
        "beats_baseline": beats_base, "beats_control": beats_const, "verdict": verdict,
    }


def reward_scale_by_metric(
    times: pd.DataFrame, *, family_of: Callable[[str], str],
    is_baseline: Callable[[str], bool], alpha: float = 0.05,
    declared: Callable[[str, str], bool | None] | None = None,
) -> list[dict[str, Any]]:
    """:func:`reward_scale_controls` under each convergence metric of ``times`` (one row per
    training and metric: ``group``, ``metric``, ``time``, ``reached``), rows tagged with it."""
    if times.empty:
        return []
    return [{"metric": str(metric), **row}
            for metric, part in times.groupby("metric", sort=False)
            for row in reward_scale_controls(part, family_of=family_of, is_baseline=is_baseline,
                                             alpha=alpha, declared=declared)]
