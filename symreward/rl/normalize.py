"""Observation and reward normalisation as Stable-Baselines3's ``VecNormalize`` does it (the RL
Zoo's ``normalize: true``), for K agents at once, each with statistics of its own E envs.

SB3 (``stable_baselines3/common/vec_env/vec_normalize.py``, ``common/running_mean_std.py``):

* :class:`RunningMeanStd`: mean, variance and count of a stream, starting at mean 0, var 1 and
  count ``1e-4``; each update with a batch merges the batch's mean and (population) variance by
  the parallel algorithm (Chan et al.): ``delta = batch_mean - mean``, ``tot = count + n``,
  ``mean += delta * n / tot``, ``var = (var * count + batch_var * n + delta^2 * count * n /
  tot) / tot``, ``count = tot``. Statistics are float64.
* observations: every observation the envs return (the first reset and each step's, after
  autoreset) updates the agent's statistics with the batch of its E envs, then is normalised
  ``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)`` (float32): what the network sees.
* rewards: per env a discounted return ``ret = ret * gamma + r`` (gamma the trainer's), whose
  batch of E values per step updates a scalar :class:`RunningMeanStd`; the reward becomes
  ``clip(r / sqrt(ret_var + 1e-8), -10, 10)`` (float32, with the statistics including this
  step), and ``ret`` restarts at 0 where the episode ended (terminated or truncated).

Statistics update during training only; the periodic greedy evaluation normalises its
observations with the training statistics of that moment and changes nothing (SB3's eval env:
``training=False``, ``norm_reward=False``, statistics synced before each evaluation).

Here (not in SB3): the reward normalised is the total one, env + shaping (the shaping reads the
raw observation, so its variables keep their physical meaning). The batch mean and variance
are computed in float64 from the float32 observations (SB3 computes them in the observation's
float32 with numpy's pairwise summation, then merges in float64): the statistics agree to
float32 rounding of the batch moments (tests/test_rl_normalize.py).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

__all__ = ["RunningMeanStd", "Normalizer", "normalizer_of", "EPSILON", "COUNT_EPSILON",
           "CLIP_OBS", "CLIP_REWARD"]

EPSILON = 1e-8
"""VecNormalize's ``epsilon``: added to the variance before its square root."""
COUNT_EPSILON = 1e-4
"""RunningMeanStd's initial count (its ``epsilon``)."""
CLIP_OBS = 10.0
CLIP_REWARD = 10.0


class RunningMeanStd:
    """SB3's ``RunningMeanStd`` for K agents at once: mean, var (K, *shape) float64 and one count
    (every agent sees batches of the same size, so the counts agree)."""

    def __init__(self, agents: int, shape: tuple[int, ...] = (), *,
                 epsilon: float = COUNT_EPSILON, device: str | torch.device = "cpu") -> None:
        self.mean = torch.zeros(agents, *shape, dtype=torch.float64, device=device)
        self.var = torch.ones(agents, *shape, dtype=torch.float64, device=device)
        self.count = float(epsilon)

    def update(self, x: Tensor) -> None:
        """Merge a batch x (K, n, *shape): n values per agent."""
        x = x.to(torch.float64)
        self.update_from_moments(x.mean(1), x.var(1, correction=0), x.shape[1])

    def update_from_moments(self, batch_mean: Tensor, batch_var: Tensor, batch_count: int) -> None:
        """SB3's ``update_from_moments``, operation for operation."""
        delta = batch_mean - self.mean
        tot_count = self.count + batch_count
        new_mean = self.mean + delta * batch_count / tot_count
        m_a = self.var * self.count
        m_b = batch_var * batch_count
        m_2 = m_a + m_b + delta.square() * self.count * batch_count / (self.count + batch_count)
        self.var = m_2 / (self.count + batch_count)
        self.mean = new_mean
        self.count = batch_count + self.count

    def state(self, k: int) -> dict[str, Any]:
        """Agent k's statistics, JSON-ready: mean and var (lists, or floats for a scalar
        stream) and count."""
        mean, var = self.mean[k].cpu(), self.var[k].cpu()
        if mean.dim() == 0:
            return {"mean": float(mean), "var": float(var), "count": self.count}
        return {"mean": [float(v) for v in mean], "var": [float(v) for v in var],
                "count": self.count}


class Normalizer:
    """VecNormalize for K agents x E envs (see the module docstring).

    Args:
        agents, envs, obs_dim: K, E and the observation width D.
        obs: normalise observations (``normalize_obs``).
        reward: normalise rewards (``normalize_reward``).
        gamma: the discount of the return whose std scales the rewards (the trainer's).
    """

    def __init__(self, agents: int, envs: int, obs_dim: int, *, obs: bool, reward: bool,
                 gamma: float, device: str | torch.device = "cpu",
                 clip_obs: float = CLIP_OBS, clip_reward: float = CLIP_REWARD,
                 epsilon: float = EPSILON) -> None:
        self.K, self.E, self.D = agents, envs, obs_dim
        self.norm_obs, self.norm_reward = bool(obs), bool(reward)
        self.gamma, self.clip_obs, self.clip_reward = float(gamma), clip_obs, clip_reward
        self.epsilon = epsilon
        self.obs_rms = RunningMeanStd(agents, (obs_dim,), device=device) if obs else None
        self.ret_rms = RunningMeanStd(agents, device=device) if reward else None
        self.returns = torch.zeros(agents, envs, dtype=torch.float64, device=device)

    # --- observations ----------------------------------------------------------------------
    def observe(self, obs: Tensor) -> None:
        """Update the observation statistics with what the envs returned, obs (K, E, D) raw
        (a no-op without observation normalisation)."""
        if self.obs_rms is not None:
            self.obs_rms.update(obs.reshape(self.K, -1, self.D))

    def normalize_obs(self, obs: Tensor) -> Tensor:
        """Normalised float32 copy of raw observations (K, ..., D) with the statistics as they
        are (no update); obs itself without observation normalisation."""
        rms = self.obs_rms
        if rms is None:
            return obs
        shape = (self.K,) + (1,) * (obs.dim() - 2) + (self.D,)
        scale = torch.sqrt(rms.var + self.epsilon).view(shape)
        out = (obs.to(torch.float64) - rms.mean.view(shape)) / scale
        return out.clamp_(-self.clip_obs, self.clip_obs).to(torch.float32)

    # --- rewards ---------------------------------------------------------------------------
    def scale_rewards(self, rewards: Tensor, done: Tensor) -> Tensor:
        """Normalised float32 rewards (T, K, E) of T consecutive steps of rewards (T, K, E) and
        their episode ends done (T, K, E) bool, updating the return statistics step by step
        (rewards unchanged, as float32, without reward normalisation)."""
        if self.ret_rms is None:
            return rewards.to(torch.float32)
        out = torch.empty(rewards.shape, dtype=torch.float32, device=rewards.device)
        for t in range(rewards.shape[0]):
            r = rewards[t].to(torch.float64)
            self.returns = self.returns * self.gamma + r
            self.ret_rms.update(self.returns)
            scale = torch.sqrt(self.ret_rms.var + self.epsilon).unsqueeze(-1)
            out[t] = (r / scale).clamp_(-self.clip_reward, self.clip_reward)
            self.returns = self.returns.masked_fill(done[t], 0.0)
        return out

    # --- what a training reports -------------------------------------------------------------
    def snapshot(self) -> Tensor:
        """(K, 2 D + 1) float64: observation means, variances (NaN where not normalised) and
        the return variance (NaN where not normalised), now."""
        nan = torch.full((self.K,), float("nan"), dtype=torch.float64,
                         device=self.returns.device)
        parts = []
        for rms in (self.obs_rms, ):
            if rms is None:
                parts += [nan.unsqueeze(1).expand(self.K, self.D)] * 2
            else:
                parts += [rms.mean, rms.var]
        parts.append((nan if self.ret_rms is None else self.ret_rms.var).unsqueeze(1))
        return torch.cat(parts, 1)

    def metric_names(self, variables: tuple[str, ...]) -> list[str]:
        """Names of :meth:`snapshot`'s columns that hold statistics (as update metrics):
        ``obs_mean.<variable>``, ``obs_var.<variable>``, ``return_var``."""
        names: list[str] = []
        if self.obs_rms is not None:
            names += [f"obs_mean.{v}" for v in variables] + [f"obs_var.{v}" for v in variables]
        if self.ret_rms is not None:
            names.append("return_var")
        return names

    def metric_columns(self) -> list[int]:
        """The columns of :meth:`snapshot` that :meth:`metric_names` names, in order."""
        cols: list[int] = []
        if self.obs_rms is not None:
            cols += list(range(2 * self.D))
        if self.ret_rms is not None:
            cols.append(2 * self.D)
        return cols

    def state(self, k: int) -> dict[str, Any]:
        """Agent k's final statistics and settings, JSON-ready (``TrainingResult.normalization``):
        ``obs`` / ``return`` (None where off) as :meth:`RunningMeanStd.state`, and the
        constants."""
        return {"obs": None if self.obs_rms is None else self.obs_rms.state(k),
                "return": None if self.ret_rms is None else self.ret_rms.state(k),
                "gamma": self.gamma, "clip_obs": self.clip_obs, "clip_reward": self.clip_reward,
                "epsilon": self.epsilon}


def normalizer_of(cfg: Any, agents: int, envs: int, obs_dim: int, *,
                  device: str | torch.device = "cpu") -> Normalizer | None:
    """The :class:`Normalizer` a training config asks for (``normalize_obs`` /
    ``normalize_reward``), or None where it asks for neither."""
    obs = bool(getattr(cfg, "normalize_obs", False))
    reward = bool(getattr(cfg, "normalize_reward", False))
    if not (obs or reward):
        return None
    return Normalizer(agents, envs, obs_dim, obs=obs, reward=reward, gamma=cfg.gamma,
                      device=device)
