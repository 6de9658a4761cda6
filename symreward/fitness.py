"""Fitness of one shaped training run (thesis section 5.2.3), as named components. Pure numpy.

Exact definitions (``P`` phases of ``S`` env steps each; phase ``p`` covers the agent's env steps
``(p*S, (p+1)*S]``):

* learning curve ``c_p`` = mean *unshaped* length of the episodes that ended in phase ``p``. A phase
  in which no episode ended (an agent balancing for longer than a phase) repeats the previous
  phase's value; phases before the first finished episode are 0.

  The measure is the environment spec's (:mod:`symreward.envs.spec`): the episode length for
  CartPole (its reward is 1 per step, so length = return), the unshaped episode *return* for
  MountainCar-v0 and Acrobot-v1. Their returns are negative (-1 per step: -200 / -500 until
  solved), so a phase before the first finished episode holds the spec's ``worst_return``
  (-200 / -500), not 0: otherwise a run whose first episode ends later would score higher.
* ``performance`` = ``sum_p c_p``: the thesis's "total reward accumulated during this training
  period", per phase (CartPole's unshaped reward is 1 per step, so length = return).
* ``domain`` = mean over sampled states ``s`` of the violation of [0, 1] by ``f(s)``:
  ``max(0, -f) + max(0, f - 1)``.
* ``const`` = 1 if the (population) variance of ``f`` over the same states is below
  ``const_threshold``, else 0.
* ``forgetting`` = ``max_p c_p - c_{P-1}``: the drop from the peak to the end of the curve.
* ``volatility`` = standard deviation (ddof=0) of ``c``.
* ``total`` = performance - lambda_domain*domain - lambda_const*const
  - lambda_forgetting*forgetting - lambda_volatility*volatility.
* ``shaping_mean`` / ``shaping_std`` (recorded, never weighted): mean and standard deviation of
  the shaping term the agent received over the steps of its training run. A large mean with a
  small spread marks a rescaler of the reward rather than a carrier of information; the
  constant-control arm of experiments B and C trains with that mean as a constant.

Penalties and scales for negative returns: ``performance`` stays the sum of the per-phase
means, now between ``P * worst_return`` and about ``P * threshold`` (MountainCar: -200 P to
about -110 P), so its spread over candidates is at most ``P * |worst_return|`` (200 P / 500 P),
no larger than CartPole's ``500 P``. The default weights therefore keep their meaning: with
``lambda_domain = 25,000 >= 500 * P`` for the default 50 phases a tree that violates [0, 1] by 1
everywhere loses at least the whole spread a curve can earn, and a constant function's 1000 is
two to five phases' worth of a solved task. No weight is changed per environment; a larger
``P`` needs ``lambda_domain >= |worst_return| * P`` for the same guarantee.

How the [0, 1] range is enforced is ``fitness.domain`` (:func:`score`): ``penalty`` weighs
``domain`` with lambda_domain; ``clip`` trains on clip(f, 0, 1) and computes the penalties on
those values (so ``domain`` is 0); ``off`` gives ``domain`` weight 0.

States for ``domain``/``const`` are drawn uniformly from a finite box (:func:`domain_states`,
default in :class:`symreward.config.FitnessConfig`), with a fixed seed, so every candidate is
judged on the same states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "COMPONENTS",
    "SHAPING_COMPONENTS",
    "DOMAIN_RANGE",
    "score",
    "LearningCurve",
    "FitnessResult",
    "learning_curve",
    "result_curve",
    "domain_states",
    "domain_penalty",
    "const_penalty",
    "forgetting_penalty",
    "volatility_penalty",
    "compute_fitness",
]

COMPONENTS: tuple[str, ...] = ("performance", "domain", "const", "forgetting", "volatility")
SHAPING_COMPONENTS: tuple[str, ...] = ("shaping_mean", "shaping_std")
DOMAIN_RANGE: tuple[float, float] = (0.0, 1.0)  # the thesis's range for a shaping function

_NONFINITE_AS = 1e12  # a non-finite shaping output counts as a huge (finite) violation


@dataclass(frozen=True)
class LearningCurve:
    """Per-phase curve. ``steps`` (P,) int64: env step at the end of each phase;
    ``mean_length`` (P,) float64: the phase's mean unshaped episode measure (the length, or
    the return where ``measure == "return"``)."""

    steps: np.ndarray
    mean_length: np.ndarray
    measure: str = "length"

    def to_json_dict(self) -> dict[str, list]:
        """``{"steps": [...], "mean_length": [...]}`` as stored in ``evaluations.curve_json``
        (``"mean_return"`` in place of ``"mean_length"`` for the return measure)."""
        return {
            "steps": [int(s) for s in self.steps],
            f"mean_{self.measure}": [float(v) for v in self.mean_length],
        }


@dataclass(frozen=True)
class FitnessResult:
    """``components``: the raw (unweighted) value of each name in :data:`COMPONENTS`;
    ``total``: the weighted sum that the search maximises."""

    components: dict[str, float]
    total: float


def learning_curve(
    episode_end_steps: np.ndarray,
    episode_lengths: np.ndarray,
    *,
    phase_steps: int,
    n_phases: int,
    initial: float = 0.0,
    measure: str = "length",
) -> LearningCurve:
    """Bin finished episodes into phases (see the module docstring).

    Args:
        episode_end_steps: (E,) int, the agent's env-step count when each episode ended (1-based:
            an episode ending on the very first step ends at step 1 or ``num_envs``).
        episode_lengths: (E,) unshaped lengths (or, with ``measure="return"``, returns).
        phase_steps: env steps per phase, ``S``.
        n_phases: ``P``; episodes ending after ``P*S`` are ignored.
        initial: the value of the phases before the first finished episode (the spec's
            ``worst_return`` for the return measure).
        measure: ``"length"`` or ``"return"``, recorded in the curve.
    """
    ends = np.asarray(episode_end_steps, dtype=np.int64).reshape(-1)
    lengths = np.asarray(episode_lengths, dtype=np.float64).reshape(-1)
    if ends.shape != lengths.shape:
        raise ValueError(f"episode_end_steps {ends.shape} and episode_lengths {lengths.shape} differ")
    if phase_steps < 1 or n_phases < 1:
        raise ValueError("phase_steps and n_phases must be >= 1")
    phase = np.maximum(ends - 1, 0) // phase_steps  # a step count of 0 still belongs to phase 0
    keep = phase < n_phases
    sums = np.bincount(phase[keep], weights=lengths[keep], minlength=n_phases)
    counts = np.bincount(phase[keep], minlength=n_phases)
    curve = np.zeros(n_phases, dtype=np.float64)
    last = float(initial)
    for p in range(n_phases):
        if counts[p]:
            last = sums[p] / counts[p]
        curve[p] = last
    steps = (np.arange(n_phases, dtype=np.int64) + 1) * phase_steps
    return LearningCurve(steps=steps, mean_length=curve, measure=measure)


def result_curve(result: Any, spec: Any, *, phase_steps: int, n_phases: int) -> LearningCurve:
    """The learning curve of one training result under an environment spec's measure: unshaped
    returns from the spec's ``worst_return`` for the return measure (MountainCar, Acrobot),
    lengths from 0 otherwise (CartPole). ``result`` has ``episode_end_steps`` and
    ``episode_lengths`` / ``episode_returns`` (E,)."""
    if spec.measure == "return":
        return learning_curve(result.episode_end_steps, result.episode_returns,
                              phase_steps=phase_steps, n_phases=n_phases,
                              initial=spec.worst_return, measure="return")
    return learning_curve(result.episode_end_steps, result.episode_lengths,
                          phase_steps=phase_steps, n_phases=n_phases)


def domain_states(
    *, low: Sequence[float], high: Sequence[float], n: int, seed: int
) -> np.ndarray:
    """(n, d) float64 states uniform in the box [low, high], the same for the same arguments."""
    lo = np.asarray(low, dtype=np.float64)
    hi = np.asarray(high, dtype=np.float64)
    if lo.shape != hi.shape or lo.ndim != 1 or np.any(lo >= hi):
        raise ValueError("low and high must be equal-length 1-D with low < high")
    rng = np.random.default_rng(seed)
    return lo + (hi - lo) * rng.random((n, lo.shape[0]))


def _finite(values: np.ndarray) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    return np.nan_to_num(v, nan=_NONFINITE_AS, posinf=_NONFINITE_AS, neginf=-_NONFINITE_AS)


def domain_penalty(values: np.ndarray) -> float:
    """Mean violation of [0, 1]: ``mean(max(0, -f) + max(0, f - 1))`` over (N,) values."""
    v = _finite(values)
    return float(np.mean(np.maximum(0.0, -v) + np.maximum(0.0, v - 1.0)))


def const_penalty(values: np.ndarray, *, threshold: float) -> float:
    """1.0 if the variance (ddof=0) of the (N,) values is below ``threshold``, else 0.0."""
    return 1.0 if float(np.var(_finite(values))) < threshold else 0.0


def forgetting_penalty(curve: np.ndarray) -> float:
    """Drop from the peak of the (P,) curve to its last value (>= 0)."""
    c = np.asarray(curve, dtype=np.float64)
    return float(np.max(c) - c[-1])


def volatility_penalty(curve: np.ndarray) -> float:
    """Standard deviation (ddof=0) of the (P,) curve."""
    return float(np.std(np.asarray(curve, dtype=np.float64)))


def compute_fitness(
    curve: np.ndarray,
    shaping_values: np.ndarray,
    *,
    lambda_domain: float,
    lambda_const: float,
    const_threshold: float,
    lambda_forgetting: float = 0.0,
    lambda_volatility: float = 0.0,
) -> FitnessResult:
    """Components and total (module docstring) from the (P,) curve and (N,) values of f on the
    domain states."""
    c = np.asarray(curve, dtype=np.float64)
    if c.ndim != 1 or c.size == 0:
        raise ValueError(f"curve must be a non-empty 1-D array, got shape {c.shape}")
    comps = {
        "performance": float(np.sum(c)),
        "domain": domain_penalty(shaping_values),
        "const": const_penalty(shaping_values, threshold=const_threshold),
        "forgetting": forgetting_penalty(c),
        "volatility": volatility_penalty(c),
    }
    total = (
        comps["performance"]
        - lambda_domain * comps["domain"]
        - lambda_const * comps["const"]
        - lambda_forgetting * comps["forgetting"]
        - lambda_volatility * comps["volatility"]
    )
    return FitnessResult(components=comps, total=float(total))


def score(
    curve: np.ndarray,
    shaping_values: np.ndarray,
    fitness: Any,
    *,
    shaping_mean: float | None = None,
    shaping_std: float | None = None,
) -> FitnessResult:
    """The fitness under a :class:`symreward.config.FitnessConfig` (weights and ``domain``
    mode, see the module docstring), with the training run's shaping statistics added to the
    components when they were recorded.

    Args:
        curve: (P,) learning curve.
        shaping_values: (N,) raw f on the domain states.
        fitness: the ``FitnessConfig``.
        shaping_mean, shaping_std: from the training result (None: not recorded).
    """
    values = np.asarray(shaping_values, dtype=np.float64)
    if fitness.domain == "clip":
        values = np.clip(_finite(values), *DOMAIN_RANGE)
    result = compute_fitness(
        curve, values,
        lambda_domain=fitness.lambda_domain if fitness.domain == "penalty" else 0.0,
        lambda_const=fitness.lambda_const, const_threshold=fitness.const_threshold,
        lambda_forgetting=fitness.lambda_forgetting, lambda_volatility=fitness.lambda_volatility,
    )
    if shaping_mean is None or shaping_std is None:
        return result
    components = {**result.components, "shaping_mean": float(shaping_mean),
                  "shaping_std": float(shaping_std)}
    return FitnessResult(components=components, total=result.total)
