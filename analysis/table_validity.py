"""The exported tables of how far the fitness can be trusted: experiment V's fitness validity
(over all candidates, and over the viable ones) and the winner's curse of the search's picks
(declared once: :mod:`analysis.table_spec`)."""

from __future__ import annotations

from .table_spec import Column, Record, TableSpec
from .validity import MEASURES

__all__ = ["VALIDITY_TABLES"]

#: Short for the declarations below.
C = Column


def _algorithm_score(r: Record) -> str:
    return f"algorithm {r.get('algo')}, score {r.get('score')}"


FITNESS_VALIDITY = TableSpec(
    # does the fitness rank trees as their final trainings do? see analysis.validity
    "fitness_validity", lambda report: report.get("validity", {}).get("table", []), (
        C("algo"), C("setting", latex="fitness setting", width=0.15), C("score"),
        C("n", "candidates", latex="candi-\ndates", kind="int"),
        *[C(m, f"rho vs {m}", latex=f"rho vs {m}") for m in MEASURES]),
    caption="Fitness validity (experiment V): Spearman's rank correlation between each fitness "
            "setting (schedule, fitness-run steps) and the candidates' final trainings, with a "
            "paired bootstrap 95% CI over the candidates. Final measures: minus the "
            "Kaplan-Meier median over the seeds of the steps to threshold under each "
            "convergence metric (a median not reached ranks last) and the area under the "
            "trailing-100 learning curve; rho > 0: a higher fitness goes with a better final "
            "training; n/a: undefined (fewer than 3 candidates, or constant values).",
    section=_algorithm_score)

FITNESS_VALIDITY_VIABLE = TableSpec(
    # the same over the candidates whose final training reached the threshold (per measure)
    "fitness_validity_viable",
    lambda report: report.get("validity", {}).get("viable_table", []), (
        C("algo"), C("setting", latex="fitness setting", width=0.15), C("score"),
        *[C(m, f"rho vs {m} (reached)", latex=f"rho vs {m}\n(reached)") for m in MEASURES]),
    caption="Fitness validity over the viable trees: as the fitness validity table, over the "
            "candidates whose final training reached the threshold under each measure (for "
            "AUC, under trailing-100), so each measure has its own n; separating catastrophic "
            "trees from the rest, which decides the table over all candidates, plays no part "
            "here.",
    section=_algorithm_score)

WINNERS_CURSE = TableSpec(
    # what the search selected its picks at, against their re-scores on held-out seeds
    "winners_curse", lambda report: report.get("selection", {}).get("picks", []), (
        C("group", latex="group", shared=True), C("run_id", "run", latex="run", kind="int"),
        C("expr"), C("seeds", "held-out seeds", latex="held-out\nseeds", kind="int"),
        C("selected", "selected at", latex="selected\nat", kind="num"),
        C("rescored", "re-scored", latex="re-scored", kind="num"),
        C("gap", "gap (selected - re-scored)", latex="gap", kind="num"),
        C("is_pick", "run's pick", latex="run's\npick",
          value=lambda r: "yes" if r.get("is_pick") else "")),
    caption="Winner's curse: each run's best distinct trees re-scored on held-out seeds the "
            "search never trained with (search.rescore_top, search.rescore_seeds); selected "
            "at: the fitness the search selected them at; gap: selected minus re-scored (how "
            "much of the selected score was the seeds' luck); the run's pick is its best "
            "re-scored tree.")

#: The tables of this module, in the report's order.
VALIDITY_TABLES = (FITNESS_VALIDITY, FITNESS_VALIDITY_VIABLE, WINNERS_CURSE)
