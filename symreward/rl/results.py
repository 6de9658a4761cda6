"""Per-agent training results and the episode bookkeeping that produces them."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from symreward.convergence import (SHORT_WINDOW, SOLVED_LENGTH, WINDOW, eval_steps_to_threshold,
                                   steps_to_threshold)

__all__ = ["TrainingResult", "EvalCurve", "steps_to_threshold", "final_mean_length",
           "EpisodeTracker", "collect_results", "SOLVED_LENGTH", "WINDOW", "SHORT_WINDOW"]


@dataclass
class EvalCurve:
    """The periodic greedy evaluations of one training (:mod:`symreward.rl.evaluation`).

    steps: (n_points,) int64, the agent env step at which each evaluation ran.
    lengths: (n_points, episodes) int64, unshaped length of every evaluation episode.
    returns: (n_points, episodes) float64, unshaped return of every evaluation episode.
    """

    steps: np.ndarray
    lengths: np.ndarray
    returns: np.ndarray

    @property
    def mean_lengths(self) -> np.ndarray:
        """(n_points,) mean episode length per evaluation."""
        return self.lengths.mean(axis=1) if self.lengths.size else np.zeros(len(self.steps))

    @property
    def mean_returns(self) -> np.ndarray:
        """(n_points,) mean unshaped return per evaluation."""
        return self.returns.mean(axis=1) if self.returns.size else np.zeros(len(self.steps))

    def steps_to_threshold(self, threshold: float = SOLVED_LENGTH, *, measure: str = "length"
                           ) -> int | None:
        """First evaluation step whose mean episode length (``measure="return"``: return)
        reaches ``threshold`` (None: never)."""
        means = self.mean_returns if measure == "return" else self.mean_lengths
        return eval_steps_to_threshold(self.steps, means, threshold=threshold)

    def to_json(self) -> dict[str, list]:
        """JSON-ready form: steps, per-point means and per-episode values (what the store keeps)."""
        return {"steps": [int(s) for s in self.steps],
                "mean_length": [float(v) for v in self.mean_lengths],
                "mean_return": [float(v) for v in self.mean_returns],
                "lengths": [[int(v) for v in row] for row in self.lengths],
                "returns": [[float(v) for v in row] for row in self.returns]}

    @classmethod
    def from_json(cls, data: Mapping[str, Sequence]) -> EvalCurve:
        """Inverse of :meth:`to_json` (the means are recomputed from the episodes).

        Raises:
            ValueError: missing keys or ragged / mismatched shapes.
        """
        try:
            steps = np.asarray(data["steps"], dtype=np.int64)
            lengths = np.asarray(data["lengths"], dtype=np.int64)
            returns = np.asarray(data["returns"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not an evaluation curve ({exc})") from None
        n = steps.size
        episodes = lengths.size // n if n else 0
        if (steps.ndim != 1 or lengths.size != n * episodes or returns.size != lengths.size
                or (n and lengths.shape[0] != n)):
            raise ValueError("not an evaluation curve (steps, lengths and returns disagree)")
        return cls(steps=steps, lengths=lengths.reshape(n, episodes),
                   returns=returns.reshape(n, episodes))


def final_mean_length(lengths: np.ndarray, *, window: int = WINDOW) -> float:
    """Mean of the last ``window`` episode lengths (or fewer); 0.0 with no finished episode."""
    lengths = np.asarray(lengths, dtype=np.float64)
    return float(lengths[-window:].mean()) if lengths.size else 0.0


@dataclass
class TrainingResult:
    """What one agent's training produced (all metrics use the UNSHAPED env reward).

    episode_end_steps: (n_episodes,) int64, the agent's env-step count when each episode ended.
    episode_lengths: (n_episodes,) int64.
    episode_returns: (n_episodes,) float64, unshaped return.
    update_metrics: per update/train arrays: "step" plus PPO "value_loss", "entropy" or DQN
        "td_loss", "q_mean".
    params: final network weights, only with ``keep_params=True``: "<net>.W<i>" (in, out) and
        "<net>.b<i>" (out,) for net "actor"/"critic" (PPO) or "q" (DQN).
    shaping_mean, shaping_std: mean and standard deviation (ddof=0) of the shaping term added to
        the reward over every env step taken (0 and 0 without shaping; None: not recorded).
    eval_curve: the periodic greedy evaluations (:class:`EvalCurve`; None: ``config.eval`` off).
    measure, threshold: the environment's unshaped performance measure ("length" or "return")
        and success threshold (:class:`symreward.envs.spec.EnvSpec`; CartPole's by default),
        which the convergence metrics compare.
    normalization: the final VecNormalize statistics (PPO's ``normalize_obs`` /
        ``normalize_reward``, :meth:`symreward.rl.normalize.Normalizer.state`; None: off). Their
        course is in ``update_metrics`` too (``obs_mean.<variable>``, ``obs_var.<variable>``,
        ``return_var``: after each update), which the store keeps.
    """

    seed: int
    total_steps: int
    episode_end_steps: np.ndarray
    episode_lengths: np.ndarray
    episode_returns: np.ndarray
    update_metrics: dict[str, np.ndarray] = field(default_factory=dict)
    steps_to_threshold: int | None = None
    final_mean_length: float = 0.0
    params: dict[str, np.ndarray] | None = None  # final weights when asked (keep_params=True)
    shaping_mean: float | None = None
    shaping_std: float | None = None
    eval_curve: EvalCurve | None = None
    measure: str = "length"
    threshold: float = SOLVED_LENGTH
    normalization: dict[str, Any] | None = None

    @property
    def episode_measures(self) -> np.ndarray:
        """(n_episodes,) the unshaped performance measure of every episode (lengths or returns)."""
        return self.episode_returns if self.measure == "return" else self.episode_lengths

    @property
    def steps_to_threshold_short(self) -> int | None:
        """The short-window metric: first step at which the last ``SHORT_WINDOW`` episodes'
        mean measure reaches the threshold (see :mod:`symreward.convergence`)."""
        return steps_to_threshold(self.episode_end_steps, self.episode_measures,
                                  threshold=self.threshold, window=SHORT_WINDOW)

    @property
    def eval_steps_to_threshold(self) -> int | None:
        """First evaluation whose mean greedy measure reaches the threshold (None: never, or no
        evaluation)."""
        return None if self.eval_curve is None else self.eval_curve.steps_to_threshold(
            self.threshold, measure=self.measure)


class EpisodeTracker:
    """Collects finished episodes of K agents x E envs from whole rollout buffers.

    Feed it chunks of per-step tensors (T, K, E); it keeps a running unshaped return per env and
    records (end step, length, return) per agent. Env steps of an agent count all its E envs:
    step t of a chunk starting at agent-step ``s0`` ends at agent-step ``s0 + (t + 1) * E``.
    """

    def __init__(self, num_agents: int, num_envs: int, *, device: torch.device) -> None:
        self.K, self.E = num_agents, num_envs
        self._carry = torch.zeros(num_agents, num_envs, dtype=torch.float64, device=device)
        self._steps: list[list[np.ndarray]] = [[] for _ in range(num_agents)]
        self._lengths: list[list[np.ndarray]] = [[] for _ in range(num_agents)]
        self._returns: list[list[np.ndarray]] = [[] for _ in range(num_agents)]

    def add(self, start_step: int, rewards: Tensor, done: Tensor, lengths: Tensor) -> None:
        """rewards (T, K, E) unshaped, done (T, K, E) bool, lengths (T, K, E) int (0 if not done)."""
        csum = torch.cumsum(rewards.to(torch.float64), dim=0) + self._carry
        done_np = done.cpu().numpy()
        if done_np.any():
            t, k, e = np.nonzero(done_np)
            cs = csum.cpu().numpy()
            # return of an episode = cumulative reward at its end minus that at the previous end
            order = np.lexsort((t, e, k))  # group by (k, e), time-ordered
            t, k, e = t[order], k[order], e[order]
            ends = cs[t, k, e]
            same = np.zeros(t.size, dtype=bool)
            same[1:] = (k[1:] == k[:-1]) & (e[1:] == e[:-1])
            prev = np.where(same, np.concatenate([[0.0], ends[:-1]]), 0.0)
            rets = ends - prev
            lens = lengths.cpu().numpy()[t, k, e]
            steps = start_step + (t + 1) * self.E
            for kk in np.unique(k):
                sel = np.flatnonzero(k == kk)
                sel = sel[np.lexsort((e[sel], t[sel]))]
                self._steps[kk].append(steps[sel].astype(np.int64))
                self._lengths[kk].append(lens[sel].astype(np.int64))
                self._returns[kk].append(rets[sel].astype(np.float64))
            # new carry: reward accumulated after the last episode end in each env
            last_t = np.full((self.K, self.E), -1, dtype=np.int64)
            np.maximum.at(last_t, (k, e), t)
            last = torch.from_numpy(last_t).to(csum.device)
            at_end = torch.gather(csum, 0, last.clamp(min=0).unsqueeze(0)).squeeze(0)
            base = torch.where(last >= 0, at_end, torch.zeros_like(at_end))
            self._carry = csum[-1] - base
        else:
            self._carry = csum[-1]

    def episodes(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(end_steps int64, lengths int64, returns float64) of agent k, time-ordered."""
        def cat(chunks: list[np.ndarray], dtype: type) -> np.ndarray:
            return np.concatenate(chunks).astype(dtype) if chunks else np.zeros(0, dtype=dtype)
        return (cat(self._steps[k], np.int64), cat(self._lengths[k], np.int64),
                cat(self._returns[k], np.float64))


def collect_results(seeds: Sequence[int], tracker: EpisodeTracker, *, total_steps: int,
                    steps: np.ndarray, metrics: Mapping[str, np.ndarray],
                    params_of: Callable[[int], dict[str, np.ndarray]] | None = None,
                    shaping_stats: tuple[np.ndarray, np.ndarray] | None = None,
                    eval_curves: Sequence[EvalCurve] | None = None,
                    spec: Any = None,
                    normalization: Callable[[int], dict[str, Any]] | None = None
                    ) -> list[TrainingResult]:
    """One :class:`TrainingResult` per agent from a finished population run.

    steps (n_updates,) int64: env step of each update; metrics: name -> (K, n_updates) float64;
    params_of(k): agent k's final weights (None: not kept); shaping_stats: (K,) mean and (K,)
    standard deviation of each agent's shaping term (None: not recorded); eval_curves: one
    :class:`EvalCurve` per agent (None: no periodic evaluation); spec: the environment's
    :class:`symreward.envs.spec.EnvSpec` (None: CartPole), whose measure and threshold the
    convergence metrics use; normalization(k): agent k's final VecNormalize statistics (None:
    no normalisation).
    """
    measure = "length" if spec is None else spec.measure
    threshold = SOLVED_LENGTH if spec is None else float(spec.threshold)
    results = []
    for k, seed in enumerate(seeds):
        end_steps, lengths, rets = tracker.episodes(k)
        results.append(TrainingResult(
            seed=seed, total_steps=total_steps, episode_end_steps=end_steps,
            episode_lengths=lengths, episode_returns=rets,
            update_metrics={"step": steps.copy(), **{name: m[k] for name, m in metrics.items()}},
            steps_to_threshold=steps_to_threshold(
                end_steps, rets if measure == "return" else lengths, threshold=threshold),
            final_mean_length=final_mean_length(lengths),
            params=params_of(k) if params_of is not None else None,
            shaping_mean=None if shaping_stats is None else float(shaping_stats[0][k]),
            shaping_std=None if shaping_stats is None else float(shaping_stats[1][k]),
            eval_curve=None if eval_curves is None else eval_curves[k],
            measure=measure, threshold=threshold,
            normalization=None if normalization is None else normalization(k)))
    return results
