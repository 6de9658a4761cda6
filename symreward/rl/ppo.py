"""Population-batched PPO (CleanRL ``ppo.py`` semantics, thesis appendix A.2 defaults).

K agents x E envs run as one :class:`BatchedCartPole`. Actor and critic of every agent are two
networks of one :class:`StackedMLP` (2K nets; the critic head is padded to two outputs whose
second column stays exactly zero), so a rollout step or a minibatch is three batched matmuls for
the whole population. Losses are per agent (means over that agent's minibatch) and the gradients
are computed by hand, so agent k's gradient comes from agent k's data only. Advantage
normalisation, minibatch permutations and gradient clipping are per agent. All randomness comes
from per-agent counter-based streams (:mod:`symreward.rl.rng`), so agent k's run does not depend
on K or on the other agents.

Sampling: action 1 is taken iff ``logit(u) < l1 - l0`` for a uniform u, i.e. with probability
``softmax(l)[1]``.

Two implementations of the same algorithm: on the CPU the fused C kernels
(:mod:`symreward.rl.fused`) run each rollout in one call and each update either agent by agent
on AMX tiles or group by group around torch's bmm; the torch code here is the reference (and the
fallback where the kernels cannot be built, and on CUDA). ``implementation="torch"`` forces it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from symreward.envs.cartpole import BatchedCartPole
from symreward.rl.config import AgentSpec, PPOConfig
from symreward.rl.evaluation import PeriodicEvaluator, greedy_rollout_of
from symreward.rl.fused import check_implementation as _check_implementation
from symreward.rl.fused import RolloutBuffers, make_fused_trainer
from symreward.rl.native import Kernels
from symreward.rl.network import StackedAdam, StackedMLP, per_agent_clip_
from symreward.rl.population import torch_threads
from symreward.rl.results import EpisodeTracker, TrainingResult, collect_results
from symreward.rl.rng import AgentStreams
from symreward.rl.shaping import PopulationShaping

__all__ = ["train_ppo", "ppo_minibatch_grads", "build_ppo_net"]

OBS_DIM = 4
DEFAULT_AGENT_GROUP = 16


def build_ppo_net(seeds: Sequence[int], config: PPOConfig, *, device: torch.device) -> StackedMLP:
    """2K-net MLP: net 2k is agent k's actor, net 2k+1 its critic (CleanRL orthogonal init:
    hidden std sqrt(2), actor head 0.01, critic head 1.0, zero biases; critic drawn first from the
    agent's ``torch.Generator(seed)``)."""
    K = len(seeds)
    net = StackedMLP(2 * K, (OBS_DIM, *config.hidden, 2), activation="tanh", device=device)
    gens = []
    for s in seeds:
        g = torch.Generator().manual_seed(int(s))
        gens.extend([g, g])
    # CleanRL's Agent builds the critic before the actor; draw in that order.
    order = [j for k in range(K) for j in (2 * k + 1, 2 * k)]
    net_gen_order = StackedMLP(1, (OBS_DIM, *config.hidden, 2), activation="tanh")
    for j in order:
        is_critic = j % 2 == 1
        net_gen_order.init_cleanrl([gens[j]], head_std=[1.0 if is_critic else 0.01],
                                   zero_out_cols=[[1] if is_critic else []])
        for p_all, p_one in zip(net.params, net_gen_order.params):
            p_all[j].copy_(p_one[0])
    return net


def ppo_minibatch_grads(net: StackedMLP, mb: Tensor, config: PPOConfig) -> tuple[Tensor, Tensor, Tensor]:
    """Forward and hand-written backward of the PPO loss for one minibatch of every agent.

    mb: (K, M, 9) columns obs(4), action, old logprob, advantage, return, old value.
    Writes the gradients of ``sum_k loss_k`` into ``net.grad_flat``; returns per-agent
    (loss, value_loss, entropy), each (K,).
    """
    K, M = mb.shape[0], mb.shape[1]
    x = mb[..., :OBS_DIM]
    a = mb[..., 4]
    old_logp = mb[..., 5]
    adv = mb[..., 6]
    ret = mb[..., 7]
    old_v = mb[..., 8]
    if config.norm_adv:
        mean = adv.mean(1, keepdim=True)
        std = adv.std(1, keepdim=True)
        adv = (adv - mean) / (std + 1e-8)
    x2 = x.unsqueeze(1).expand(K, 2, M, OBS_DIM).reshape(2 * K, M, OBS_DIM)
    out, acts = net.forward_train(x2)
    o = out.view(K, 2, M, 2)
    d = o[:, 0, :, 1] - o[:, 0, :, 0]
    v = o[:, 1, :, 0]

    logp0 = -F.softplus(d)
    logp1 = d + logp0
    p1 = torch.sigmoid(d)
    p0 = 1.0 - p1
    new_logp = logp0 + a * d
    entropy = -(p0 * logp0 + p1 * logp1)
    ratio = torch.exp(new_logp - old_logp)
    c = config.clip_coef
    pg1 = -adv * ratio
    pg2 = -adv * ratio.clamp(1.0 - c, 1.0 + c)
    pg_loss = torch.maximum(pg1, pg2).mean(1)
    # d pg / d ratio: the unclipped branch where it is the max (inside the clip range both agree)
    g_logp = torch.where(pg1 >= pg2, -adv, 0.0) * ratio * (1.0 / M)
    g_d = g_logp * (a - p1) + (config.ent_coef / M) * (p0 * p1 * d)

    diff = v - ret
    if config.clip_vloss:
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

    dout = torch.stack((torch.stack((-g_d, g_d), -1), torch.stack((g_v, torch.zeros_like(g_v)), -1)), 1)
    net.backward(acts, dout.view(2 * K, M, 2))
    return loss, v_loss, ent_mean


def _kernel_coef(cfg: PPOConfig) -> Kernels.PPOCoef:
    return Kernels.PPOCoef(clip_coef=cfg.clip_coef, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
                           norm_adv=int(cfg.norm_adv), clip_vloss=int(cfg.clip_vloss))


def train_ppo(agents: Sequence[AgentSpec], config: PPOConfig, *, device: str | torch.device = "cpu",
              progress: Callable[[int, int], None] | None = None,
              shaping: PopulationShaping | None = None,
              agent_group: int | None = DEFAULT_AGENT_GROUP,
              keep_params: bool = False, num_threads: int | None = 1,
              implementation: str = "auto") -> list[TrainingResult]:
    """Train K PPO agents in lockstep; see module docstring. Returns one result per agent.

    ``agent_group``: agents per block in the update phase (a speed knob only; None = all).
    ``num_threads``: torch threads while training (see ``train_population``).
    ``keep_params``: put each agent's final weights in ``TrainingResult.params``.
    ``implementation``: "auto" (the fused CPU kernels where they apply, see
    :func:`symreward.rl.fused.make_fused_trainer`) or "torch" (the reference torch code).
    """
    device = torch.device(device)
    with torch_threads(num_threads), torch.inference_mode():
        return _train(agents, config, device, progress, shaping, agent_group, keep_params,
                      _check_implementation(implementation))


def _train(agents: Sequence[AgentSpec], cfg: PPOConfig, device: torch.device,
           progress: Callable[[int, int], None] | None,
           shaping: PopulationShaping | None, agent_group: int | None,
           keep_params: bool, use_fused: bool) -> list[TrainingResult]:
    K, E, T = len(agents), cfg.num_envs, cfg.num_steps
    B, N, M = K * E, cfg.batch_size, cfg.minibatch_size
    seeds = [a.seed for a in agents]
    if shaping is None:
        shaping = PopulationShaping([a.shaping for a in agents], device=device)
    env = BatchedCartPole([a.env for a in agents for _ in range(E)], device=device)
    streams = AgentStreams(seeds, device=device)
    net = build_ppo_net(seeds, cfg, device=device)
    fused = (make_fused_trainer(net, nets_per_agent=2, precision=cfg.precision, eps=cfg.adam_eps,
                                batch_rows=M) if use_fused else None)
    opt = StackedAdam(net, lr=cfg.learning_rate, eps=cfg.adam_eps) if fused is None else None
    loss_coef = _kernel_coef(cfg) if fused is not None else None
    tracker = EpisodeTracker(K, E, device=device)
    buf = RolloutBuffers(T + 1, K, E, logits=True, device=device)  # + the bootstrap obs
    evaluator = (PeriodicEvaluator(seeds, [a.env for a in agents], cfg.eval,
                                   greedy_rollout_of(net, fused, first=0, step=2), device=device)
                 if cfg.eval is not None else None)  # actors are nets 0, 2, 4, ...

    def actor_forward(x: Tensor, out: Tensor) -> Tensor:
        """Actor outputs (K, E, 2) of observations x (K, E, 4), written into out (torch path)."""
        full = net.forward(x.unsqueeze(1).expand(K, 2, E, OBS_DIM).reshape(2 * K, E, OBS_DIM))
        return out.copy_(full.view(K, 2, E, 2)[:, 0])

    def critic_values(x: Tensor) -> Tensor:
        """Critic values (K, R) of observations x (K, R, 4): one batched pass per rollout."""
        if fused is not None:
            return fused.forward(x, net0=1, net_step=2, nets=K, nets_per_in=1)[..., 0]
        R = x.shape[1]
        full = net.forward(x.unsqueeze(1).expand(K, 2, R, OBS_DIM).reshape(2 * K, R, OBS_DIM))
        return full.view(K, 2, R, 2)[:, 1, :, 0]

    noise0 = streams.uniform("init_reset", 0, (E, OBS_DIM), dtype=torch.float64)
    obs = env.reset_states(noise0.reshape(B, OBS_DIM))
    num_updates = cfg.num_updates
    total = num_updates * N
    n_mb = cfg.update_epochs * cfg.num_minibatches
    group = K if agent_group is None else max(1, int(agent_group))
    if fused is not None and fused.amx:
        group = K  # the AMX update runs agent by agent anyway: one gather, one call
    # preallocated (small long-lived allocations between big temporaries fragment the heap)
    vl_all = torch.zeros(K, num_updates, device=device)
    en_all = torch.zeros(K, num_updates, device=device)
    steps: list[int] = []

    for update in range(1, num_updates + 1):
        lr = cfg.learning_rate
        if cfg.anneal_lr:
            # over the schedule's horizon: a run stopped early anneals like the longer one
            lr = (1.0 - (update - 1.0) / cfg.schedule_updates) * cfg.learning_rate
        # All of this rollout's randomness at once: (T, K, E, 5) = action uniform + reset noise.
        bits = streams.bits("rollout", update, (T, E, 5)).permute(1, 0, 2, 3)
        u = (bits[..., 0] >> 8).to(torch.float32) * (1.0 / 16777216.0)
        logit_u = torch.log(u) - torch.log1p(-u)
        noise = (bits[..., 1:].to(torch.float64) * (1.0 / 4294967296.0)).reshape(T, B, OBS_DIM)

        if fused is not None:  # the whole rollout in one C call
            obs = fused.rollout(env, obs.view(K, E, OBS_DIM), steps=T, u=logit_u, noise=noise,
                                out=buf)
        else:
            for t in range(T):
                x = obs.view(K, E, OBS_DIM)
                buf.xs[t] = x
                o = actor_forward(x, buf.logits[t])
                act = logit_u[t] < (o[..., 1] - o[..., 0])
                buf.actions[t] = act
                res = env.step(act.view(B), reset_noise=noise[t])
                obs = res.obs
                buf.final_obs[t] = res.final_obs
                buf.terminated[t] = res.terminated
                buf.truncated[t] = res.truncated
                buf.lengths[t] = res.episode_length
        buf.xs[T] = obs.view(K, E, OBS_DIM)                         # bootstrap observations
        obs_all = buf.xs                                            # (T + 1, K, E, 4)
        v_all = critic_values(obs_all.permute(1, 0, 2, 3).reshape(K, (T + 1) * E, OBS_DIM))
        v_all = v_all.view(K, T + 1, E).permute(1, 0, 2)            # (T + 1, K, E)
        values, next_value = v_all[:T], v_all[T]
        obs_b = obs_all[:T]                                         # (T, K, E, 4)
        act_b = buf.actions[:T].to(torch.float32)                   # (T, K, E)
        rew_b = torch.ones(T, K, E, device=device)                  # CartPole: 1 per step
        done_b = (buf.terminated[:T] | buf.truncated[:T]).view(T, K, E)
        len_b = buf.lengths[:T].view(T, K, E)
        tracker.add((update - 1) * N, rew_b, done_b, len_b)
        if shaping.active:
            fin_b = buf.final_obs[:T].view(T, K, E, OBS_DIM)
            term_b = buf.terminated[:T].view(T, K, E)
            rew_b = rew_b + shaping.term(obs_b if shaping.has_potential else None, fin_b, term_b,
                                         agent_dim=1, gamma=cfg.gamma)

        d = buf.logits[:T, ..., 1] - buf.logits[:T, ..., 0]
        logp = -F.softplus(d) + act_b * d
        nonterminal = 1.0 - done_b.to(torch.float32)
        next_values = torch.cat((values[1:], next_value.unsqueeze(0)), 0)
        delta = rew_b + cfg.gamma * next_values * nonterminal - values
        coef = (cfg.gamma * cfg.gae_lambda) * nonterminal
        adv = torch.empty_like(delta)
        adv[T - 1] = delta[T - 1]
        for t in range(T - 2, -1, -1):
            torch.addcmul(delta[t], coef[t], adv[t + 1], out=adv[t])
        returns = adv + values

        data = torch.cat((obs_b, act_b.unsqueeze(-1), logp.unsqueeze(-1), adv.unsqueeze(-1),
                          returns.unsqueeze(-1), values.unsqueeze(-1)), -1)   # (T, K, E, 9)
        data = data.permute(1, 0, 2, 3).reshape(K, N, 9)
        perm = streams.permutations("minibatch", update, (cfg.update_epochs, N)).view(
            K, cfg.update_epochs * N)
        v_sum = torch.zeros(K, device=device)
        e_sum = torch.zeros(K, device=device)
        row_offset = (torch.arange(min(group, K), device=device) * N).unsqueeze(1)
        # The update is independent per agent: run it group by group so that each group's
        # activations stay in cache (same results, fewer cache misses at large K).
        for g0 in range(0, K, group):
            g1 = min(g0 + group, K)
            sub = net.subset(2 * g0, 2 * g1) if fused is None else None
            rows = (perm[g0:g1] + row_offset[: g1 - g0]).view(-1)
            shuffled = data[g0:g1].reshape(-1, 9).index_select(0, rows).view(g1 - g0, -1, 9)
            if fused is not None and fused.amx:  # all minibatches of the group in one C call
                stats = fused.ppo_update(shuffled, a0=g0, minibatches=n_mb, coef=loss_coef, lr=lr,
                                         max_norm=cfg.max_grad_norm,
                                         first_step=(update - 1) * n_mb + 1)
                v_sum[g0:g1] = stats[..., 1].sum(1)
                e_sum[g0:g1] = stats[..., 2].sum(1)
                continue
            for i in range(cfg.update_epochs * cfg.num_minibatches):
                mb = shuffled[:, i * M:(i + 1) * M]
                step = (update - 1) * n_mb + i + 1
                if fused is not None:
                    stats = fused.ppo_step(mb, a0=g0, coef=loss_coef, lr=lr, max_norm=cfg.max_grad_norm,
                                           step=step)
                    v_loss, ent = stats[:, 1], stats[:, 2]
                else:
                    _, v_loss, ent = ppo_minibatch_grads(sub, mb, cfg)
                    per_agent_clip_(sub, g1 - g0, cfg.max_grad_norm)
                    opt.lr = lr
                    opt.step(sub, step=step)
                v_sum[g0:g1] += v_loss
                e_sum[g0:g1] += ent
        vl_all[:, update - 1] = v_sum / n_mb
        en_all[:, update - 1] = e_sum / n_mb
        steps.append(update * N)
        if evaluator is not None:
            evaluator.after_update(update * N)
        if progress is not None:
            progress(update * N, total)

    vl = vl_all.cpu().numpy().astype(np.float64)
    en = en_all.cpu().numpy().astype(np.float64)
    def params_of(k: int) -> dict[str, np.ndarray]:
        return {**net.net_arrays(2 * k, "actor"), **net.net_arrays(2 * k + 1, "critic", out_cols=1)}

    return collect_results([a.seed for a in agents], tracker, total_steps=total,
                           steps=np.asarray(steps, dtype=np.int64),
                           metrics={"value_loss": vl, "entropy": en},
                           params_of=params_of if keep_params else None,
                           shaping_stats=shaping.stats(),
                           eval_curves=None if evaluator is None else evaluator.curves())
