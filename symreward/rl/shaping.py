"""Shaping terms for a population: each distinct expression is compiled once and evaluated once
per call on the observations of all agents that use it (whole rollouts, never per step).

:class:`PopulationShaping` also keeps, per agent, the running mean and standard deviation of the
shaping term it handed out (every env step counts once), so a training result can say whether
its function mostly rescales the reward (a large mean, a small spread) or carries information.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from symreward.rl.config import Shaping

__all__ = ["PopulationShaping", "potential_term"]


def potential_term(phi_obs: Tensor, phi_next: Tensor, terminated: Tensor, gamma: float) -> Tensor:
    """Ng, Harada & Russell's shaping ``gamma * Phi(s') - Phi(s)`` with ``Phi(terminal) = 0``.

    ``terminated`` (bool, same shape) marks steps that ended the episode by termination; on
    truncation ``phi_next`` is the potential of the real last observation and is kept.
    """
    kept = torch.where(terminated, torch.zeros_like(phi_next), phi_next)
    return gamma * kept - phi_obs


@dataclass
class _Group:
    """Agents that share one (tree, clip, mode)."""

    index: Tensor
    everyone: bool
    fn: Callable[[Tensor, Tensor | None], Tensor]
    clip: tuple[float, float] | None
    mode: str


class PopulationShaping:
    """Shaping terms for K agents (see :class:`symreward.rl.config.Shaping` for the modes).

    Args:
        shapings: one :class:`Shaping` per agent.
        device: device of the observation tensors passed in.
        env: the environment (a spec or its name; None: CartPole), whose variables name the
            observation columns the trees read.
    """

    def __init__(self, shapings: Sequence[Shaping], *, device: torch.device,
                 env: object = None) -> None:
        self.num_agents = len(shapings)
        groups: dict[str, list[int]] = {}
        first: dict[str, Shaping] = {}
        for k, s in enumerate(shapings):
            if s.key is None:
                continue
            groups.setdefault(s.key, []).append(k)
            first.setdefault(s.key, s)
        self._groups: list[_Group] = []
        if groups:
            from symreward.envs.spec import env_name, env_spec
            from symreward.expr import compile_torch
            from symreward.expr.pset import gp_pset

            # by its name: the variables registered for it (an adapted env's renamed ones)
            pset = gp_pset("signed", env_spec(env_name(env)))  # (CartPole: default_pset)

            for key, members in groups.items():
                s = first[key]
                idx = torch.tensor(members, dtype=torch.long, device=device)
                self._groups.append(_Group(idx, len(members) == self.num_agents,
                                           compile_torch(s.tree, pset), s.clip, s.mode))
        self._shift: Tensor | None = None  # (K, 1) first recorded batch mean per agent
        self._sum: Tensor | None = None  # (K,) sums of (term - shift)
        self._sumsq: Tensor | None = None  # (K,) sums of (term - shift)^2
        self._count = 0

    @property
    def active(self) -> bool:
        """True when at least one agent has a shaping function."""
        return bool(self._groups)

    @property
    def has_potential(self) -> bool:
        """True when some agent uses potential-based shaping (it needs Phi(s) too)."""
        return any(g.mode == "potential" for g in self._groups)

    def _values(self, group: _Group, obs: Tensor, agent_dim: int) -> Tensor:
        """clip(f(obs)) for the group's agents: obs (..., K, ..., 4) -> (..., k, ...)."""
        sub = self._select(obs, group, agent_dim)
        val = group.fn(sub.reshape(-1, sub.shape[-1]), None).to(obs.dtype).reshape(sub.shape[:-1])
        # protected operators keep values finite; nan_to_num guards expressions evaluated elsewhere
        val = torch.nan_to_num(val, nan=0.0, posinf=0.0, neginf=0.0)
        if group.clip is not None:
            val = val.clamp(group.clip[0], group.clip[1])
        return val

    @staticmethod
    def _select(x: Tensor, group: _Group, agent_dim: int) -> Tensor:
        """The group's agents' part of x (x itself when the group is everyone)."""
        return x if group.everyone else x.index_select(agent_dim, group.index)

    def _assemble(self, like: Tensor, agent_dim: int,
                  value_of: Callable[[_Group], Tensor]) -> Tensor:
        """Per-agent terms (0 for agents without shaping) of ``like``'s shape minus its last
        axis, each group's from ``value_of(group)``."""
        out = torch.zeros(like.shape[:-1], dtype=like.dtype, device=like.device)
        for g in self._groups:
            val = value_of(g)
            if g.everyone:
                out = val
            else:
                out.index_copy_(agent_dim, g.index, val)
        return out

    def __call__(self, next_obs: Tensor, *, agent_dim: int) -> Tensor:
        """next_obs (..., K at ``agent_dim``, ..., 4) -> clip(f(next_obs)) of the same shape minus
        the last axis (0 for agents without shaping), in next_obs's dtype. Every agent is treated
        as additive; nothing is recorded (see :meth:`term`)."""
        return self._assemble(next_obs, agent_dim, lambda g: self._values(g, next_obs, agent_dim))

    def term(self, obs: Tensor | None, next_obs: Tensor, terminated: Tensor, *, agent_dim: int,
             gamma: float) -> Tensor:
        """The shaping term of every agent for a batch of transitions, and record it.

        obs (s, acted on) and next_obs (s', before any autoreset): (..., K at ``agent_dim``, ...,
        4); terminated: bool of their shape minus the last axis. Additive agents get
        clip(f(s')), potential agents gamma * Phi(s') - Phi(s) (:func:`potential_term`), agents
        without shaping 0. ``obs`` may be None when no agent uses potential shaping.
        """
        if obs is None and self.has_potential:
            raise ValueError("potential-based shaping needs the observations acted on")

        def value_of(g: _Group) -> Tensor:
            phi_next = self._values(g, next_obs, agent_dim)
            if g.mode != "potential":
                return phi_next
            return potential_term(self._values(g, obs, agent_dim), phi_next,
                                  self._select(terminated, g, agent_dim), gamma)

        out = self._assemble(next_obs, agent_dim, value_of)
        self.record(out, agent_dim=agent_dim)
        return out

    def record(self, term: Tensor, *, agent_dim: int) -> None:
        """Add a batch of shaping terms (K at ``agent_dim``) to the per-agent statistics.

        Sums are taken around each agent's first batch mean (a shifted-data variance, float64),
        which keeps the variance accurate when the mean is large against the spread."""
        x = term.movedim(agent_dim, 0).reshape(self.num_agents, -1).to(torch.float64)
        if x.shape[1] == 0:
            return
        if self._shift is None:
            self._shift = x.mean(1, keepdim=True)
            self._sum = torch.zeros(self.num_agents, dtype=torch.float64, device=x.device)
            self._sumsq = torch.zeros_like(self._sum)
        d = x - self._shift
        self._sum += d.sum(1)
        self._sumsq += (d * d).sum(1)
        self._count += x.shape[1]

    def stats(self) -> tuple[np.ndarray, np.ndarray]:
        """Per agent (K,) mean and standard deviation (ddof=0) of the recorded shaping terms;
        zeros before anything was recorded (an unshaped agent's term is 0)."""
        if self._shift is None:
            return np.zeros(self.num_agents), np.zeros(self.num_agents)
        m = (self._sum / self._count).cpu().numpy()
        var = np.maximum((self._sumsq / self._count).cpu().numpy() - m * m, 0.0)
        return self._shift[:, 0].cpu().numpy() + m, np.sqrt(var)
