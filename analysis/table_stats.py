"""The exported tables of the groups and their comparisons: best-of-run fitness per group and
its comparisons, the training summary, convergence per metric, the training and convergence
comparisons, the smallest detectable speedups and the reward-scale controls (declared once:
:mod:`analysis.table_spec`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .comparisons import describe_test, holm_text
from .measures import TRAILING
from .stats import TOST_MARGIN
from .table_cells import (censored, censored_text, ci, ci_cell, family_metric_section,
                          family_section, group_named, member, named, present, some,
                          speedup_cell, success_ci)
from .table_spec import Cell, Column, Record, TableSpec

__all__ = ["STATS_TABLES", "REWARD_SCALE_CONTROLS"]

#: Short for the declarations below.
C = Column


#: The training comparisons' measures in words.
_MEASURES = {"final": "final length", "auc": "AUC",
             "time": "steps to threshold (budget where not reached)"}


def _family_measure(r: Record) -> str:
    return f"family {r.get('family')}, measure {_MEASURES.get(r.get('measure'), r.get('measure'))}"


def _limit(name: str) -> Cell:
    """The largest speedup the metric can show: the number, else its text ('> budget')."""
    return lambda r: (r.get(f"max_speedup_{name}") if r.get(f"max_speedup_{name}") is not None
                      else r.get(f"max_speedup_{name}_text"))


def _km(key: str) -> Cell:
    """A KM median of the reward-scale controls: 'censored' where it was not reached."""
    return lambda r: "censored" if r.get(key) is None and r.get(f"{key}_censored") else r.get(key)


def _tost(r: Record) -> Any:
    """The TOST's Holm p, or its note's reason ('withheld') where it was not run."""
    return "withheld" if r.get("tost_note") else r.get("tost_p_holm")


def _mde_text(r: Record) -> Any:
    """The minimum detectable speedup for the terminal: 'none up to 1000x' where none is."""
    return r["mde_speedup"] if r.get("mde_speedup") is not None else "none up to 1000x"


def _mde(r: Record) -> Any:
    """The minimum detectable speedup, or 'none' where none up to 1000x is."""
    return r.get("mde_speedup") if r.get("mde_speedup") is not None else "none"


#: Columns the convergence comparisons, their power and the primary comparisons share.
_TEST_WHY = C("test", "test (why)", latex="test (why)", text=describe_test, value=describe_test,
              width=0.16, shared=True)
_SPEEDUP_MEDIAN = C("speedup_median", "speedup (median) [95% CI]",
                    latex="speedup (median)\n[95% CI]", kind="num", value=speedup_cell("median"))
_MDE_SPEEDUP = C("mde_speedup", "min. detectable speedup", latex="min. detectable\nspeedup",
                 kind="num", text=_mde_text, value=_mde)


def _comparisons(name: str, records: Callable[[Mapping[str, Any]], Sequence[Record]],
                 caption: str, *, by_measure: bool) -> TableSpec:
    """The comparisons of pairs of groups (evolution; training, per measure)."""
    return TableSpec(name, records, (
        C("family"), *([C("measure")] if by_measure else []),
        C("a", latex="group A", text=named("a"), value=member("a")),
        C("b", latex="group B", text=named("b"), value=member("b")),
        C("test", "test (why)", text=describe_test),
        C("n_a"), C("n_b"),
        C("runs", latex="runs\nA / B", value=lambda r: f"{r['n_a']} / {r['n_b']}",
          terminal=False),
        C("median_a", latex="median\nA", kind="num"),
        C("median_b", latex="median\nB", kind="num"),
        C("test", latex="test (why)", value=describe_test, width=0.16, shared=True,
          terminal=False),
        C("statistic", latex="statis-\ntic", kind="num"), C("p", latex="p", kind="p"),
        C("p_holm", latex="p\n(Holm)", kind="p"),
        C("holm", "Holm family", latex="Holm family", text=holm_text, value=holm_text,
          shared=True),
        C("a12", latex="A12", kind="rate"), C("magnitude", latex="effect")),
        caption=caption, section=_family_measure if by_measure else family_section)


EVOLUTION_SUMMARY = TableSpec(
    "evolution_summary", lambda report: report["evolution"]["summary"], (
        C("group", latex="group", value=group_named), C("setting", when=some("setting")),
        C("n", "runs", latex="runs", kind="int"), C("median", latex="median", kind="num"),
        C("iqm", latex="IQM [95% CI]", kind="num", value=ci("iqm")),
        C("iqm_ci", "IQM 95% CI", text=ci_cell("iqm")),
        C("mean", latex="mean", kind="num"), C("max", latex="max", kind="num")),
    caption="Best-of-run fitness per group (IQM with 95% bootstrap CI).")

TRAINING_SUMMARY = TableSpec(
    "training_summary", lambda report: report["training"]["summary"], (
        C("group", latex="group", value=member("group")), C("setting", when=some("setting")),
        C("algo"), C("env"), C("measure", when=present("measure")),
        C("n", latex="runs", kind="int"), C("successes", f"successes ({TRAILING})"),
        C("success_rate", "success rate", latex="success rate\n[95% CI]", kind="rate",
          value=ci("success_rate", "success_ci_low", "success_ci_high")),
        C("success_ci", f"success 95% CI ({TRAILING})", text=success_ci),
        C("km_median", f"KM median ({TRAILING})", latex="KM median\n(steps)", kind="num",
          text=censored_text("km_median"), value=censored("km_median")),
        C("ert", f"ERT ({TRAILING})", latex="ERT\n(steps)", kind="num",
          text=censored_text("ert"), value=censored("ert")),
        C("final_iqm", "final IQM", latex="final length\nIQM [95% CI]", kind="num",
          value=ci("final_iqm")),
        C("final_ci", "final 95% CI", text=ci_cell("final_iqm")),
        C("auc_iqm", "AUC IQM", latex="AUC\nIQM [95% CI]", kind="num", value=ci("auc_iqm")),
        C("auc_ci", "AUC 95% CI", text=ci_cell("auc_iqm"))),
    caption=f"Training: success rate (Wilson CI), Kaplan-Meier median and ERT of steps to "
            f"threshold under the {TRAILING} metric, final performance and AUC (IQM, 95% "
            f"bootstrap CI).",
    section=family_section)

CONVERGENCE = TableSpec(
    "convergence", lambda report: report["training"].get("convergence", []), (
        C("group", latex="group", value=member("group")), C("metric", latex="metric"),
        C("floor", "floor (steps)", latex="floor\n(steps)", kind="int"),
        C("budget", latex="budget\n(steps)", kind="int", shared=True), C("n"),
        C("successes", latex="successes\n/ runs", value=lambda r: f"{r['successes']} / {r['n']}"),
        C("success_rate", latex="success rate\n[95% CI]", kind="rate",
          value=ci("success_rate", "success_ci_low", "success_ci_high")),
        C("success_ci", "success 95% CI", text=success_ci),
        C("km_median", "KM median", latex="KM median\n(steps)", kind="num",
          text=censored_text("km_median"), value=censored("km_median")),
        C("ert", "ERT", latex="ERT\n(steps)", kind="num", text=censored_text("ert"),
          value=censored("ert"))),
    caption="Steps to threshold under each convergence metric (trailing-100: mean length of "
            "the last 100 training episodes; trailing-10: of the last 10; eval: mean of the "
            "periodic greedy evaluation): success rate (Wilson CI), Kaplan-Meier median, ERT, "
            "and the metric's floor, the smallest step at which it can register at all.",
    section=family_section)

CONVERGENCE_COMPARISONS = TableSpec(
    "convergence_comparisons",
    lambda report: report["training"]["convergence_comparisons"], (
        C("family"), C("metric"),
        C("base", latex="base", text=named("base"), value=member("base")),
        C("new", latex="new", text=named("new"), value=member("new")),
        C("floor", "floor (steps)"),
        _TEST_WHY,
        C("p"), C("p_holm", latex="p\n(Holm)", kind="p"),
        C("holm", "Holm family", latex="Holm family", text=holm_text, value=holm_text,
          shared=True),
        C("logrank_z"), C("logrank_p"), C("logrank_p_holm"),
        _SPEEDUP_MEDIAN,
        C("max_speedup_median_text", "max shown (median)", latex="max\nshown", kind="num",
          value=_limit("median")),
        C("speedup_ert", "speedup (ERT) [95% CI]", latex="speedup (ERT)\n[95% CI]", kind="num",
          value=speedup_cell("ert")),
        C("max_speedup_ert_text", "max shown (ERT)", latex="max\nshown", kind="num",
          value=_limit("ert")),
        C("speedup_bootstrap", "CI bootstrap", latex="CI\nbootstrap", shared=True),
        C("tost_p_holm", f"TOST p (Holm, +-{100 * TOST_MARGIN:g}%)", latex="TOST p\n(Holm)",
          kind="p", value=_tost),
        C("verdict", "verdict", latex="verdict")),
    caption="Steps to threshold, per convergence metric: log-rank test, or where the two "
            "groups share their training seeds the paired sign test (which arm reached the "
            "threshold first, per shared seed: the log-rank test stratified by seed), "
            "Holm-corrected over the family named, per metric; speedup of new over base (ratio "
            "of KM medians, ratio of ERTs; 95% percentile bootstrap CI, not Holm-adjusted, "
            "resampling seeds jointly in both arms where they are paired by seed ('CI "
            "bootstrap: paired'), else each arm on its own; '>' marks a lower bound). A metric "
            "cannot register before its floor, so no speedup above base / floor ('max shown') "
            "can appear: 'at least' marks a speedup whose estimate is at that limit, "
            "'(capped)' a CI cut back to it; n/a: the new group never reached the threshold. "
            "TOST: two one-sided t tests on log steps to threshold (paired over the shared "
            "seeds, else Welch) that the speedup lies within [1/1.1, 1.1] (+-10%, symmetric on "
            "the log scale), Holm-corrected like p; 'withheld' where a run that never reached "
            "the threshold leaves a difference unknown. Verdict: faster / slower where the "
            "test rejects after Holm, equivalent within 10% where the TOST does, else "
            "inconclusive.",
    section=family_metric_section)

CONVERGENCE_POWER = TableSpec(
    # beside the comparisons: the smallest speedup their seeds and Holm family could detect
    "convergence_power", lambda report: report["training"].get("convergence_power", []), (
        C("family"), C("metric"), C("base", latex="base", value=member("base")),
        C("holm", "Holm family", text=holm_text),
        C("mde_n", "seeds", latex="seeds", kind="int"),
        C("holm", latex="Holm family", value=holm_text, shared=True, terminal=False),
        C("mde_level", "alpha / m (Bonferroni)", latex="alpha / m", kind="num"),
        C("mde_power", "power", latex="power", kind="rate", shared=True),
        _MDE_SPEEDUP,
        C("mde_method", "method", latex="method", shared=True)),
    caption="Minimum detectable speedup of each convergence comparisons table: the smallest "
            "speedup over the base group its test detects with 80% power at alpha / m, m the "
            "size of its Holm family (Bonferroni, Holm's first step: conservative for the "
            "later steps). Paired by seed: the paired sign test simulated from the base "
            "group's own runs (2000 simulated experiments, new arm = independently drawn base "
            "runs with their steps divided by the speedup; runs that never reached the "
            "threshold stay censored); unpaired: the normal approximation on log steps with "
            "the base group's SD. 'none': no speedup up to 1000x (too few seeds for alpha / m, "
            "or too many censored runs).",
    section=family_metric_section)

REWARD_SCALE_CONTROLS = TableSpec(
    # does a function beat its own constant (same mean shaping term)? see analysis.controls
    "reward_scale_controls", lambda report: report["training"].get("reward_scale", []), (
        C("family"), C("metric"), C("group", latex="group", value=member("group")),
        C("control", latex="constant\ncontrol", value=member("control")), C("baseline"),
        C("km_median_group", "KM median", latex="KM median", kind="num",
          value=_km("km_median_group")),
        C("km_median_control", "KM median (constant)", latex="KM median\n(constant)",
          kind="num", value=_km("km_median_control")),
        C("km_median_baseline", "KM median (none)", latex="KM median\n(none)", kind="num",
          value=_km("km_median_baseline")),
        C("test", latex="test", shared=True),
        C("p_holm_baseline", "p vs none (Holm)", latex="p vs none\n(Holm)", kind="p"),
        C("p_holm_control", "p vs constant (Holm)", latex="p vs const.\n(Holm)", kind="p"),
        C("logrank_p_holm_baseline", "log-rank p vs none (Holm)"),
        C("logrank_p_holm_control", "log-rank p vs constant (Holm)"),
        C("holm", "Holm family", latex="Holm family", text=holm_text, value=holm_text,
          shared=True),
        C("verdict", "gain is", latex="gain is")),
    caption="Reward-scale controls: does a shaping function beat both no shaping and a "
            "constant with its mean shaping term? Kaplan-Meier median steps to threshold per "
            "convergence metric; p-values of the paired sign test over the shared seeds where "
            "the groups are paired by seed, else of the log-rank test, Holm-corrected; "
            "'censored': the median was not reached.",
    section=family_metric_section)

PRIMARY_COMPARISONS = TableSpec(
    # what the experiment registered before it ran (its TOML's [primary]); see analysis.primary
    "primary_comparisons", lambda report: report["training"].get("primary", []), (
        C("metric"),
        C("new", "arm", latex="arm", text=named("new"), value=member("new")),
        C("base", "reference", latex="reference", text=named("base"), value=member("base")),
        _TEST_WHY,
        C("n_pairs", "pairs", latex="pairs", kind="int"),
        _SPEEDUP_MEDIAN,
        C("p_holm", "p (Holm, primary)", latex="p\n(Holm)", kind="p"),
        C("tost_p_holm", "TOST p (Holm)", latex="TOST p\n(Holm)", kind="p", value=_tost),
        C("tost_margin", "TOST margin", latex="TOST\nmargin", kind="rate", shared=True),
        _MDE_SPEEDUP,
        C("verdict", "verdict", latex="verdict")),
    caption="Primary comparisons, registered in the experiment's definition before it ran "
            "(symreward experiment show NAME): steps to threshold under the registered metric "
            "of each arm against its reference on the shared seeds (the paired sign test; "
            "speedup = ratio of Kaplan-Meier medians with its paired bootstrap 95% CI), Holm's "
            "correction over the primary comparisons of the experiment alone, TOST of "
            "equivalence within the registered margin, and the smallest speedup the family "
            "detects with 80% power. Every other comparison is secondary.",
    section=lambda r: f"experiment {r.get('experiment')} (registered)")

#: The tables of this module, in the report's order.
STATS_TABLES = (
    PRIMARY_COMPARISONS,
    EVOLUTION_SUMMARY,
    _comparisons(
        "evolution_comparisons", lambda report: report["evolution"]["comparisons"],
        "Best-of-run fitness: two-sided Wilcoxon signed-rank test over the shared seeds where "
        "two groups share their run seeds, else Mann-Whitney U (statistic: W or U); p "
        "Holm-corrected over the family named; Vargha-Delaney A12.", by_measure=False),
    TRAINING_SUMMARY, CONVERGENCE,
    _comparisons(
        "training_comparisons", lambda report: report["training"]["comparisons"],
        "Training: two-sided Wilcoxon signed-rank test over the shared seeds where two groups "
        "share their training seeds (for steps to threshold the paired sign test: the pairs "
        "in which A reached the threshold first), else Mann-Whitney U; p Holm-corrected over "
        "the family named, per measure; Vargha-Delaney A12.", by_measure=True),
    CONVERGENCE_COMPARISONS, CONVERGENCE_POWER)
