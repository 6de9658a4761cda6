"""The implementations of DQN's network work, one per path, behind one protocol.

:func:`symreward.rl.dqn._train` is the algorithm (epsilon-greedy chunks, replay, TD updates,
target syncs); everything that depends on *how* the Q-networks run lives here, behind
:class:`DQNImpl`:

* :class:`TorchDQN`: the reference, plain torch (any device, any network size);
* :class:`FusedDQN`: the fused C kernels around torch's bmm (CPU, two hidden layers), group of
  agents by group of agents;
* :class:`AgentStepDQN`: the fused C kernels agent by agent in one C call per TD update (so all
  agents form one group: one gather, one call), the hidden matmuls on AMX tiles (bf16) or by
  the fp32 FMA microkernels (``FusedMLPTrainer.agent_steps``).

:func:`make_dqn_impl` picks one from (implementation, precision, device, sizes), once.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Protocol

import torch
from torch import Tensor

from symreward.envs.protocol import BatchedEnv
from symreward.hyperparams import TD_LOSS_BETA
from symreward.rl.evaluation import Rollout, greedy_rollout_of
from symreward.rl.fused import FusedMLPTrainer, RolloutBuffers, make_fused_trainer
from symreward.rl.network import StackedAdam, StackedMLP, per_agent_clip_

if TYPE_CHECKING:
    from symreward.rl.config import DQNConfig

__all__ = ["DQNImpl", "TorchDQN", "FusedDQN", "AgentStepDQN", "make_dqn_impl",
           "dqn_train_grads",
           "REPLAY_COLS"]

OBS_DIM = 4
#: Columns of a replay row: obs(4), next_obs(4), action, reward, terminated (CartPole's; an
#: observation of D values makes rows of 2 * D + 3).
REPLAY_COLS = 11


class DQNImpl(Protocol):
    """How a DQN population's Q-networks (net k: agent k's) and target networks run. Every
    method reads and writes agent k's rows and parameters only."""

    def rollout(self, env: BatchedEnv, obs: Tensor, *, u: Tensor, rand_a: Tensor,
                eps: Tensor, noise: Tensor, out: RolloutBuffers, start: int) -> Tensor:
        """``u.shape[0]`` epsilon-greedy steps of every agent's envs from obs (K, E, D): the
        random action rand_a (T, K, E) (bool with two actions, else int64 indices) where the
        uniform u (T, K, E) < eps (T,), else argmax Q (ties: action 0); autoreset from noise
        (T, K*E, the env's noise width). Writes rows start..start+T-1 of ``out`` and returns the
        next observations (K, E, D)."""
        ...

    def update(self, replay: Tensor, rows: Tensor, *, step: int, td: Tensor, q: Tensor) -> None:
        """One TD update (Adam step ``step``) of every agent on its minibatch: rows (K, M) of
        indices into replay (K, capacity, 11) viewed as (K * capacity, 11). Writes each agent's
        TD loss into td (K,) and mean Q of the taken actions into q (K,)."""
        ...

    def sync_target(self) -> None:
        """Copy the Q-networks' weights into the target networks."""
        ...

    @property
    def greedy_rollout(self) -> Rollout:
        """The agents' greedy rollout on the live weights (for periodic evaluation)."""
        ...


def make_dqn_impl(qnet: StackedMLP, target: StackedMLP, cfg: DQNConfig, *, use_fused: bool,
                  agent_group: int | None, agent_steps: bool = True) -> DQNImpl:
    """The implementation for ``qnet`` (and its ``target``) and ``cfg``: AMX or bmm fused
    kernels where :func:`symreward.rl.fused.make_fused_trainer` applies (and ``use_fused``), else
    torch. ``agent_group``: agents per block of the TD update (a speed knob only; None = all).
    ``agent_steps`` False: the bmm kernels even where an agent-by-agent path applies."""
    group = qnet.n if agent_group is None else max(1, int(agent_group))
    fused = (make_fused_trainer(qnet, nets_per_agent=1, precision=cfg.precision, eps=cfg.adam_eps,
                                batch_rows=cfg.batch_size, weight_decay=cfg.weight_decay,
                                agent_steps=agent_steps)
             if use_fused else None)
    if fused is None:
        return TorchDQN(qnet, target, cfg, group)
    # the target network only runs forward passes: its trainer's Adam state stays unused
    fused_target = make_fused_trainer(target, nets_per_agent=1, precision=cfg.precision,
                                      eps=cfg.adam_eps, batch_rows=cfg.batch_size,
                                      agent_steps=agent_steps)
    assert fused_target is not None  # same device, sizes and library as ``fused``
    if fused.agent_steps is not None and fused.agent_steps == fused_target.agent_steps:
        return AgentStepDQN(fused, fused_target, cfg)
    return FusedDQN(fused, fused_target, cfg, group)


def replay_groups(replay: Tensor, rows: Tensor, group: int) -> Iterator[tuple[int, int, Tensor]]:
    """(g0, g1, batch) per block of ``group`` agents: agents g0..g1-1's minibatches (g1 - g0, M,
    11) gathered from replay (K, capacity, 11) at rows (K, M) (flat indices). One gather per
    block, so a block's activations stay in cache (same results as one gather for all)."""
    K, cap, C = replay.shape[0], replay.shape[1], replay.shape[2]
    flat = replay.view(K * cap, C)
    for g0 in range(0, K, group):
        g1 = min(g0 + group, K)
        # index_select on the flattened buffer: ~5x faster than gather
        yield g0, g1, flat.index_select(0, rows[g0:g1].reshape(-1)).view(g1 - g0, -1, C)


def dqn_train_grads(qnet: StackedMLP, target: StackedMLP, batch: Tensor, gamma: float, *,
                    td_loss: str = "mse") -> tuple[Tensor, Tensor]:
    """TD loss and hand-written gradient for one minibatch per agent.

    batch: (K, N, 2 * D + 3) replay rows (D = ``qnet.sizes[0]``, 4 for CartPole). ``td_loss``:
    ``"mse"`` (mean of err^2) or ``"smooth_l1"`` (torch's ``smooth_l1_loss`` at beta 1, SB3's
    DQN loss). Writes d(sum_k loss_k)/d(params) into ``qnet.grad_flat``; returns per-agent
    (td_loss, mean Q of the taken actions), each (K,).
    """
    n = batch.shape[1]
    D, A = qnet.sizes[0], qnet.sizes[-1]
    x = batch[..., 0:D]
    nx = batch[..., D:2 * D]
    a = batch[..., 2 * D]
    r = batch[..., 2 * D + 1]
    term = batch[..., 2 * D + 2]
    target_max = target.forward(nx).amax(-1)
    td_target = r + gamma * target_max * (1.0 - term)
    q, acts = qnet.forward_train(x)
    if A == 2:
        take1 = a > 0.5
        qa = torch.where(take1, q[..., 1], q[..., 0])
    else:
        a_idx = a.to(torch.int64).unsqueeze(-1)
        qa = q.gather(-1, a_idx).squeeze(-1)
    err = qa - td_target
    if td_loss == "smooth_l1":
        small = err.abs() < 1.0
        loss = torch.where(small, 0.5 * err * err, err.abs() - 0.5).mean(1)
        g = err.clamp(-1.0, 1.0) * (1.0 / n)
    else:
        loss = (err * err).mean(1)
        g = err * (2.0 / n)
    if A == 2:
        zero = torch.zeros_like(g)
        dout = torch.stack((torch.where(take1, zero, g), torch.where(take1, g, zero)), -1)
    else:
        dout = torch.zeros_like(q).scatter_(-1, a_idx, g.unsqueeze(-1))
    qnet.backward(acts, dout)
    return loss, qa.mean(1)


class TorchDQN:
    """The reference implementation: torch forward passes, :func:`dqn_train_grads`, optional
    per-agent clipping and :class:`StackedAdam`, ``group`` agents at a time."""

    def __init__(self, qnet: StackedMLP, target: StackedMLP, cfg: DQNConfig, group: int) -> None:
        self.qnet, self.target, self.cfg, self.group = qnet, target, cfg, group
        self.opt = StackedAdam(qnet, lr=cfg.learning_rate, eps=cfg.adam_eps,
                               weight_decay=cfg.weight_decay)
        self._greedy = greedy_rollout_of(qnet, None)

    @property
    def greedy_rollout(self) -> Rollout:
        return self._greedy

    def rollout(self, env: BatchedEnv, obs: Tensor, *, u: Tensor, rand_a: Tensor,
                eps: Tensor, noise: Tensor, out: RolloutBuffers, start: int) -> Tensor:
        K, E = obs.shape[0], obs.shape[1]
        D, A = self.qnet.sizes[0], self.qnet.sizes[-1]
        for s in range(u.shape[0]):
            x = obs.view(K, E, D)
            out.xs[start + s] = x
            q = self.qnet.forward(x)
            greedy = q[..., 1] > q[..., 0] if A == 2 else q.argmax(-1)  # ties: action 0
            act = torch.where(u[s] < eps[s], rand_a[s], greedy)
            out.actions[start + s] = act
            res = env.step(act.view(K * E), reset_noise=noise[s])
            obs = res.obs
            out.final_obs[start + s] = res.final_obs
            out.terminated[start + s] = res.terminated
            out.truncated[start + s] = res.truncated
            out.lengths[start + s] = res.episode_length
            if out.rewards is not None:
                out.rewards[start + s] = res.reward
        return obs.view(K, E, D)

    def update(self, replay: Tensor, rows: Tensor, *, step: int, td: Tensor, q: Tensor) -> None:
        K, max_norm = self.qnet.n, self.cfg.max_grad_norm
        for g0, g1, batch in replay_groups(replay, rows, self.group):
            whole = g0 == 0 and g1 == K
            sub = self.qnet if whole else self.qnet.subset(g0, g1)
            sub_t = self.target if whole else self.target.subset(g0, g1)
            td[g0:g1], q[g0:g1] = dqn_train_grads(sub, sub_t, batch, self.cfg.gamma,
                                                  td_loss=self.cfg.td_loss)
            if max_norm is not None:
                per_agent_clip_(sub, g1 - g0, max_norm)
            self.opt.step(sub, step=step)

    def sync_target(self) -> None:
        self.target.flat.copy_(self.qnet.flat)


class FusedDQN:
    """Fused C kernels around torch's bmm: one C-and-bmm TD step per group of ``group`` agents
    (:meth:`FusedMLPTrainer.dqn_step`), the target networks' forward passes on their own
    trainer."""

    def __init__(self, fused: FusedMLPTrainer, target: FusedMLPTrainer, cfg: DQNConfig,
                 group: int) -> None:
        self.fused, self.target, self.cfg, self.group = fused, target, cfg, group

    @property
    def greedy_rollout(self) -> Rollout:
        return self.fused.greedy_rollout

    def rollout(self, env: BatchedEnv, obs: Tensor, *, u: Tensor, rand_a: Tensor,
                eps: Tensor, noise: Tensor, out: RolloutBuffers, start: int) -> Tensor:
        return self.fused.rollout(env, obs, steps=u.shape[0], u=u, noise=noise, out=out,
                                  start=start, rand_a=rand_a, eps=eps)

    def update(self, replay: Tensor, rows: Tensor, *, step: int, td: Tensor, q: Tensor) -> None:
        cfg = self.cfg
        for g0, g1, batch in replay_groups(replay, rows, self.group):
            stats = self.fused.dqn_step(batch, target=self.target, a0=g0, gamma=cfg.gamma,
                                        beta=TD_LOSS_BETA[cfg.td_loss],
                                        lr=cfg.learning_rate, max_norm=cfg.max_grad_norm,
                                        step=step)
            td[g0:g1], q[g0:g1] = stats[:, 0], stats[:, 1]  # copied: stats is a workspace view

    def sync_target(self) -> None:
        self.target.net.flat.copy_(self.fused.net.flat)
        self.target.refresh_shadows()


class AgentStepDQN(FusedDQN):
    """Fused C kernels agent by agent (AMX tiles or fp32 FMA, ``FusedMLPTrainer.agent_steps``):
    :meth:`FusedMLPTrainer.dqn_step` runs agent by agent anyway, so every agent is in one group
    (one gather, one call per TD update)."""

    def __init__(self, fused: FusedMLPTrainer, target: FusedMLPTrainer, cfg: DQNConfig) -> None:
        super().__init__(fused, target, cfg, group=fused.net.n)
