"""GP search for shaping functions (thesis 5.2.3) and its random-search baseline.

``run_study`` runs independent runs into a store; evaluators (``symreward.search.evaluation``)
decide where candidates train.
"""

from __future__ import annotations

from symreward.search.evaluation import (
    Evaluator,
    SyntheticEvaluator,
    TrainingEvaluator,
    TrainJob,
)
from symreward.search.individual import Individual, Operators
from symreward.search.loop import (
    GenerationReport,
    RunResult,
    StudyResult,
    check_study,
    run_study,
    train_seed,
    validate_config,
)

__all__ = [
    "Evaluator",
    "SyntheticEvaluator",
    "TrainingEvaluator",
    "TrainJob",
    "Individual",
    "Operators",
    "GenerationReport",
    "RunResult",
    "StudyResult",
    "check_study",
    "run_study",
    "train_seed",
    "validate_config",
]
