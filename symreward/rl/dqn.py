"""Population-batched DQN (CleanRL ``dqn.py`` semantics, thesis appendix A.1 defaults).

K agents, each with E envs, a replay buffer of ``buffer_size`` transitions, a Q-network and a
target network, all stacked along a leading K axis. Every ``train_frequency`` iterations the
chunk of transitions just collected gets its shaping term (one evaluation per distinct expression
for the whole chunk), is written to the replay buffers, and every agent does one TD update on its
own minibatch. Epsilon-greedy decisions, random actions, reset noise and replay indices come from
per-agent counter-based streams, so agent k's run does not depend on K.

Bootstrapping uses ``terminated`` only (a truncated transition bootstraps from the final
observation, as CleanRL does). Greedy ties pick action 0 (``argmax``).

As in :mod:`symreward.rl.ppo`, the fused C kernels (:mod:`symreward.rl.fused`) run each chunk of
env steps and each TD update on the CPU; the torch code here is the reference and fallback.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from symreward.envs.cartpole import BatchedCartPole
from symreward.rl.config import AgentSpec, DQNConfig
from symreward.rl.evaluation import PeriodicEvaluator, greedy_rollout_of
from symreward.rl.fused import check_implementation as _check_implementation
from symreward.rl.fused import RolloutBuffers, make_fused_trainer
from symreward.rl.network import StackedAdam, StackedMLP, per_agent_clip_
from symreward.rl.population import torch_threads
from symreward.rl.results import EpisodeTracker, TrainingResult, collect_results
from symreward.rl.rng import AgentStreams
from symreward.rl.shaping import PopulationShaping

__all__ = ["train_dqn", "dqn_train_grads", "build_q_net"]

OBS_DIM = 4
ROW = 11  # obs(4), next_obs(4), action, reward, terminated
RAND_BLOCK = 512  # iterations whose randomness is drawn in one call
DEFAULT_AGENT_GROUP = 32


def build_q_net(seeds: Sequence[int], config: DQNConfig, *, device: torch.device) -> StackedMLP:
    """K Q-networks with torch's default ``nn.Linear`` init from ``torch.Generator(seed)``."""
    net = StackedMLP(len(seeds), (OBS_DIM, *config.hidden, 2), activation="relu", device=device)
    gens = [torch.Generator().manual_seed(int(s)) for s in seeds]
    one = StackedMLP(1, (OBS_DIM, *config.hidden, 2), activation="relu")
    for k, g in enumerate(gens):
        one.init_torch_default([g])
        for p_all, p_one in zip(net.params, one.params):
            p_all[k].copy_(p_one[0])
    return net


def dqn_train_grads(qnet: StackedMLP, target: StackedMLP, batch: Tensor, gamma: float
                    ) -> tuple[Tensor, Tensor]:
    """TD loss and hand-written gradient for one minibatch per agent.

    batch: (K, N, 11) replay rows. Writes d(sum_k loss_k)/d(params) into ``qnet.grad_flat``;
    returns per-agent (td_loss, mean Q of the taken actions), each (K,).
    """
    n = batch.shape[1]
    x = batch[..., 0:OBS_DIM]
    nx = batch[..., OBS_DIM:2 * OBS_DIM]
    a = batch[..., 8]
    r = batch[..., 9]
    term = batch[..., 10]
    target_max = target.forward(nx).amax(-1)
    td_target = r + gamma * target_max * (1.0 - term)
    q, acts = qnet.forward_train(x)
    take1 = a > 0.5
    qa = torch.where(take1, q[..., 1], q[..., 0])
    err = qa - td_target
    loss = (err * err).mean(1)
    g = err * (2.0 / n)
    zero = torch.zeros_like(g)
    dout = torch.stack((torch.where(take1, zero, g), torch.where(take1, g, zero)), -1)
    qnet.backward(acts, dout)
    return loss, qa.mean(1)


def train_dqn(agents: Sequence[AgentSpec], config: DQNConfig, *, device: str | torch.device = "cpu",
              progress: Callable[[int, int], None] | None = None,
              shaping: PopulationShaping | None = None, keep_params: bool = False,
              num_threads: int | None = 1, agent_group: int | None = DEFAULT_AGENT_GROUP,
              implementation: str = "auto") -> list[TrainingResult]:
    """Train K DQN agents in lockstep; see module docstring. Returns one result per agent.

    ``agent_group``: agents per block in the train step (a speed knob only; None = all).
    ``num_threads``: torch threads while training (see ``train_population``).
    ``keep_params``: put each agent's final Q-network weights in ``TrainingResult.params``.
    ``implementation``: "auto" (fused CPU kernels where they apply) or "torch" (reference code).
    """
    device = torch.device(device)
    with torch_threads(num_threads), torch.inference_mode():
        return _train(agents, config, device, progress, shaping, keep_params, agent_group,
                      _check_implementation(implementation))


def _epsilon(cfg: DQNConfig, step: int) -> float:
    duration = cfg.exploration_fraction * cfg.schedule_horizon  # a run stopped early decays alike
    if duration <= 0:
        return cfg.end_e
    slope = (cfg.end_e - cfg.start_e) / duration
    return max(slope * step + cfg.start_e, cfg.end_e)


def _train(agents: Sequence[AgentSpec], cfg: DQNConfig, device: torch.device,
           progress: Callable[[int, int], None] | None,
           shaping: PopulationShaping | None, keep_params: bool,
           agent_group: int | None, use_fused: bool) -> list[TrainingResult]:
    K, E, F = len(agents), cfg.num_envs, cfg.train_frequency
    B = K * E
    seeds = [a.seed for a in agents]
    if shaping is None:
        shaping = PopulationShaping([a.shaping for a in agents], device=device)
    env = BatchedCartPole([a.env for a in agents for _ in range(E)], device=device)
    streams = AgentStreams(seeds, device=device)
    qnet = build_q_net(seeds, cfg, device=device)
    target = StackedMLP(K, qnet.sizes, activation="relu", device=device)
    target.flat.copy_(qnet.flat)
    fused = (make_fused_trainer(qnet, nets_per_agent=1, precision=cfg.precision, eps=cfg.adam_eps,
                                batch_rows=cfg.batch_size) if use_fused else None)
    # the target network only runs forward passes: its trainer's Adam state stays unused
    fused_target = (make_fused_trainer(target, nets_per_agent=1, precision=cfg.precision,
                                       eps=cfg.adam_eps, batch_rows=cfg.batch_size)
                    if fused is not None else None)
    opt = StackedAdam(qnet, lr=cfg.learning_rate, eps=cfg.adam_eps) if fused is None else None
    tracker = EpisodeTracker(K, E, device=device)
    evaluator = (PeriodicEvaluator(seeds, [a.env for a in agents], cfg.eval,
                                   greedy_rollout_of(qnet, fused), device=device)
                 if cfg.eval is not None else None)
    cap = cfg.buffer_size
    replay = torch.zeros(K, cap, ROW, device=device)
    row_offset = (torch.arange(K, device=device) * cap).unsqueeze(1)
    group = K if agent_group is None else max(1, int(agent_group))
    if fused is not None and fused.amx:
        group = K  # the AMX step runs agent by agent anyway: one gather, one call
    filled, write_pos = 0, 0

    noise0 = streams.uniform("init_reset", 0, (E, OBS_DIM), dtype=torch.float64)
    obs = env.reset_states(noise0.reshape(B, OBS_DIM))
    n_iter = cfg.num_iterations
    total = n_iter * E
    # Preallocated: many small long-lived allocations between large temporaries fragment the
    # heap (glibc) and made RSS grow without bound.
    max_trains = n_iter // F + 1
    td_all = torch.zeros(K, max_trains, device=device)
    q_all = torch.zeros(K, max_trains, device=device)
    train_steps: list[int] = []
    trains = 0
    track: dict[str, list[Tensor]] = {"rew": [], "done": [], "len": []}
    track_rows = 0
    track_start = 0
    block = -1
    u_eps = rand_a = noise = None
    report_every = max(F, 500 // E)

    buf = RolloutBuffers(F, K, E, logits=False, device=device)
    i = 0
    while i < n_iter:
        chunk_end = min(i + F, n_iter)
        n = chunk_end - i
        t = 0
        while t < n:  # pieces that stay inside one block of random numbers
            it = i + t
            if it // RAND_BLOCK != block:
                block = it // RAND_BLOCK
                bits = streams.bits("rollout", block, (RAND_BLOCK, E, 6)).permute(1, 0, 2, 3)
                u_eps = ((bits[..., 0] >> 8).to(torch.float32) * (1.0 / 16777216.0)).contiguous()
                rand_a = (bits[..., 1] & 1).to(torch.bool).contiguous()
                noise = (bits[..., 2:].to(torch.float64) * (1.0 / 4294967296.0)).reshape(
                    RAND_BLOCK, B, OBS_DIM)
            j = it % RAND_BLOCK
            piece = min(n - t, RAND_BLOCK - j)
            eps = torch.tensor([_epsilon(cfg, (it + s) * E) for s in range(piece)],
                               dtype=torch.float32, device=device)
            if fused is not None:  # `piece` env steps of every agent in one C call
                obs = fused.rollout(env, obs.view(K, E, OBS_DIM), steps=piece,
                                    u=u_eps[j:j + piece], noise=noise[j:j + piece], out=buf,
                                    start=t, rand_a=rand_a[j:j + piece], eps=eps)
            else:
                for s in range(piece):
                    x = obs.view(K, E, OBS_DIM)
                    buf.xs[t + s] = x
                    q = qnet.forward(x)
                    greedy = q[..., 1] > q[..., 0]
                    act = torch.where(u_eps[j + s] < eps[s], rand_a[j + s], greedy)
                    buf.actions[t + s] = act
                    res = env.step(act.view(B), reset_noise=noise[j + s])
                    obs = res.obs
                    buf.final_obs[t + s] = res.final_obs
                    buf.terminated[t + s] = res.terminated
                    buf.truncated[t + s] = res.truncated
                    buf.lengths[t + s] = res.episode_length
            t += piece
        # rows (K, n*E, 11) in (iteration, env) order; CartPole's reward is 1 per step
        rows = torch.cat((
            buf.xs[:n].transpose(0, 1),
            buf.final_obs[:n].view(n, K, E, OBS_DIM).transpose(0, 1),
            buf.actions[:n].transpose(0, 1).unsqueeze(-1).to(torch.float32),
            torch.ones(K, n, E, 1, device=device),
            buf.terminated[:n].view(n, K, E, 1).transpose(0, 1).to(torch.float32),
        ), -1).reshape(K, n * E, ROW)
        track["rew"].append(torch.ones(n, B, device=device))
        track["done"].append(buf.terminated[:n] | buf.truncated[:n])
        track["len"].append(buf.lengths[:n].clone())
        track_rows += n
        if shaping.active:
            rows[..., 9] += shaping.term(rows[..., 0:OBS_DIM] if shaping.has_potential else None,
                                         rows[..., OBS_DIM:2 * OBS_DIM], rows[..., 10] > 0.5,
                                         agent_dim=0, gamma=cfg.gamma)
        pos = (write_pos + torch.arange(n * E, device=device)) % cap
        if n * E >= cap:  # chunk bigger than the buffer: keep its newest transitions
            rows, pos = rows[:, -cap:], pos[-cap:]
        replay.index_copy_(1, pos, rows)
        write_pos = (write_pos + n * E) % cap
        filled = min(filled + n * E, cap)
        i = chunk_end

        if track_rows >= 512 or i == n_iter:
            T = track_rows
            tracker.add(track_start * E, torch.cat(track["rew"]).view(T, K, E),
                        torch.cat(track["done"]).view(T, K, E), torch.cat(track["len"]).view(T, K, E))
            track_start += T
            track = {"rew": [], "done": [], "len": []}
            track_rows = 0

        if n == F and i * E > cfg.learning_starts:
            idx = streams.bits("replay", trains, (cfg.batch_size,)) % filled
            rows_idx = idx + row_offset
            trains += 1
            # per agent group, so each group's activations stay in cache (same results)
            for g0 in range(0, K, group):
                g1 = min(g0 + group, K)
                sub = qnet if (g0 == 0 and g1 == K) else qnet.subset(g0, g1)
                sub_t = target if sub is qnet else target.subset(g0, g1)
                # row gather via index_select on the flattened buffer (~5x faster than gather)
                batch = replay.view(K * cap, ROW).index_select(0, rows_idx[g0:g1].reshape(-1)).view(
                    g1 - g0, cfg.batch_size, ROW)
                if fused is not None:
                    stats = fused.dqn_step(batch, target=fused_target, a0=g0, gamma=cfg.gamma,
                                           lr=cfg.learning_rate, max_norm=cfg.max_grad_norm,
                                           step=trains)
                    td, qm = stats[:, 0], stats[:, 1]
                else:
                    td, qm = dqn_train_grads(sub, sub_t, batch, cfg.gamma)
                    if cfg.max_grad_norm is not None:
                        per_agent_clip_(sub, g1 - g0, cfg.max_grad_norm)
                    opt.step(sub, step=trains)
                td_all[g0:g1, trains - 1] = td
                q_all[g0:g1, trains - 1] = qm
            train_steps.append(i * E)
            if trains % cfg.target_network_frequency == 0:
                target.flat.copy_(qnet.flat)
                if fused_target is not None:
                    fused_target.refresh_shadows()
        if evaluator is not None:
            evaluator.after_update(i * E)
        if progress is not None and (i % report_every < F or i == n_iter):
            progress(i * E, total)

    td_a = td_all[:, :trains].cpu().numpy().astype(np.float64)
    q_a = q_all[:, :trains].cpu().numpy().astype(np.float64)
    return collect_results([a.seed for a in agents], tracker, total_steps=total,
                           steps=np.asarray(train_steps, dtype=np.int64),
                           metrics={"td_loss": td_a, "q_mean": q_a},
                           params_of=(lambda k: qnet.net_arrays(k, "q")) if keep_params else None,
                           shaping_stats=shaping.stats(),
                           eval_curves=None if evaluator is None else evaluator.curves())
