"""Write a report's tables as LaTeX files and the store's figures as PNG files."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping

import numpy as np

from symreward.analysis import curves, figures, latex
from symreward.analysis.latex import Bound, Column
from symreward.analysis.expressions import parse_stored
from symreward.analysis.load import Store
from symreward.analysis.envs import spec_named
from symreward.analysis.report import TRAILING, env_families, families, family_of, group_envs
from symreward.analysis.comparisons import describe_test, holm_text
from symreward.analysis.settings import parameter_labels

#: Captions of the LaTeX tables, by table name.
CAPTIONS = {
    "runs": "Runs in the store.",
    "best_expressions": "Best distinct expressions (simplified where sympy agrees with the tree).",
    "clusters_behaviour":
        "Expressions clustered by behaviour (RMS output distance on probe states).",
    "clusters_structure": "Expressions clustered by structure (tree edit distance).",
    "diversity": "Population diversity per generation (mean over runs).",
    "bloat": "Size, depth and bloat per generation (mean over runs).",
    "evolution_summary": "Best-of-run fitness per group (IQM with 95% bootstrap CI).",
    "evolution_comparisons":
        "Best-of-run fitness: two-sided Wilcoxon signed-rank test over the shared seeds where "
        "two groups share their run seeds, else Mann-Whitney U (statistic: W or U); p "
        "Holm-corrected over the family named; Vargha-Delaney A12.",
    "training_summary":
        f"Training: success rate (Wilson CI), Kaplan-Meier median and ERT of steps to "
        f"threshold under the {TRAILING} metric, final performance and AUC (IQM, 95% bootstrap "
        f"CI).",
    "convergence":
        "Steps to threshold under each convergence metric (trailing-100: mean length of the "
        "last 100 training episodes; trailing-10: of the last 10; eval: mean of the periodic "
        "greedy evaluation): success rate (Wilson CI), Kaplan-Meier median, ERT, and the "
        "metric's floor, the smallest step at which it can register at all.",
    "training_comparisons":
        "Training: two-sided Wilcoxon signed-rank test over the shared seeds where two groups "
        "share their training seeds (for steps to threshold the paired sign test: the pairs in "
        "which A reached the threshold first), else Mann-Whitney U; p Holm-corrected over the "
        "family named, per measure; Vargha-Delaney A12.",
    "convergence_comparisons":
        "Steps to threshold, per convergence metric: log-rank test, or where the two groups "
        "share their training seeds the paired sign test (which arm reached the threshold "
        "first, per shared seed: the log-rank test stratified by seed), Holm-corrected over "
        "the family named, per metric; speedup of new over base (ratio of KM medians, ratio "
        "of ERTs; 95% percentile bootstrap CI, not Holm-adjusted, resampling seeds jointly in "
        "both arms where they are paired by seed ('CI bootstrap: paired'), else each arm on "
        "its own; '>' marks a lower bound). A metric cannot register before its floor, so "
        "no speedup above base / floor ('max shown') can appear: 'at least' marks a speedup "
        "whose estimate is at that limit, '(capped)' a CI cut back to it; n/a: the new group "
        "never reached the threshold. TOST: two one-sided t tests on log steps to threshold "
        "(paired over the shared seeds, else Welch) that the speedup lies within "
        "[1/1.1, 1.1] (+-10%, symmetric on the log scale), Holm-corrected like p; "
        "'withheld' where a run that never reached the threshold leaves a difference unknown. "
        "Verdict: faster / slower where the test rejects after Holm, equivalent within 10% "
        "where the TOST does, else inconclusive.",
    "convergence_power":
        "Minimum detectable speedup of each convergence comparisons table: the smallest "
        "speedup over the base group its test detects with 80% power at alpha / m, m the "
        "size of its Holm family (Bonferroni, Holm's first step: conservative for the later "
        "steps). Paired by seed: the paired sign test simulated from the base group's own "
        "runs (2000 simulated experiments, new arm = independently drawn base runs with "
        "their steps divided by the speedup; runs that never reached the threshold stay "
        "censored); unpaired: the normal approximation on log steps with the base group's "
        "SD. 'none': no speedup up to 1000x (too few seeds for alpha / m, or too many "
        "censored runs).",
    "reward_scale_controls":
        "Reward-scale controls: does a shaping function beat both no shaping and a constant "
        "with its mean shaping term? Kaplan-Meier median steps to threshold per convergence "
        "metric; p-values of the paired sign test over the shared seeds where the groups "
        "are paired by seed, else of the log-rank test, Holm-corrected; 'censored': the "
        "median was not reached.",
    "fitness_validity_viable":
        "Fitness validity over the viable trees: as the fitness validity table, over the "
        "candidates whose final training reached the threshold under each measure (for AUC, "
        "under trailing-100), so each measure has its own n; separating catastrophic trees "
        "from the rest, which decides the table over all candidates, plays no part here.",
    "winners_curse":
        "Winner's curse: each run's best distinct trees re-scored on held-out seeds the search "
        "never trained with (search.rescore_top, search.rescore_seeds); selected at: the "
        "fitness the search selected them at; gap: selected minus re-scored (how much of the "
        "selected score was the seeds' luck); the run's pick is its best re-scored tree.",
    "fitness_validity":
        "Fitness validity (experiment V): Spearman's rank correlation between each fitness "
        "setting (schedule, fitness-run steps) and the candidates' final trainings, with a "
        "paired bootstrap 95% CI over the candidates. Final measures: minus the Kaplan-Meier "
        "median over the seeds of the steps to threshold under each convergence metric (a "
        "median not reached ranks last) and the area under the trailing-100 learning curve; "
        "rho > 0: a higher fitness goes with a better final training; n/a: undefined (fewer "
        "than 3 candidates, or constant values).",
}


def slug(text: str) -> str:
    """A file-name-safe version of a label."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "all"


def write_latex(report: Mapping[str, Any], directory: str | Path) -> list[Path]:
    """One ``<table>.tex`` per non-empty table of the report, each sized for a standard
    article's text block (:func:`publication_tables`; the document needs
    :data:`analysis.latex.PREAMBLE`). Returns the files written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in publication_tables(report, captions=CAPTIONS).items():
        path = directory / f"{name}.tex"
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


# ------------------------------------------------------------------------ publication tables
Row = Mapping[str, Any]


def _get(key: str) -> Callable[[Row], Any]:
    return lambda r: r.get(key)


def _ci(key: str, low: str | None = None, high: str | None = None) -> Callable[[Row], Any]:
    """(estimate, low, high) of ``key`` (bounds ``<key>_ci_low/high`` unless named)."""
    low, high = low or f"{key}_ci_low", high or f"{key}_ci_high"
    return lambda r: (r.get(key), r.get(low), r.get(high))


def _censored(key: str) -> Callable[[Row], Any]:
    """A KM median or ERT: the number, '> budget' where it lies beyond the budget, 'n/a' where
    no run reached the threshold."""
    def cell(r: Row) -> Any:
        if r.get(key) is not None:
            return r[key]
        if not r.get("successes"):
            return "n/a"
        return Bound("> ", r["budget"]) if r.get("budget") is not None else "n/a"
    return cell


def _km(key: str) -> Callable[[Row], Any]:
    """A KM median of the reward-scale controls: '> budget' where censored (no budget there)."""
    return lambda r: "censored" if r.get(key) is None and r.get(f"{key}_censored") else r.get(key)


def _setting_key(key: str) -> str:
    """The record key of the setting that names the group under ``key`` (report._name_groups)."""
    return "setting" if key in ("group", "group_label") else f"{key}_setting"


def _member(key: str) -> Callable[[Row], Any]:
    """A group by the setting that tells it apart (``mutation = 0.2``) where one does, else its
    label without its family (the table's section row names the family)."""
    def cell(r: Row) -> Any:
        if r.get(_setting_key(key)):
            return r[_setting_key(key)]
        label = str(r.get(key))
        family = str(r.get("family") or family_of(label))
        inside = family and label[:len(family) + 1] in (family + "/", family + "-")
        return label[len(family) + 1:] if inside else label
    return cell


def _group_named(r: Row) -> str:
    """A group outside a family section: its label, or its family and the setting that tells
    it apart (``A2: mutation = 0.2``)."""
    label = str(r.get("group"))
    return f"{r.get('family') or family_of(label)}: {r['setting']}" if r.get("setting") else label


def _family(r: Row) -> str:
    return f"family {r.get('family') or family_of(str(r.get('group_label')))}"


def _algorithm_score(r: Row) -> str:
    return f"algorithm {r.get('algo')}, score {r.get('score')}"


def _family_measure(r: Row) -> str:
    return f"family {r.get('family')}, measure {_MEASURES.get(r.get('measure'), r.get('measure'))}"


#: The training comparisons' measures in words.
_MEASURES = {"final": "final length", "auc": "AUC",
             "time": "steps to threshold (budget where not reached)"}


def _family_metric(r: Row) -> str:
    return f"family {r.get('family')}, metric {r.get('metric')}"


def _speedup(name: str) -> Callable[[Row], Any]:
    """A speedup cell from the report's numbers, in the meaning of stats.Estimate.text: 'at
    least <estimate>' only where the estimate itself is a speedup at the metric's limit
    (``floor_limited``), CI ends already capped at that limit, marked '(capped)'."""
    def cell(r: Row) -> Any:
        if r.get(f"speedup_{name}") == "n/a" or r.get(f"speedup_{name}_estimate") is None:
            return "n/a"
        est = r[f"speedup_{name}_estimate"]
        low, high = r.get(f"speedup_{name}_ci_low"), r.get(f"speedup_{name}_ci_high")
        if r.get(f"speedup_{name}_floor_limited"):
            return Bound("at least ", est)
        if not r.get(f"speedup_{name}_bounded", True):
            return Bound("> ", r.get(f"speedup_{name}_lower_bound"))
        if r.get(f"speedup_{name}_ci_capped") and low is not None and high is not None:
            return (est, low, high, "(capped)")
        return (est, low, high)
    return cell


def _mde(r: Row) -> Any:
    """The minimum detectable speedup, or 'none' where none up to 1000x is."""
    return r.get("mde_speedup") if r.get("mde_speedup") is not None else "none"


def _tost(r: Row) -> Any:
    """The TOST's Holm p, or its note's reason ('withheld') where it was not run."""
    return "withheld" if r.get("tost_note") else r.get("tost_p_holm")


def _limit(name: str) -> Callable[[Row], Any]:
    return lambda r: (r.get(f"max_speedup_{name}") if r.get(f"max_speedup_{name}") is not None
                      else r.get(f"max_speedup_{name}_text"))


def _expression_latex(prefix: str, latex_text: str | None, env: str | None = None
                      ) -> str | None:
    """The expression as LaTeX math: sympy's simplified form where it agrees with the tree,
    else the tree's own (symreward.expr.to_latex, read with ``env``'s variables; None:
    CartPole's); None for a text that does not parse."""
    if latex_text:
        return latex_text
    from symreward.expr import to_latex

    try:
        return to_latex(parse_stored(prefix, env))
    except (ValueError, TypeError):
        return None


def _with_math(records: list[Mapping[str, Any]], pairs: Mapping[str, tuple[str, str]]
               ) -> list[dict[str, Any]]:
    """Records plus a math column per ``name -> (prefix key, latex key)``; each record's
    ``env`` (present beyond CartPole) names the variables its expressions use."""
    return [{**r, **{name: _expression_latex(r[pk], r.get(lk), r.get("env"))
                     for name, (pk, lk) in pairs.items()}} for r in records]


def _table_specs(report: Mapping[str, Any]) -> dict[str, tuple[list[Mapping[str, Any]],
                                                             list[Column]]]:
    """Publication tables: name -> (records, columns). Fewer columns than the terminal tables
    (provenance such as parents and operators stays in ``--json`` and the terminal); headers
    in words; one number format per column; expressions as math."""
    evo, tr = report["evolution"], report["training"]
    best = report["best_expressions"]
    has_performance = bool(best) and "performance" in best[0]
    perf = [Column("performance", _get("performance"), "num")] if has_performance else []
    comparison = [
        Column("group A", _member("a")), Column("group B", _member("b")),
        Column("runs\nA / B", lambda r: f"{r['n_a']} / {r['n_b']}"),
        Column("median\nA", _get("median_a"), "num"),
        Column("median\nB", _get("median_b"), "num"),
        Column("test (why)", describe_test, "text", 0.16, shared=True),
        Column("statis-\ntic", _get("statistic"), "num"),
        Column("p", _get("p"), "p"), Column("p\n(Holm)", _get("p_holm"), "p"),
        Column("Holm family", holm_text, shared=True),
        Column("A12", _get("a12"), "rate"), Column("effect", _get("magnitude")),
    ]
    cluster = [
        Column("cluster", _get("cluster"), "int"), Column("size", _get("size"), "int"),
        Column("best\nfitness", _get("best_fitness"), "num"),
        Column("mean\nfitness", _get("mean_fitness"), "num"),
        Column("mean\ndistance", _get("mean_within_distance"), "num"),
        Column("best expression", _get("best_math"), "math", 0.25),
        Column("representative", _get("representative_math"), "math", 0.25),
    ]
    return {
        "runs": (report["runs"], [
            Column("run", _get("run_id"), "int"), Column("kind", _get("kind"), shared=True),
            Column("group", _get("group")), Column("algo.", _get("algo"), shared=True),
            Column("env.", _get("env"), shared=True), Column("seed", _get("seed"), "int"),
            Column("status", _get("status"), shared=True),
            Column("evalu-\nations", _get("n_evaluations"), "int"),
            Column("genera-\ntions", _get("n_generations"), "int"),
            Column("best\nfitness", _get("best_fitness"), "num"),
            Column("train-\nings", _get("n_trainings"), "int")]),
        "best_expressions": (_with_math(best, {"math": ("expr", "latex")}), [
            Column("rank", _get("rank"), "int"), Column("fitness", _get("fitness"), "num"),
            *perf, Column("size", _get("size"), "int"), Column("depth", _get("depth"), "int"),
            Column("group", _get("group_label")), Column("run", _get("run_id"), "int"),
            Column("gen.", _get("generation"), "int"),
            Column("expression", _get("math"), "math", 0.3)]),
        **{f"clusters_{by}": (_with_math(report["clusters"][by], {
            "best_math": ("best_expr", "best_latex"),
            "representative_math": ("representative_expr", "representative_latex")}), cluster)
           for by in ("behaviour", "structure")},
        "diversity": (report["diversity_by_group"], [
            Column("group", _member("group_label")), Column("gen.", _get("generation"), "int"),
            Column("runs", _get("n_runs"), "int", shared=True),
            Column("popu-\nlation", _get("pop_size"), "int", shared=True),
            Column("unique\ntrees", _get("unique_trees"), "num"),
            Column("unique\nkeys", _get("unique_keys"), "num"),
            Column("semantic\ndiversity", _get("semantic_diversity"), "num"),
            Column("fitness\nentropy", _get("fitness_entropy"), "num"),
            Column("best\nfitness", _get("fitness_best"), "num"),
            Column("mean\nfitness", _get("fitness_mean"), "num")]),
        "bloat": (report["diversity_by_group"], [
            Column("group", _member("group_label")), Column("gen.", _get("generation"), "int"),
            Column("mean\nsize", _get("size_mean"), "num"),
            Column("max\nsize", _get("size_max"), "num"),
            Column("mean\ndepth", _get("depth_mean"), "num"),
            Column("max\ndepth", _get("depth_max"), "num"), Column("bloat", _get("bloat"), "num"),
            Column("cov(size,\nfitness)", _get("size_fitness_cov"), "num"),
            Column("parsimony\ncoefficient", _get("parsimony_coef"), "num")]),
        "evolution_summary": (evo["summary"], [
            Column("group", _group_named), Column("runs", _get("n"), "int"),
            Column("median", _get("median"), "num"),
            Column("IQM [95% CI]", _ci("iqm"), "num"), Column("mean", _get("mean"), "num"),
            Column("max", _get("max"), "num")]),
        "evolution_comparisons": (evo["comparisons"], comparison),
        "training_summary": (tr["summary"], [
            Column("group", _member("group")), Column("runs", _get("n"), "int"),
            Column("success rate\n[95% CI]", _ci("success_rate", "success_ci_low",
                                                     "success_ci_high"), "rate"),
            Column("KM median\n(steps)", _censored("km_median"), "num"),
            Column("ERT\n(steps)", _censored("ert"), "num"),
            Column("final length\nIQM [95% CI]", _ci("final_iqm"), "num"),
            Column("AUC\nIQM [95% CI]", _ci("auc_iqm"), "num")]),
        "convergence": (tr.get("convergence", []), [
            Column("group", _member("group")), Column("metric", _get("metric")),
            Column("floor\n(steps)", _get("floor"), "int"),
            Column("budget\n(steps)", _get("budget"), "int", shared=True),
            Column("successes\n/ runs", lambda r: f"{r['successes']} / {r['n']}"),
            Column("success rate\n[95% CI]", _ci("success_rate", "success_ci_low",
                                                     "success_ci_high"), "rate"),
            Column("KM median\n(steps)", _censored("km_median"), "num"),
            Column("ERT\n(steps)", _censored("ert"), "num")]),
        "training_comparisons": (tr["comparisons"], comparison),
        "convergence_comparisons": (tr["convergence_comparisons"], [
            Column("base", _member("base")), Column("new", _member("new")),
            Column("test (why)", describe_test, "text", 0.16, shared=True),
            Column("p\n(Holm)", _get("p_holm"), "p"),
            Column("Holm family", holm_text, shared=True),
            Column("speedup (median)\n[95% CI]", _speedup("median"), "num"),
            Column("max\nshown", _limit("median"), "num"),
            Column("speedup (ERT)\n[95% CI]", _speedup("ert"), "num"),
            Column("max\nshown", _limit("ert"), "num"),
            Column("CI\nbootstrap", _get("speedup_bootstrap"), shared=True),
            Column("TOST p\n(Holm)", _tost, "p"),
            Column("verdict", _get("verdict"))]),
        "convergence_power": (tr.get("convergence_power", []), [
            Column("base", _member("base")), Column("seeds", _get("mde_n"), "int"),
            Column("Holm family", holm_text, shared=True),
            Column("alpha / m", _get("mde_level"), "num"),
            Column("power", _get("mde_power"), "rate", shared=True),
            Column("min. detectable\nspeedup", _mde, "num"),
            Column("method", _get("mde_method"), shared=True)]),
    "fitness_validity_viable": (report.get("validity", {}).get("viable_table", []), [
            Column("fitness setting", _get("setting"), "text", 0.15),
            *[Column(f"rho vs {m}\n(reached)", _get(m)) for m in _validity_measures()]]),
    "winners_curse": (report.get("selection", {}).get("picks", []), [
            Column("group", _get("group"), shared=True), Column("run", _get("run_id"), "int"),
            Column("held-out\nseeds", _get("seeds"), "int"),
            Column("selected\nat", _get("selected"), "num"),
            Column("re-scored", _get("rescored"), "num"),
            Column("gap", _get("gap"), "num"),
            Column("run's\npick", lambda r: "yes" if r.get("is_pick") else "")]),
    "fitness_validity": (report.get("validity", {}).get("table", []), [
            Column("fitness setting", _get("setting"), "text", 0.15),
            Column("candi-\ndates", _get("n"), "int"),
            *[Column(f"rho vs {m}", _get(m)) for m in _validity_measures()]]),
        "reward_scale_controls": (tr.get("reward_scale", []), [
            Column("group", _member("group")),
            Column("constant\ncontrol", _member("control")),
            Column("KM median", _km("km_median_group"), "num"),
            Column("KM median\n(constant)", _km("km_median_control"), "num"),
            Column("KM median\n(none)", _km("km_median_baseline"), "num"),
            Column("test", _get("test"), shared=True),
            Column("p vs none\n(Holm)", _get("p_holm_baseline"), "p"),
            Column("p vs const.\n(Holm)", _get("p_holm_control"), "p"),
            Column("Holm family", holm_text, shared=True),
            Column("gain is", _get("verdict"))]),
    }


def _validity_measures() -> tuple[str, ...]:
    from symreward.analysis.validity import MEASURES

    return tuple(MEASURES)


def publication_tables(report: Mapping[str, Any], *, captions: Mapping[str, str] = CAPTIONS
                       ) -> dict[str, str]:
    """name -> LaTeX of every non-empty table of the report (see :func:`_table_specs`)."""
    return {name: latex.publication_table(
                _grouped(records, _SECTIONS.get(name)), columns,
                caption=captions.get(name, name), label=f"tab:{name}",
                section=_SECTIONS.get(name))
            for name, (records, columns) in _table_specs(report).items() if records}


def _grouped(records: list[Mapping[str, Any]], section: Callable[[Row], str] | None
             ) -> list[Mapping[str, Any]]:
    """The records with each section's rows together, sections in first-seen order (a stable
    sort: the order within a section is kept)."""
    if section is None:
        return records
    first: dict[str, int] = {}
    for r in records:
        first.setdefault(section(r), len(first))
    return sorted(records, key=lambda r: first[section(r)])


#: Tables whose rows are grouped by family (and metric): a section row names it, the cells the
#: groups' last label parts.
_SECTIONS = {"evolution_comparisons": _family, "training_comparisons": _family_measure,
             "training_summary": _family, "convergence": _family, "diversity": _family,
             "bloat": _family, "fitness_validity": _algorithm_score,
             "fitness_validity_viable": _algorithm_score,
             "convergence_comparisons": _family_metric, "reward_scale_controls": _family_metric,
             "convergence_power": _family_metric}


def write_figures(
    store: Store, report: Mapping[str, Any], directory: str | Path, *, sigma: float = 2.0,
    points: int = 200, n_resamples: int = 1000, seed: int = 0,
) -> list[Path]:
    """All figures for the store. Returns the files written.

    - ``fitness_<family>.png``: best-of-run fitness per group (one box per group);
    - ``fitness_by_generation_<group>.png``: population fitness per generation;
    - ``learning_curves_<family>.png``: mean unshaped length (return, where the environment
      measures the return; a family is split by environment) of the last 100 training episodes
      per group, Gaussian-smoothed (sigma in grid points), with a 95% percentile bootstrap band
      over the runs;
    - ``eval_curves_<family>.png``: the same for the periodic greedy evaluations (latest mean
      evaluation length, not smoothed), where every training of a group has them;
    - ``speedups_<family>.png``: speedups per convergence metric with their floor limits
      (with ``--stats``);
    - ``fitness_validity_<algo>.png``: experiment V's fitness against the final KM median steps
      to threshold, one panel per fitness setting (:func:`_validity_figures`);
    - ``diversity.png``, ``bloat.png``: measures over generations per group;
    - ``pareto_<group>.png``: each run's size / fitness Pareto front (:mod:`analysis.pareto`);
    - ``best_tree.png``: the best expression's tree.
    """
    directory = Path(directory)
    written: list[Path] = []
    best_of_run = report["evolution"]["best_of_run"]
    for family, labels in env_families(list(best_of_run), group_envs(store.evaluations)).items():
        names = parameter_labels(store, labels)
        by_setting = any(names[g] != g for g in labels)
        written.append(figures.fitness_boxplot(
            {names[g]: best_of_run[g] for g in labels}, directory / f"fitness_{slug(family)}.png",
            title=f"best-of-run fitness: {family}",
            xlabel="the setting in which the groups' configs differ" if by_setting else "group"))
    ev = store.evaluations
    for label, part in ev.groupby("group_label", sort=False):
        clean, penalised = _split_penalised(store, part)
        written.append(figures.fitness_by_generation(
            clean, penalised, directory / f"fitness_by_generation_{slug(str(label))}.png",
            title=str(label)))
    written += _learning_curve_figures(store, directory, sigma=sigma, points=points,
                                       n_resamples=n_resamples, seed=seed)
    written += _speedup_figures(report, directory)
    written += _validity_figures(report, directory)
    if report["diversity"]:
        import pandas as pd

        table = pd.DataFrame(report["diversity"])
        measures = [c for c in table.columns if c not in ("run_id", "group_label", "generation")]
        table[measures] = table[measures].astype(float)  # None (NaN in the report) -> NaN
        written.append(figures.over_generations(
            table, ["unique_trees", "unique_keys", "semantic_diversity", "fitness_entropy"],
            directory / "diversity.png", title="diversity"))
        written.append(figures.over_generations(
            table, ["size_mean", "size_max", "depth_mean", "bloat", "size_fitness_cov"],
            directory / "bloat.png", title="size and bloat"))
    front = report.get("pareto", [])
    for label in dict.fromkeys(r["group_label"] for r in front):
        runs: dict[int, list[tuple[int, float]]] = {}
        for r in front:
            if r["group_label"] == label:
                runs.setdefault(int(r["run_id"]), []).append((int(r["size"]), float(r["fitness"])))
        written.append(figures.pareto_fronts(runs, directory / f"pareto_{slug(str(label))}.png",
                                             title=f"size / fitness Pareto front: {label}"))
    drawable = [r for r in report["best_expressions"] if r.get("status") != "invalid"]
    if drawable:
        best = drawable[0]
        written.append(figures.draw_tree(
            parse_stored(best["expr"], best.get("env")), directory / "best_tree.png",
            title=f"best (fitness {best['fitness']:.4g}): {best['expr']}"))
    return written


def _split_penalised(store: Store, part: Any) -> tuple[dict[int, np.ndarray],
                                                       dict[int, np.ndarray]]:
    """Per generation, the fitness of the trees without a domain penalty and of those with
    one (``domain`` component > 0 under ``fitness.domain = penalty``, the default)."""
    configs = (dict(zip(store.runs["run_id"].astype(int), store.runs["config"]))
               if "config" in store.runs.columns else {})
    clean: dict[int, np.ndarray] = {}
    penalised: dict[int, np.ndarray] = {}
    for gen, rows in part.groupby("generation", sort=True):
        mask = np.array([_is_penalised(c, configs.get(int(r)))
                         for c, r in zip(rows["components"], rows["run_id"], strict=True)],
                        dtype=bool)
        fitness = rows["fitness"].to_numpy(dtype=float)
        clean[int(gen)], penalised[int(gen)] = fitness[~mask], fitness[mask]
    return clean, penalised


def _is_penalised(components: Any, config: Any) -> bool:
    fitness = config.get("fitness") if isinstance(config, Mapping) else None
    mode = fitness.get("domain", "penalty") if isinstance(fitness, Mapping) else "penalty"
    domain = components.get("domain") if isinstance(components, Mapping) else None
    return mode == "penalty" and isinstance(domain, (int, float)) and domain > 0


def _learning_curve_figures(
    store: Store, directory: Path, *, sigma: float, points: int, n_resamples: int, seed: int
) -> list[Path]:
    tr = store.trainings
    if tr.empty:
        return []
    written = []
    labels = list(dict.fromkeys(map(str, tr["group_label"])))
    env_of = group_envs(tr)
    for family, groups in env_families(labels, env_of).items():
        if "+" in env_of[groups[0]]:
            continue  # a group of several environments has no one measure to draw
        spec = spec_named(env_of[groups[0]])
        # the environment's measure: lengths (CartPole) or returns (analysis.envs)
        column = "episode_lengths" if spec.measure == "length" else "episode_measures"
        rows = tr[tr["group_label"].isin(groups)]
        grid = curves.step_grid(int(rows["total_steps"].max()), points=points)
        bands = {}
        for g in groups:
            part = rows[rows["group_label"] == g]
            runs = np.stack([
                curves.smooth(curves.trailing_mean_curve(e, n, grid=grid), sigma=sigma)
                for e, n in zip(part["episode_end_steps"], part[column], strict=True)
            ])
            mean, low, high = curves.mean_band(runs, n_resamples=n_resamples, seed=seed)
            bands[g] = (grid, mean, low, high)
        counts = {g: int((rows["group_label"] == g).sum()) for g in groups}
        spacing = float(grid[1] - grid[0]) if grid.size > 1 else 0.0
        written.append(figures.learning_curves(
            bands, directory / f"learning_curves_{slug(family)}.png",
            title=f"learning curves ({TRAILING}): {family}", counts=counts,
            ylabel=("mean length of the last 100 training episodes (unshaped)"
                    if spec.measure == "length" else
                    "mean episode return of the last 100 training episodes (unshaped)"),
            threshold=spec.threshold,
            band=f"95% percentile bootstrap CI of the mean over the runs "
                 f"({n_resamples} resamples)",
            note=f"curves Gaussian-smoothed: sigma = {sigma:g} grid points "
                 f"= {sigma * spacing:,.0f} steps, {points} points"))
        evals = _eval_bands(rows, groups, grid, n_resamples=n_resamples, seed=seed,
                            measure=spec.measure)
        if evals:
            written.append(figures.learning_curves(
                evals, directory / f"eval_curves_{slug(family)}.png",
                title=f"greedy evaluation (eval): {family}", counts=counts,
                ylabel=("mean length of the greedy evaluation episodes"
                        if spec.measure == "length" else
                        "mean episode return of the greedy evaluation episodes"),
                threshold=spec.threshold,
                band=f"95% percentile bootstrap CI of the mean over the runs "
                     f"({n_resamples} resamples)",
                note="not smoothed: the latest evaluation at each step"))
    return written


def _eval_bands(rows: Any, groups: list[str], grid: np.ndarray, *, n_resamples: int,
                seed: int, measure: str = "length"
                ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Mean evaluation curve of ``measure`` with its band per group whose trainings all have
    one."""
    bands = {}
    if "eval" not in rows.columns:
        return bands
    for g in groups:
        points = list(rows.loc[rows["group_label"] == g, "eval"])
        if not points or any(p is None or not p.steps.size or p.means(measure) is None
                             for p in points):
            continue
        runs = np.stack([curves.eval_step_curve(p, grid=grid, measure=measure)
                         for p in points])
        mean, low, high = curves.mean_band(runs, n_resamples=n_resamples, seed=seed)
        bands[g] = (grid, mean, low, high)
    return bands


def _speedup_figures(report: Mapping[str, Any], directory: Path) -> list[Path]:
    """One speedup chart per family with convergence comparisons (see figures.speedups)."""
    by_family: dict[str, list[dict[str, Any]]] = {}
    for r in report["training"]["convergence_comparisons"]:
        by_family.setdefault(r["family"], []).append({
            "label": f"{r['new']} / {r['base']}", "metric": r["metric"],
            "estimate": r.get("speedup_median_estimate"), "low": r.get("speedup_median_ci_low"),
            "high": r.get("speedup_median_ci_high"), "limit": r.get("max_speedup_median"),
            "text": r.get("speedup_median", "")})
    return [figures.speedups(rows, directory / f"speedups_{slug(family)}.png",
                             title=f"speedup over the baseline: {family}")
            for family, rows in by_family.items()]


def _validity_figures(report: Mapping[str, Any], directory: Path) -> list[Path]:
    """Experiment V, per algorithm and score: the score (fitness, or its performance
    component) against the final KM median steps to threshold under the ``eval`` metric where
    every point has it, else ``trailing-10``; one panel per fitness setting, titled with its
    rho (see analysis.validity). Files ``fitness_validity_<algo>.png`` and
    ``fitness_validity_<algo>_performance.png``."""
    from symreward.analysis.validity import SCORES

    section = report.get("validity") or {}
    points = section.get("points", [])
    written = []
    for algo in dict.fromkeys(p["algo"] for p in points):
        mine = [p for p in points if p["algo"] == algo]
        metric = next((m for m in ("eval", "trailing-10")
                       if all(p.get(f"{m}_censored") is not None for p in mine)), None)
        if metric is None:
            continue
        base = next((b for b in section.get("baselines", []) if b["algo"] == algo), {})
        seeds = max(p["n_seeds"] for p in mine)
        for score in SCORES:
            usable = [p for p in mine if p.get(score) is not None]
            if not usable:
                continue
            panels = [_validity_panel(section, [p for p in usable if p["group"] == g], score,
                                      metric) for g in dict.fromkeys(p["group"] for p in usable)]
            n = max(len(panel["x"]) for panel in panels)
            name = f"fitness_validity_{slug(algo)}" + ("" if score == "fitness" else f"_{score}")
            written.append(figures.validity_scatter(
                panels, directory / f"{name}.png", xlabel=score,
                title=f"{algo}: {score} vs final KM median steps to threshold ({metric}), "
                      f"n = {n} candidates x {seeds} seeds",
                ylabel=f"final KM median steps to threshold ({metric})",
                reference=base.get(metric)))
    return written


def _validity_panel(section: Mapping[str, Any], pts: list[Mapping[str, Any]], score: str,
                    metric: str) -> dict[str, Any]:
    """One setting's panel: its points and a title with rho [CI] of ``score`` vs ``metric``."""
    group = pts[0]["group"]
    row = next((r for r in section.get("rows", []) if r["group"] == group
                and r["score"] == score and r["measure"] == metric), None)
    rho = "n/a" if row is None or row.get("rho") is None else f"{row['rho']:.2f}"
    if row is not None and row.get("ci_low") is not None and row.get("ci_high") is not None:
        rho += f" [{row['ci_low']:.2f}, {row['ci_high']:.2f}]"
    return {"title": f"{pts[0]['setting']}: rho = {rho}",
            "x": [p[score] for p in pts],
            "y": [p[f"{metric}_budget"] if p[f"{metric}_censored"] else p[f"{metric}_km_median"]
                  for p in pts],
            "censored": [p[f"{metric}_censored"] for p in pts]}
