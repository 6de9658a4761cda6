"""The implementations of PPO's network work, one per path, behind one protocol.

:func:`symreward.rl.ppo._train` is the algorithm (rollout, GAE, shuffled minibatch updates);
everything that depends on *how* the networks run lives here, behind :class:`PPOImpl`:

* :class:`TorchPPO`: the reference, plain torch (any device, any network size);
* :class:`FusedPPO`: the fused C kernels around torch's bmm (CPU, two hidden layers), minibatch
  by minibatch, group of agents by group of agents;
* :class:`AgentStepPPO`: the fused C kernels, one C call for the whole update phase agent by
  agent, the hidden matmuls on AMX tiles (bf16) or by the fp32 FMA microkernels
  (``FusedMLPTrainer.agent_steps``).

:func:`make_ppo_impl` picks one from (implementation, precision, device, sizes), once. All three
run the same arithmetic up to the rounding of the hidden matmuls (tests/test_rl_fused.py and
tests/test_rl_equivalence.py compare them).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Protocol

import torch
import torch.nn.functional as F
from torch import Tensor

from symreward.envs.protocol import BatchedEnv
from symreward.rl.evaluation import Rollout, greedy_rollout_of
from symreward.rl.fused import FusedMLPTrainer, RolloutBuffers, make_fused_trainer
from symreward.native import Kernels
from symreward.rl.network import StackedAdam, StackedMLP, per_agent_clip_

if TYPE_CHECKING:
    from symreward.rl.config import PPOConfig
    from symreward.rl.normalize import Normalizer

__all__ = ["PPOImpl", "TorchPPO", "FusedPPO", "AgentStepPPO", "make_ppo_impl",
           "ppo_minibatch_grads",
           "kernel_coef", "value_loss_scale", "UPDATE_COLS"]

OBS_DIM = 4
#: Columns of an update row: obs(4), action, old logprob, advantage, return, old value
#: (CartPole's; an observation of D values makes rows of D + 5).
UPDATE_COLS = 9


class PPOImpl(Protocol):
    """How a PPO population's actor-critic networks run (net 2k: agent k's actor, 2k + 1: its
    critic). Every method reads and writes agent k's rows and parameters only."""

    def rollout(self, env: BatchedEnv, obs: Tensor, *, logit_u: Tensor, noise: Tensor,
                out: RolloutBuffers, norm: Normalizer | None = None) -> Tensor:
        """``logit_u.shape[0]`` steps of every agent's envs from obs (K, E, D) (D: the env's
        observation width, 4 for CartPole), acting with action 1 iff logit_u < logit1 - logit0
        with two actions (logit_u (T, K, E)), else the inverse CDF of softmax(logits) at
        sigmoid(logit_u), autoresetting from noise (T, K*E, N) (N: the env's reset-noise width);
        writes rows 0..T-1 of ``out`` and returns the next observations (K, E, D).

        ``norm`` (observation normalisation): obs and the returned observations are raw; the
        network acts on ``norm.normalize_obs`` of each, which ``out.xs`` keeps (the raw ones go
        to ``out.raw_xs``), and every step's observations update ``norm``'s statistics
        (:mod:`symreward.rl.normalize`)."""
        ...

    def values(self, x: Tensor) -> Tensor:
        """Critic values (K, R) of observations x (K, R, D)."""
        ...

    def update(self, data: Tensor, perm: Tensor, *, lr: float, first_step: int
               ) -> tuple[Tensor, Tensor]:
        """One update phase: data (K, N, 9) update rows, perm (K, epochs * N) the row order (epoch
        after epoch, minibatch after minibatch), Adam steps first_step, first_step + 1, ...
        Returns each agent's mean value loss and mean entropy over the minibatches, (K,) each."""
        ...

    @property
    def greedy_rollout(self) -> Rollout:
        """The agents' greedy rollout on the live weights (for periodic evaluation)."""
        ...


def make_ppo_impl(net: StackedMLP, cfg: PPOConfig, *, use_fused: bool,
                  agent_group: int | None, agent_steps: bool = True) -> PPOImpl:
    """The implementation for ``net`` and ``cfg``: AMX or bmm fused kernels where
    :func:`symreward.rl.fused.make_fused_trainer` applies (and ``use_fused``), else torch.
    ``agent_group``: agents per block of the update (a speed knob only; None = all).
    ``agent_steps`` False: the bmm kernels even where an agent-by-agent path applies."""
    fused = (make_fused_trainer(net, nets_per_agent=2, precision=cfg.precision, eps=cfg.adam_eps,
                                batch_rows=cfg.minibatch_size, weight_decay=cfg.weight_decay,
                                agent_steps=agent_steps)
             if use_fused else None)
    n_agents = net.n // 2
    group = n_agents if agent_group is None else max(1, int(agent_group))
    if fused is None:
        return TorchPPO(net, cfg, group)
    if fused.agent_steps is not None:
        return AgentStepPPO(fused, cfg)
    return FusedPPO(fused, cfg, group)


def kernel_coef(cfg: PPOConfig) -> Kernels.PPOCoef:
    """The loss coefficients of ``cfg`` as the C kernels take them. The kernels compute
    CleanRL's value loss, ``vf_coef * 0.5 * mean(sq. error)``; ARENA's ``vf_coef * mean(sq.
    error)`` is that without clipping and with twice the coefficient (exact: a power of 2), and
    its reported value loss twice the kernels' (see :func:`value_loss_scale`)."""
    arena = cfg.value_loss == "arena"
    return Kernels.PPOCoef(clip_coef=cfg.clip_coef, ent_coef=cfg.ent_coef,
                           vf_coef=2.0 * cfg.vf_coef if arena else cfg.vf_coef,
                           norm_adv=int(cfg.norm_adv), clip_vloss=int(cfg.clip_vloss and not arena))


def value_loss_scale(cfg: PPOConfig) -> float:
    """Factor from the kernels' value-loss statistic to ``cfg``'s value loss (the term
    ``vf_coef`` weighs): 2 for ARENA's (no 1/2), else 1."""
    return 2.0 if cfg.value_loss == "arena" else 1.0


def shuffled_groups(data: Tensor, perm: Tensor, group: int) -> Iterator[tuple[int, int, Tensor]]:
    """(g0, g1, rows) per block of ``group`` agents: agents g0..g1-1's update rows (g1 - g0,
    epochs * N, 9) in their ``perm`` order. One gather per block, so a block's rows stay in
    cache while it trains (same results as one gather for all)."""
    K, N, C = data.shape[0], data.shape[1], data.shape[2]
    row_offset = (torch.arange(min(group, K), device=data.device) * N).unsqueeze(1)
    for g0 in range(0, K, group):
        g1 = min(g0 + group, K)
        rows = (perm[g0:g1] + row_offset[: g1 - g0]).view(-1)
        yield g0, g1, data[g0:g1].reshape(-1, C).index_select(0, rows).view(g1 - g0, -1, C)


def ppo_minibatch_grads(net: StackedMLP, mb: Tensor, config: PPOConfig) -> tuple[Tensor, Tensor, Tensor]:
    """Forward and hand-written backward of the PPO loss for one minibatch of every agent.

    mb: (K, M, D + 5) columns obs(D), action, old logprob, advantage, return, old value
    (D = ``net.sizes[0]``, 4 for CartPole). Writes the gradients of ``sum_k loss_k`` into
    ``net.grad_flat``; returns per-agent (loss, value_loss, entropy), each (K,). Two actions
    use the logit difference (CartPole's arithmetic); more use the softmax over all of them.
    """
    K, M = mb.shape[0], mb.shape[1]
    D, A = net.sizes[0], net.sizes[-1]
    x = mb[..., :D]
    a = mb[..., D]
    old_logp = mb[..., D + 1]
    adv = mb[..., D + 2]
    ret = mb[..., D + 3]
    old_v = mb[..., D + 4]
    if config.norm_adv:
        mean = adv.mean(1, keepdim=True)
        std = adv.std(1, keepdim=True)
        adv = (adv - mean) / (std + 1e-8)
    x2 = x.unsqueeze(1).expand(K, 2, M, D).reshape(2 * K, M, D)
    out, acts = net.forward_train(x2)
    o = out.view(K, 2, M, A)
    v = o[:, 1, :, 0]
    if A == 2:
        d = o[:, 0, :, 1] - o[:, 0, :, 0]
        logp0 = -F.softplus(d)
        logp1 = d + logp0
        p1 = torch.sigmoid(d)
        p0 = 1.0 - p1
        new_logp = logp0 + a * d
        entropy = -(p0 * logp0 + p1 * logp1)
    else:
        logp_all = torch.log_softmax(o[:, 0], -1)               # (K, M, A)
        p_all = logp_all.exp()
        a_idx = a.to(torch.int64).unsqueeze(-1)
        new_logp = logp_all.gather(-1, a_idx).squeeze(-1)
        entropy = -(p_all * logp_all).sum(-1)
    ratio = torch.exp(new_logp - old_logp)
    c = config.clip_coef
    pg1 = -adv * ratio
    pg2 = -adv * ratio.clamp(1.0 - c, 1.0 + c)
    pg_loss = torch.maximum(pg1, pg2).mean(1)
    # d pg / d ratio: the unclipped branch where it is the max (inside the clip range both agree)
    g_logp = torch.where(pg1 >= pg2, -adv, 0.0) * ratio * (1.0 / M)

    diff = v - ret
    if config.value_loss == "arena":  # ARENA calc_value_function_loss: no 1/2, no clipping
        v_loss = (diff * diff).mean(1)
        g_v = diff * 2.0
    elif config.clip_vloss:
        dv = v - old_v
        v_clip = old_v + dv.clamp(-c, c)
        diff_c = v_clip - ret
        sq_u, sq_c = diff * diff, diff_c * diff_c
        v_loss = 0.5 * torch.maximum(sq_u, sq_c).mean(1)
        g_v = torch.where(sq_u >= sq_c, diff, diff_c * (dv.abs() <= c))
    else:
        v_loss = 0.5 * (diff * diff).mean(1)
        g_v = diff
    g_v = g_v * (config.vf_coef / M)
    ent_mean = entropy.mean(1)
    loss = pg_loss - config.ent_coef * ent_mean + config.vf_coef * v_loss

    if A == 2:
        g_d = g_logp * (a - p1) + (config.ent_coef / M) * (p0 * p1 * d)
        dout = torch.stack((torch.stack((-g_d, g_d), -1),
                            torch.stack((g_v, torch.zeros_like(g_v)), -1)), 1)
    else:
        # d loss / d logit_j: the policy term g_logp * (onehot_j - p_j) and the entropy bonus's
        # ent_coef / M * p_j * (log p_j + H)
        onehot = F.one_hot(a_idx.squeeze(-1), A).to(p_all.dtype)
        g_l = (g_logp.unsqueeze(-1) * (onehot - p_all)
               + (config.ent_coef / M) * p_all * (logp_all + entropy.unsqueeze(-1)))
        g_c = torch.cat((g_v.unsqueeze(-1), torch.zeros(K, M, A - 1, dtype=g_v.dtype,
                                                        device=g_v.device)), -1)
        dout = torch.stack((g_l, g_c), 1)
    net.backward(acts, dout.view(2 * K, M, A))
    return loss, v_loss, ent_mean


class TorchPPO:
    """The reference implementation: torch forward passes, :func:`ppo_minibatch_grads`,
    per-agent clipping and :class:`StackedAdam`, ``group`` agents at a time in the update."""

    def __init__(self, net: StackedMLP, cfg: PPOConfig, group: int) -> None:
        self.net, self.cfg, self.group = net, cfg, group
        self.K = net.n // 2
        self.opt = StackedAdam(net, lr=cfg.learning_rate, eps=cfg.adam_eps,
                               weight_decay=cfg.weight_decay)
        self._greedy = greedy_rollout_of(net, None, first=0, step=2)  # actors: nets 0, 2, ...

    @property
    def greedy_rollout(self) -> Rollout:
        return self._greedy

    def _both(self, x: Tensor) -> Tensor:
        """Outputs (K, 2, R, A) of actor and critic of every agent on x (K, R, D)."""
        K, R, D = x.shape[0], x.shape[1], self.net.sizes[0]
        full = self.net.forward(x.unsqueeze(1).expand(K, 2, R, D).reshape(2 * K, R, D))
        return full.view(K, 2, R, self.net.sizes[-1])

    def rollout(self, env: BatchedEnv, obs: Tensor, *, logit_u: Tensor, noise: Tensor,
                out: RolloutBuffers, norm: Normalizer | None = None) -> Tensor:
        K, E = obs.shape[0], obs.shape[1]
        D, A = self.net.sizes[0], self.net.sizes[-1]
        for t in range(logit_u.shape[0]):
            x = obs.view(K, E, D)
            if norm is not None:
                out.raw_xs[t] = x
                x = norm.normalize_obs(x)
            out.xs[t] = x
            o = out.logits[t].copy_(self._both(x)[:, 0])
            if A == 2:
                act = logit_u[t] < (o[..., 1] - o[..., 0])
            else:  # inverse CDF of softmax(o) at u = sigmoid(logit_u)
                cdf = torch.softmax(o, -1).cumsum(-1)
                u = torch.sigmoid(logit_u[t]).unsqueeze(-1)
                act = (cdf < u).sum(-1).clamp_(max=A - 1)
            out.actions[t] = act
            res = env.step(act.view(K * E), reset_noise=noise[t])
            obs = res.obs
            if norm is not None:
                norm.observe(obs.view(K, E, D))
            out.final_obs[t] = res.final_obs
            out.terminated[t] = res.terminated
            out.truncated[t] = res.truncated
            out.lengths[t] = res.episode_length
            if out.rewards is not None:
                out.rewards[t] = res.reward
        return obs.view(K, E, D)

    def values(self, x: Tensor) -> Tensor:
        return self._both(x)[:, 1, :, 0]

    def update(self, data: Tensor, perm: Tensor, *, lr: float, first_step: int
               ) -> tuple[Tensor, Tensor]:
        cfg, M = self.cfg, self.cfg.minibatch_size
        n_mb = cfg.update_epochs * cfg.num_minibatches
        v_sum = torch.zeros(self.K, device=data.device)
        e_sum = torch.zeros(self.K, device=data.device)
        self.opt.lr = lr
        for g0, g1, rows in shuffled_groups(data, perm, self.group):
            sub = self.net.subset(2 * g0, 2 * g1)
            for i in range(n_mb):
                _, v_loss, ent = ppo_minibatch_grads(sub, rows[:, i * M:(i + 1) * M], cfg)
                per_agent_clip_(sub, g1 - g0, cfg.max_grad_norm)
                self.opt.step(sub, step=first_step + i)
                v_sum[g0:g1] += v_loss
                e_sum[g0:g1] += ent
        return v_sum / n_mb, e_sum / n_mb


class _FusedRollout:
    """What both fused implementations share: the rollout kernel, the fused critic pass and the
    fused greedy rollout."""

    def __init__(self, fused: FusedMLPTrainer, cfg: PPOConfig) -> None:
        self.fused, self.cfg = fused, cfg
        self.K = fused.net.n // 2
        self.coef = kernel_coef(cfg)
        self.v_scale = value_loss_scale(cfg)

    @property
    def greedy_rollout(self) -> Rollout:
        return self.fused.greedy_rollout

    def rollout(self, env: BatchedEnv, obs: Tensor, *, logit_u: Tensor, noise: Tensor,
                out: RolloutBuffers, norm: Normalizer | None = None) -> Tensor:
        if norm is None:  # the whole rollout in one C call
            return self.fused.rollout(env, obs, steps=logit_u.shape[0], u=logit_u, noise=noise,
                                      out=out)
        # normalised observations: one C call per step, normalised here in between (the
        # statistics change every step), with the torch implementation's arithmetic
        for t in range(logit_u.shape[0]):
            out.raw_xs[t] = obs
            obs = self.fused.rollout(env, norm.normalize_obs(obs), steps=1,
                                     u=logit_u[t:t + 1], noise=noise[t:t + 1], out=out, start=t)
            norm.observe(obs)
        return obs

    def values(self, x: Tensor) -> Tensor:
        """(a workspace view: the next call with the same shape overwrites it)"""
        return self.fused.forward(x, net0=1, net_step=2, nets=self.K, nets_per_in=1)[..., 0]


class FusedPPO(_FusedRollout):
    """Fused C kernels around torch's bmm: one C-and-bmm step per minibatch and group of
    ``group`` agents (:meth:`FusedMLPTrainer.ppo_step`)."""

    def __init__(self, fused: FusedMLPTrainer, cfg: PPOConfig, group: int) -> None:
        super().__init__(fused, cfg)
        self.group = group

    def update(self, data: Tensor, perm: Tensor, *, lr: float, first_step: int
               ) -> tuple[Tensor, Tensor]:
        cfg, M = self.cfg, self.cfg.minibatch_size
        n_mb = cfg.update_epochs * cfg.num_minibatches
        v_sum = torch.zeros(self.K)
        e_sum = torch.zeros(self.K)
        for g0, g1, rows in shuffled_groups(data, perm, self.group):
            for i in range(n_mb):
                stats = self.fused.ppo_step(rows[:, i * M:(i + 1) * M], a0=g0, coef=self.coef,
                                            lr=lr, max_norm=cfg.max_grad_norm,
                                            step=first_step + i)
                v_sum[g0:g1] += stats[:, 1] * self.v_scale
                e_sum[g0:g1] += stats[:, 2]
        return v_sum / n_mb, e_sum / n_mb


class AgentStepPPO(_FusedRollout):
    """Fused C kernels agent by agent (AMX tiles or fp32 FMA): the whole update phase of all
    agents in one C call, agent by agent (:meth:`FusedMLPTrainer.ppo_update`), so one gather serves every agent."""

    def update(self, data: Tensor, perm: Tensor, *, lr: float, first_step: int
               ) -> tuple[Tensor, Tensor]:
        cfg = self.cfg
        n_mb = cfg.update_epochs * cfg.num_minibatches
        (_, _, rows), = shuffled_groups(data, perm, self.K)
        stats = self.fused.ppo_update(rows, a0=0, minibatches=n_mb, coef=self.coef, lr=lr,
                                      max_norm=cfg.max_grad_norm, first_step=first_step)
        return stats[..., 1].sum(1) * self.v_scale / n_mb, stats[..., 2].sum(1) / n_mb
