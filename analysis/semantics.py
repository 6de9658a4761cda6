"""Behaviour of expressions: their outputs on a fixed probe set of their environment's states
(CartPole's unless the run recorded another, :mod:`analysis.envs`).

Two expressions behave alike when their outputs on the probe states are close. Distances are
root-mean-square differences over the probe set of the outputs compressed by
``sign(y) * log(1 + |y|)``: close to the identity for the shaping values that matter (|y| up to
about 1, where a constant offset already changes CartPole's survival incentive, so offsets are
kept), while an expression that outputs 1e6 somewhere is not a million times farther from the rest
(protected operators reach +-MAX_ABS), which would otherwise swamp every mean and every cluster.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from symreward.canonical import PROBE_HIGH, PROBE_LOW

from .envs import DEFAULT_ENV, spec_named
from .errors import AnalysisError


def probe_states(*, n: int = 256, seed: int = 0, env: str | None = None) -> np.ndarray:
    """Fixed probe states of environment ``env`` (a spec name; None: CartPole), shape (n, D)
    float64 with D its variables (CartPole: x, v, theta, omega), uniform in the probe box of its
    canonical keys (CartPole: :data:`symreward.canonical.PROBE_LOW` / ``PROBE_HIGH``; otherwise
    the spec's ``probe_low`` / ``probe_high``).

    The first state is the box's centre (CartPole: the upright rest state, all zeros).
    """
    rng = np.random.default_rng(seed)
    if env in (None, DEFAULT_ENV):
        lo, hi = np.array(PROBE_LOW), np.array(PROBE_HIGH)
    else:
        spec = spec_named(env)
        lo, hi = np.array(spec.probe_low), np.array(spec.probe_high)
    states = lo + (hi - lo) * rng.random((n, lo.size))
    states[0] = (lo + hi) / 2
    return states


def probe_actions(n: int) -> np.ndarray:
    """Actions paired with the probe states for trees that read ``action``: (n,) alternating 0/1."""
    return np.arange(n, dtype=np.int64) % 2


def behaviour_matrix(prefixes: Sequence[str], *, states: np.ndarray, env: str | None = None
                     ) -> np.ndarray:
    """Outputs of each expression of environment ``env`` (a spec name; None: CartPole) on
    ``states``.

    Args:
        prefixes: k stored prefix expressions (parsed, never evaluated as code).
        states: (n, D) probe states of ``env`` (:func:`probe_states`).
    Returns:
        (k, n) float64; non-finite outputs (there should be none: operators are protected) are
        replaced by 0.
    Raises:
        AnalysisError: an expression does not parse.
    """
    from symreward.expr import evaluate_numpy, reading_pset

    from .expressions import parse_stored

    which = None if env in (None, DEFAULT_ENV) else spec_named(env)  # the spec, not its name

    out = np.zeros((len(prefixes), states.shape[0]))
    cache: dict[str, np.ndarray] = {}
    actions = probe_actions(states.shape[0])
    for i, prefix in enumerate(prefixes):
        if prefix not in cache:
            tree = parse_stored(prefix, env)
            pset = None if which is None else reading_pset(env=which)  # None: CartPole's
            try:
                values = evaluate_numpy(tree, states, actions, pset=pset)
            except ValueError as exc:
                raise AnalysisError(
                    f"cannot evaluate stored expression {prefix!r}: {exc}") from None
            cache[prefix] = np.nan_to_num(np.asarray(values, dtype=float).reshape(-1),
                                          nan=0.0, posinf=0.0, neginf=0.0)
        out[i] = cache[prefix]
    return out


def compress(outputs: np.ndarray) -> np.ndarray:
    """``sign(y) * log(1 + |y|)`` elementwise (same shape)."""
    return np.sign(outputs) * np.log1p(np.abs(outputs))


def rms_distances(outputs: np.ndarray) -> np.ndarray:
    """Pairwise RMS distance of compressed outputs, (k, k), from (k, n) outputs
    (sklearn pairwise_distances)."""
    from sklearn.metrics import pairwise_distances

    if outputs.shape[0] == 0:
        return np.zeros((0, 0))
    return pairwise_distances(compress(outputs), metric="euclidean") / np.sqrt(
        max(outputs.shape[1], 1))
