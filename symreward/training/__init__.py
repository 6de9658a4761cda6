"""The training service: train several seeds of one agent for one shaping, and keep the result.

The command line (``symreward train``, ``symreward evaluate``), the Python API
(:func:`symreward.train`, :func:`symreward.load_agent`) and the experiments' final trainings
call this package; nothing here knows about click.

* :mod:`~symreward.training.settings`: the config layers, the shaping, the refusals.
* :mod:`~symreward.training.batch`: :func:`train_shapings`, several shapings over the same
  seeds as one population batch (``symreward train`` and the experiments' arms).
* :mod:`~symreward.training.run`: :func:`run_training` and its :class:`TrainRun`.
* :mod:`~symreward.training.run_dir`: the run directory (``--out``).
* :mod:`~symreward.training.storing`: the study store (``--db``) and the one config shape
  every stored training has (:func:`training_record`).
* :mod:`~symreward.training.agents`: saved agents (``--save``), :func:`load_agent`,
  :meth:`Agent.predict`.
* :mod:`~symreward.training.evaluate`: a saved agent on a gymnasium environment, unshaped.
"""

from symreward.training.agents import Agent, AgentError, load_agent, save_agents
from symreward.training.batch import ShapingJob, shaping_job, train_shapings
from symreward.training.evaluate import AgentEvaluation, evaluate_agent, make_gym_env
from symreward.training.run import TrainRun, run_training
from symreward.training.run_dir import write_run_dir
from symreward.training.settings import (check_train_memory, min_train_steps, preset_hyperparams,
                                         resolve_shaping, train_config, train_hyperparams)
from symreward.training.storing import store_run, training_record

__all__ = ["Agent", "AgentError", "AgentEvaluation", "ShapingJob", "TrainRun",
           "check_train_memory", "evaluate_agent", "load_agent", "make_gym_env",
           "min_train_steps", "preset_hyperparams", "resolve_shaping", "run_training",
           "save_agents", "shaping_job", "store_run", "train_config", "train_hyperparams",
           "train_shapings", "training_record", "write_run_dir"]
