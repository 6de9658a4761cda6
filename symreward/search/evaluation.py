"""Where candidates are trained: the :class:`Evaluator` protocol and its implementations, as
the search sees them. Everything here lives in the backends' layer, below the search, and is
re-exported here (its public path):

* :class:`~symreward.backends.jobs.Evaluator` and :class:`~symreward.backends.jobs.CurveSource`,
  the protocols, with :class:`~symreward.backends.jobs.TrainJob` and the training config of a
  run (:func:`~symreward.backends.jobs.rl_config_of`,
  :func:`~symreward.backends.jobs.shaping_clip_of`), which every backend shares:
  :mod:`symreward.backends.jobs`.
* :class:`~symreward.backends.inprocess.TrainingEvaluator`: in-process, population-batched
  PPO/DQN, beside the other backends in :mod:`symreward.backends`.
* :class:`~symreward.backends.synthetic.SyntheticEvaluator`: no training; a cheap deterministic
  stand-in for tests and for timing the search machinery itself. Its "curves" mean nothing.
"""

from __future__ import annotations

from symreward.backends.inprocess import TrainingEvaluator
from symreward.backends.jobs import CurveSource, Evaluator, TrainJob, rl_config_of, shaping_clip_of
from symreward.backends.synthetic import SyntheticEvaluator, SyntheticResult

__all__ = [
    "shaping_clip_of",
    "rl_config_of",
    "TrainJob",
    "CurveSource",
    "Evaluator",
    "SyntheticResult",
    "SyntheticEvaluator",
    "TrainingEvaluator",
]
