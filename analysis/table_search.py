"""The exported tables of the store and its searches: runs, best expressions, the unshaped
baseline beside each run, the size / fitness Pareto fronts, the no-shaping tree's rank, the
clusters, and diversity and bloat per generation (declared once: :mod:`analysis.table_spec`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .envs import DEFAULT_ENV
from .expressions import COMPONENT_ORDER
from .table_cells import beyond, family_section, first_has, join_run_env, math, member, present
from .table_spec import Column, TableSpec

__all__ = ["SEARCH_TABLES"]

#: Short for the declarations below.
C = Column

RUNS = TableSpec(
    "runs", lambda report: report["runs"], (
        C("run_id", latex="run", kind="int"), C("kind", latex="kind", shared=True),
        C("group", latex="group"), C("algo", latex="algo.", shared=True),
        C("env", latex="env.", shared=True), C("seed", latex="seed", kind="int"),
        C("status", latex="status", shared=True),
        C("n_evaluations", latex="evalu-\nations", kind="int"),
        C("n_generations", latex="genera-\ntions", kind="int"),
        C("best_fitness", latex="best\nfitness", kind="num"),
        C("n_trainings", latex="train-\nings", kind="int")),
    caption="Runs in the store.")


def _expression(r: Mapping[str, Any]) -> Any:
    """The shortest faithful form of a best expression: simplified, else infix, else raw."""
    return r.get("simplified") or r.get("infix") or r["expr"]


BEST_EXPRESSIONS = TableSpec(
    "best_expressions", lambda report: report["best_expressions"], (
        C("rank", latex="rank", kind="int"), C("env", when=present("env")),
        C("fitness", latex="fitness", kind="num"),
        C("baseline", "no shaping (same seeds)", when=present("baseline")),
        C("gain", when=present("gain")),
        # the fitness components the store records (the first row's), performance in LaTeX too
        *[C(c, latex="performance" if c == "performance" else None, kind="num",
            when=first_has(c)) for c in COMPONENT_ORDER],
        C("size", latex="size", kind="int"), C("depth", latex="depth", kind="int"),
        C("expression", text=_expression),
        C("group_label", "group", latex="group"),
        C("run_id", "run", latex="run", kind="int"),
        C("generation", latex="gen.", kind="int"),
        C("math", latex="expression", kind="math", value=math("expr", "latex"), width=0.3,
          terminal=False),
        C("operator"), C("parents", text=lambda r: ",".join(map(str, r["parents"])))),
    caption="Best distinct expressions (simplified where sympy agrees with the tree).")

BASELINE = TableSpec(
    # the unshaped baseline beside each run's best (searches with fitness.relative); the math
    # reads each tree with its run's environment, from the run's Pareto front
    "baseline", lambda report: join_run_env(report.get("baseline", {}).get("runs", []),
                                            report.get("pareto", [])), (
        C("run_id", "run", latex="run", kind="int"), C("group", latex="group"),
        C("fitness", "best fitness", latex="best\nfitness", kind="num"),
        C("baseline", "no shaping (same seeds)", latex="no shaping\n(same seeds)", kind="num"),
        C("gain", latex="gain", kind="num"), C("gain_se", "gain SE", latex="gain\nSE", kind="num"),
        C("seeds", latex="seeds", kind="int", shared=True),
        C("verdict", "best vs no shaping", latex="best vs no shaping", width=0.2),
        C("expr", latex="best tree", kind="math", value=math("expr"), width=0.25)),
    caption="The unshaped baseline beside each search run scored against it "
            "(fitness.relative = true): the fitness of the run's best tree, no shaping's mean "
            "score on the seeds that tree trained on (the tree's absolute minus its relative "
            "score), the tree's paired gain over it (less its penalties: the fitness) with its "
            "standard error over those seeds, and whether the tree beats no shaping (within 2 "
            "standard errors: not clearly).")

PARETO_FRONT = TableSpec(
    # per run, the size / fitness Pareto front: what one more node buys (analysis.pareto)
    "pareto_front", lambda report: report.get("pareto", []), (
        C("run_id", "run", latex="run", kind="int"),
        C("group_label", "group", latex="group", shared=True),
        C("env", latex="env.", shared=True, when=beyond("env", DEFAULT_ENV)),
        C("size", latex="size", kind="int"), C("fitness", latex="fitness", kind="num"),
        C("expression", latex="expression", kind="math", value=math("expr"), width=0.3),
        C("generation", latex="gen.", kind="int")),
    caption="Size / fitness Pareto front of each run: for each tree size, the best fitness of "
            "any tree at most that large, listed where it improves on every smaller size "
            "(what one more node buys); the expression is the fittest tree of that size (ties: "
            "the earliest evaluation), gen. the generation that evaluated it.")

NO_SHAPING_RANK = TableSpec(
    # where the no-shaping tree (0 and its equivalents) ranks, where the search evaluated it
    "no_shaping_rank", lambda report: report.get("baseline", {}).get("no_shaping", []), (
        C("env", latex="env.", shared=True, when=beyond("env", DEFAULT_ENV)),
        C("rank", latex="rank", kind="int"),
        C("of", "distinct trees", latex="distinct\ntrees", kind="int"),
        C("fitness", latex="fitness", kind="num"),
        C("expr", latex="tree", kind="math", value=math("expr"), width=0.2),
        C("group_label", "group", latex="group"), C("run_id", "run", latex="run", kind="int"),
        C("generation", latex="gen.", kind="int"),
        C("n_evaluations", "evaluations", latex="evalu-\nations", kind="int")),
    caption="Where the no-shaping tree ranks, where a search evaluated it as a member: the "
            "constant 0 or a tree with its canonical key (x - x, 0 * v, ...), its best "
            "evaluation's fitness and rank among the distinct trees (canonical keys) of its "
            "environment by best fitness (1 = best), the run and generation of that "
            "evaluation, and how many evaluations the tree had.")


def _clusters(by: str, caption: str) -> TableSpec:
    """The clusters by behaviour or by structure (analysis.clustering)."""
    return TableSpec(
        f"clusters_{by}", lambda report: report["clusters"][by], (
            C("env", when=present("env")), C("cluster", latex="cluster", kind="int"),
            C("size", latex="size", kind="int"),
            C("best_fitness", latex="best\nfitness", kind="num"),
            C("mean_fitness", latex="mean\nfitness", kind="num"),
            C("mean_within_distance", latex="mean\ndistance", kind="num"),
            C("best", latex="best expression", kind="math",
              value=math("best_expr", "best_latex"), width=0.25),
            C("representative", latex="representative", kind="math",
              value=math("representative_expr", "representative_latex"), width=0.25)),
        caption=caption)


DIVERSITY = TableSpec(
    "diversity", lambda report: report["diversity_by_group"], (
        C("group_label", "group", latex="group", value=member("group_label")),
        C("generation", latex="gen.", kind="int"),
        C("n_runs", latex="runs", kind="int", shared=True),
        C("pop_size", latex="popu-\nlation", kind="int", shared=True),
        C("unique_trees", latex="unique\ntrees", kind="num"),
        C("unique_keys", latex="unique\nkeys", kind="num"),
        C("semantic_diversity", latex="semantic\ndiversity", kind="num"),
        C("fitness_entropy", latex="fitness\nentropy", kind="num"),
        C("fitness_best", latex="best\nfitness", kind="num"),
        C("fitness_mean", latex="mean\nfitness", kind="num")),
    caption="Population diversity per generation (mean over runs).", section=family_section)

BLOAT = TableSpec(
    "bloat", lambda report: report["diversity_by_group"], (
        C("group_label", "group", latex="group", value=member("group_label")),
        C("generation", latex="gen.", kind="int"),
        C("size_mean", latex="mean\nsize", kind="num"),
        C("size_max", latex="max\nsize", kind="num"),
        C("depth_mean", latex="mean\ndepth", kind="num"),
        C("depth_max", latex="max\ndepth", kind="num"), C("bloat", latex="bloat", kind="num"),
        C("size_fitness_cov", latex="cov(size,\nfitness)", kind="num"),
        C("parsimony_coef", latex="parsimony\ncoefficient", kind="num")),
    caption="Size, depth and bloat per generation (mean over runs).", section=family_section)

#: The tables of this module, in the report's order.
SEARCH_TABLES = (
    RUNS, BEST_EXPRESSIONS, BASELINE, PARETO_FRONT, NO_SHAPING_RANK,
    _clusters("behaviour",
              "Expressions clustered by behaviour (RMS output distance on probe states)."),
    _clusters("structure", "Expressions clustered by structure (tree edit distance)."),
    DIVERSITY, BLOAT)
