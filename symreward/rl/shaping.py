"""Shaping terms for a population: each distinct expression is compiled once and evaluated once
per call on the observations of all agents that use it (whole rollouts, never per step)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from symreward.rl.config import Shaping

__all__ = ["PopulationShaping"]


class PopulationShaping:
    """Shaping term ``clip(f_k(next_obs))`` for K agents.

    Args:
        shapings: one :class:`Shaping` per agent.
        device: device of the observation tensors passed in.
    """

    def __init__(self, shapings: Sequence[Shaping], *, device: torch.device) -> None:
        self.num_agents = len(shapings)
        groups: dict[str, list[int]] = {}
        first: dict[str, Shaping] = {}
        for k, s in enumerate(shapings):
            if s.key is None:
                continue
            groups.setdefault(s.key, []).append(k)
            first.setdefault(s.key, s)
        self._groups = []
        if groups:
            from symreward.expr import compile_torch

            for key, members in groups.items():
                s = first[key]
                fn = compile_torch(s.tree)
                idx = torch.tensor(members, dtype=torch.long, device=device)
                self._groups.append((idx, len(members) == self.num_agents, fn, s.clip))

    @property
    def active(self) -> bool:
        """True when at least one agent has a shaping function."""
        return bool(self._groups)

    def __call__(self, next_obs: Tensor, *, agent_dim: int) -> Tensor:
        """next_obs (..., K at ``agent_dim``, ..., 4) -> shaping term of the same shape minus the
        last axis (0 for agents without shaping), in next_obs's dtype."""
        out = torch.zeros(next_obs.shape[:-1], dtype=next_obs.dtype, device=next_obs.device)
        for idx, everyone, fn, clip in self._groups:
            sub = next_obs if everyone else next_obs.index_select(agent_dim, idx)
            val = fn(sub.reshape(-1, sub.shape[-1]), None).to(next_obs.dtype).reshape(sub.shape[:-1])
            # protected operators keep values finite; nan_to_num guards expressions evaluated elsewhere
            val = torch.nan_to_num(val, nan=0.0, posinf=0.0, neginf=0.0)
            if clip is not None:
                val = val.clamp(clip[0], clip[1])
            if everyone:
                out = val
            else:
                out.index_copy_(agent_dim, idx, val)
        return out
