"""What a training of several seeds is asked to do, resolved before anything trains.

* :func:`train_config`: the layered config a training reads (defaults, the env's RL Zoo layer,
  a preset, a TOML file, the caller's options, ``--set`` items; :func:`symreward.config.load_config`).
  A training reads ``env``, ``group``, ``training.algo``, ``training.<algo>`` (the
  hyperparameters), ``training.final_steps`` (its length), ``training.eval_every`` /
  ``eval_episodes``, ``training.shaping_clip`` / ``shaping_mode``, ``training.device`` and
  ``tracking.tensorboard``; the search keys are the search's.
* :func:`resolve_shaping`: ``none`` | ``manual`` | an expression, parsed by the whitelist parser.
* :func:`min_train_steps` and :func:`check_train_memory`: the refusals every caller applies.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["train_config", "resolve_shaping", "train_hyperparams", "preset_hyperparams",
           "min_train_steps", "check_train_memory"]


def train_config(*, path: str | Path | None = None, overrides: Sequence[str] = (),
                 options: Mapping[str, Any] | None = None, preset: str | None = None) -> Any:
    """The :class:`symreward.config.RunConfig` of a training: the config layers of ``evolve``
    (``options``: dotted key -> value, None values skipped, as the command-line shortcuts).

    Raises:
        symreward.config.ConfigError: an unreadable file, an unknown key or a bad value, an
            unknown preset.
    """
    from symreward.config import load_config

    return load_config(path=path, overrides=overrides, options=options, preset=preset)


def resolve_shaping(text: str, env: str | None = None) -> tuple[str, Any]:
    """'none' | 'manual' | expression -> (label, tree or None); prefix form as the label.
    ``env`` (None: CartPole) gives the variables and the manual baseline
    (:mod:`symreward.envs.spec`).

    Raises:
        symreward.expr.ExprError: the expression does not parse (the message names the
            environment's variables).
    """
    from symreward.envs.spec import env_spec, manual_shaping
    from symreward.expr import parse_expr, to_prefix

    key = text.strip()
    if key.lower() == "none":
        return "none", None
    spec = None if env is None else env_spec(env)  # (CartPole's spec reads as None does)
    tree = parse_expr(manual_shaping(spec) if key.lower() == "manual" else key, env=spec)
    return to_prefix(tree), tree


def train_hyperparams(algo: str, preset: str | None, env: str | None = None) -> Any:
    """The ``training.<algo>`` hyperparameters of ``env``'s training layer (RL Baselines3 Zoo
    settings for MountainCar / Acrobot, see :mod:`symreward.envs.spec`; none for CartPole, whose
    are the defaults) under ``preset`` (None: none); ``env`` None: CartPole.

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    from symreward.config import load_config

    options = None if env is None else {"env": env}
    return getattr(load_config(preset=preset, options=options).training, algo)


def preset_hyperparams(algo: str, preset: str | None) -> Any:
    """The ``training.<algo>`` hyperparameters of preset ``preset`` (None: None, the defaults).

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    if preset is None:
        return None
    from symreward.config import load_config

    return getattr(load_config(preset=preset).training, algo)


def min_train_steps(algo: str, preset: str | None = None, env: str | None = None, *,
                    hyperparams: Any = None) -> int:
    """The fewest env steps per agent a training of ``algo`` on ``env`` (None: CartPole) can
    run: PPO's one rollout (512 for CartPole; the env's own ``num_envs x num_steps`` under its
    RL Zoo settings elsewhere; ``hyperparams``' where given), 1 for DQN. ``train --steps`` and
    ``symreward.train`` share it.

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    if algo != "ppo":
        return 1
    if hyperparams is not None:
        return hyperparams.num_envs * hyperparams.num_steps
    return min_train_steps(algo, hyperparams=train_hyperparams(algo, preset, env))


def check_train_memory(*, algo: str, env: str, seeds: int, steps: int, eval_config: Any = None,
                       preset: str | None = None, knobs: str = "seeds, steps",
                       hyperparams: Any = None) -> None:
    """Refuse, before anything is trained or written, a training of ``seeds`` agents at once
    whose estimated memory does not fit this machine
    (:func:`symreward.backends.resources.check_training_memory`). ``knobs``: what the message
    tells the caller to lower. ``hyperparams`` (None: ``preset``'s and ``env``'s).

    Raises:
        ValueError: one line with the estimate and the memory available.
    """
    from symreward.backends.resources import check_training_memory

    hyper = hyperparams if hyperparams is not None else train_hyperparams(algo, preset, env)
    check_training_memory(algo, hyper, agents=seeds, steps=steps, env=env,
                          evaluation=eval_config, knobs=knobs)
