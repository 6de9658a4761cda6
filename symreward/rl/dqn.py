"""Population-batched DQN (CleanRL ``dqn.py`` semantics, thesis appendix A.1 defaults).

K agents, each with E envs, a replay buffer of ``buffer_size`` transitions, a Q-network and a
target network, all stacked along a leading K axis. Every ``train_frequency`` iterations the
chunk of transitions just collected gets its shaping term (one evaluation per distinct expression
for the whole chunk), is written to the replay buffers, and every agent does ``gradient_steps``
TD updates (a train), each on a minibatch of its own (SB3's ``gradient_steps``; gradient step j
of the run draws replay stream counter j, so one step per train draws what it always drew).
The target network is copied every ``target_network_frequency`` trains; a train's ``td_loss``
and ``q_mean`` are the means over its gradient steps. Epsilon-greedy decisions, random actions, reset noise and replay indices come from
per-agent counter-based streams, so agent k's run does not depend on K.

Bootstrapping uses ``terminated`` only (a truncated transition bootstraps from the final
observation, as CleanRL does). Greedy ties pick action 0 (``argmax``).

This module is the algorithm; how the Q-networks run (the torch reference, the fused C kernels
around torch's bmm, or on AMX tiles) is one :class:`symreward.rl.dqn_impl.DQNImpl`, chosen once
by :func:`symreward.rl.dqn_impl.make_dqn_impl` (as in :mod:`symreward.rl.ppo`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from symreward.envs.spec import EnvSpec
from symreward.rl.config import AgentSpec, DQNConfig
from symreward.rl.dqn_impl import REPLAY_COLS as ROW
from symreward.rl.dqn_impl import dqn_train_grads, make_dqn_impl
from symreward.rl.evaluation import PeriodicEvaluator
from symreward.rl.fused import check_implementation as _check_implementation
from symreward.rl.fused import RolloutBuffers
from symreward.rl.network import StackedMLP
from symreward.rl.threads import torch_threads
from symreward.rl.ppo import agents_spec, use_fused_for
from symreward.rl.results import EpisodeTracker, TrainingResult, collect_results
from symreward.rl.rng import AgentStreams
from symreward.rl.shaping import PopulationShaping

if TYPE_CHECKING:
    from symreward.envs.protocol import BatchedEnv
    from symreward.rl.dqn_impl import DQNImpl

__all__ = ["train_dqn", "dqn_train_grads", "build_q_net"]

OBS_DIM = 4
RAND_BLOCK = 512  # iterations whose randomness is drawn in one call
DEFAULT_AGENT_GROUP = 32


def build_q_net(seeds: Sequence[int], config: DQNConfig, *, device: torch.device,
                obs_dim: int = OBS_DIM, n_actions: int = 2) -> StackedMLP:
    """K Q-networks (obs_dim -> hidden -> n_actions) with torch's default ``nn.Linear`` init
    from ``torch.Generator(seed)``."""
    sizes = (obs_dim, *config.hidden, n_actions)
    net = StackedMLP(len(seeds), sizes, activation="relu", device=device)
    gens = [torch.Generator().manual_seed(int(s)) for s in seeds]
    one = StackedMLP(1, sizes, activation="relu")
    for k, g in enumerate(gens):
        one.init_torch_default([g])
        for p_all, p_one in zip(net.params, one.params):
            p_all[k].copy_(p_one[0])
    return net


def train_dqn(agents: Sequence[AgentSpec], config: DQNConfig, *, device: str | torch.device = "cpu",
              progress: Callable[[int, int], None] | None = None,
              shaping: PopulationShaping | None = None, keep_params: bool = False,
              num_threads: int | None = 1, agent_group: int | None = DEFAULT_AGENT_GROUP,
              implementation: str = "auto") -> list[TrainingResult]:
    """Train K DQN agents in lockstep; see module docstring. Returns one result per agent.

    ``agent_group``: agents per block in the train step (a speed knob only; None = all).
    ``num_threads``: torch threads while training (see ``train_population``).
    ``keep_params``: put each agent's final Q-network weights in ``TrainingResult.params``.
    ``implementation``: "auto" (fused CPU kernels where they apply), "bmm" (the fused kernels
    with torch's bmm for the hidden matmuls) or "torch" (reference code).
    """
    device = torch.device(device)
    _check_implementation(implementation)
    with torch_threads(num_threads), torch.inference_mode():
        return _train(agents, config, device, progress, shaping, keep_params, agent_group,
                      implementation)


def _epsilon(cfg: DQNConfig, step: int) -> float:
    duration = cfg.exploration_fraction * cfg.schedule_horizon  # a run stopped early decays alike
    if duration <= 0:
        return cfg.end_e
    slope = (cfg.end_e - cfg.start_e) / duration
    return max(slope * step + cfg.start_e, cfg.end_e)


@dataclass
class _DQNRun:
    """What one DQN training sets up before its loop: the population's environment, networks,
    replay buffers, evaluator and streams, the first observations and the preallocated
    per-train metrics."""

    seeds: list[int]
    spec: EnvSpec
    shaping: PopulationShaping
    env: BatchedEnv
    streams: AgentStreams
    qnet: StackedMLP
    impl: DQNImpl
    evaluator: PeriodicEvaluator | None
    episodes: _ChunkedTracker
    replay: _Replay
    randomness: _RandomBlocks
    buf: RolloutBuffers
    obs: Tensor  # (K, E, D)
    td_all: Tensor  # (K, iterations // train_frequency + 1) TD losses, per train
    q_all: Tensor  # (K, iterations // train_frequency + 1) mean Q-values, per train
    td_g: Tensor  # (gradient_steps, K) TD losses, per gradient step of one train
    q_g: Tensor  # (gradient_steps, K) mean Q-values, per gradient step of one train


def _setup(agents: Sequence[AgentSpec], cfg: DQNConfig, device: torch.device,
           shaping: PopulationShaping | None, agent_group: int | None,
           implementation: str) -> _DQNRun:
    """Build everything the training loop of :func:`_train` reads, up to the first
    observations (the initial reset, from the agents' ``init_reset`` streams)."""
    K, E, F = len(agents), cfg.num_envs, cfg.train_frequency
    seeds = [a.seed for a in agents]
    spec = agents_spec(agents)
    D, A = spec.obs_dim, spec.num_actions
    use_fused = use_fused_for(spec, implementation != "torch")
    if shaping is None:
        shaping = PopulationShaping([a.shaping for a in agents], device=device, env=spec)
    env = spec.make_env([a.env for a in agents for _ in range(E)], device=device)
    streams = AgentStreams(seeds, device=device)
    qnet = build_q_net(seeds, cfg, device=device, obs_dim=D, n_actions=A)
    target = StackedMLP(K, qnet.sizes, activation="relu", device=device)
    target.flat.copy_(qnet.flat)
    impl = make_dqn_impl(qnet, target, cfg, use_fused=use_fused, agent_group=agent_group,
                         agent_steps=implementation == "auto")
    evaluator = (PeriodicEvaluator(seeds, [a.env for a in agents], cfg.eval, impl.greedy_rollout,
                                   device=device) if cfg.eval is not None else None)
    episodes = _ChunkedTracker(EpisodeTracker(K, E, device=device), spec)
    replay = _Replay(K, cfg.buffer_size, device=device, cols=2 * D + 3)
    randomness = _RandomBlocks(streams, E, spec)
    buf = RolloutBuffers(F, K, E, logits=False, device=device, obs_dim=D, n_actions=A)
    if spec.env_rewards:  # the env's own rewards (the gymnasium adapter; torch path only)
        buf.rewards = torch.empty(F, K * E, device=device)
    noise0 = streams.uniform("init_reset", 0, (E, spec.noise_dim), dtype=torch.float64)
    obs = env.reset_states(noise0.reshape(K * E, spec.noise_dim)).view(K, E, D)
    n_iter = cfg.num_iterations
    # Preallocated: many small long-lived allocations between large temporaries fragment the
    # heap (glibc) and made RSS grow without bound.
    td_all = torch.zeros(K, n_iter // F + 1, device=device)
    q_all = torch.zeros(K, n_iter // F + 1, device=device)
    G = cfg.gradient_steps
    td_g = torch.zeros(G, K, device=device)  # per gradient step of one train
    q_g = torch.zeros(G, K, device=device)
    return _DQNRun(seeds, spec, shaping, env, streams, qnet, impl, evaluator, episodes, replay,
                   randomness, buf, obs, td_all, q_all, td_g, q_g)


def _train(agents: Sequence[AgentSpec], cfg: DQNConfig, device: torch.device,
           progress: Callable[[int, int], None] | None,
           shaping: PopulationShaping | None, keep_params: bool,
           agent_group: int | None, implementation: str) -> list[TrainingResult]:
    """The DQN training of :func:`train_dqn`: setup, the loop of rollouts and trains, results."""
    E, F, G, n_iter = cfg.num_envs, cfg.train_frequency, cfg.gradient_steps, cfg.num_iterations
    run = _setup(agents, cfg, device, shaping, agent_group, implementation)
    spec, env, streams, impl, buf = run.spec, run.env, run.streams, run.impl, run.buf
    shaping, episodes, replay, randomness = run.shaping, run.episodes, run.replay, run.randomness
    td_all, q_all, td_g, q_g = run.td_all, run.q_all, run.td_g, run.q_g
    D, obs, evaluator = spec.obs_dim, run.obs, run.evaluator
    train_steps: list[int] = []
    report_every = max(F, 500 // E)

    for i in range(0, n_iter, F):
        n = min(F, n_iter - i)
        t = 0
        while t < n:  # pieces that stay inside one block of random numbers
            u, rand_a, noise = randomness.piece(i + t, n - t)
            eps = torch.tensor([_epsilon(cfg, (i + t + s) * E) for s in range(u.shape[0])],
                               dtype=torch.float32, device=device)
            obs = impl.rollout(env, obs, u=u, rand_a=rand_a, eps=eps, noise=noise, out=buf,
                               start=t)
            t += u.shape[0]
        rows = _transitions(buf, n, spec)
        episodes.add(buf, n, flush=i + n == n_iter)
        if shaping.active:
            rows[..., 2 * D + 1] += shaping.term(rows[..., 0:D] if shaping.has_potential else None,
                                                 rows[..., D:2 * D], rows[..., 2 * D + 2] > 0.5,
                                                 agent_dim=0, gamma=cfg.gamma)
        replay.add(rows)

        if n == F and (i + n) * E > cfg.learning_starts:
            k = len(train_steps)
            if G == 1:
                idx = replay.sample(streams.bits("replay", k, (cfg.batch_size,)))
                impl.update(replay.rows, idx, step=k + 1, td=td_all[:, k], q=q_all[:, k])
            else:  # gradient step j of the run: its own minibatch, Adam step j + 1
                for j in range(k * G, (k + 1) * G):
                    idx = replay.sample(streams.bits("replay", j, (cfg.batch_size,)))
                    impl.update(replay.rows, idx, step=j + 1, td=td_g[j - k * G],
                                q=q_g[j - k * G])
                td_all[:, k], q_all[:, k] = td_g.mean(0), q_g.mean(0)  # the train's means
            train_steps.append((i + n) * E)
            if (k + 1) % cfg.target_network_frequency == 0:
                impl.sync_target()
        if evaluator is not None:
            evaluator.after_update((i + n) * E)
        if progress is not None and ((i + n) % report_every < F or i + n == n_iter):
            progress((i + n) * E, n_iter * E)

    return _results(run, cfg, train_steps, keep_params)


def _results(run: _DQNRun, cfg: DQNConfig, train_steps: list[int],
             keep_params: bool) -> list[TrainingResult]:
    """The per-agent results of a finished training: episodes, per-train metrics (trains at
    env steps ``train_steps``), final Q-network weights where kept, shaping statistics and
    evaluations."""
    trains, qnet = len(train_steps), run.qnet
    metrics = {"td_loss": run.td_all[:, :trains].cpu().numpy().astype(np.float64),
               "q_mean": run.q_all[:, :trains].cpu().numpy().astype(np.float64)}
    return collect_results(run.seeds, run.episodes.tracker,
                           total_steps=cfg.num_iterations * cfg.num_envs, spec=run.spec,
                           steps=np.asarray(train_steps, dtype=np.int64), metrics=metrics,
                           params_of=(lambda k: qnet.net_arrays(k, "q")) if keep_params else None,
                           shaping_stats=run.shaping.stats(),
                           eval_curves=None if run.evaluator is None else run.evaluator.curves())


def _rewards(spec: EnvSpec, terminated: Tensor, env_rewards: Tensor | None = None) -> Tensor:
    """Unshaped rewards (terminated's shape) float32: the env's own ``env_rewards`` (same
    shape) where given, else the spec's (:meth:`EnvSpec.reward`; CartPole: 1 per step)."""
    if env_rewards is not None:
        return env_rewards
    return spec.reward(terminated)


def _transitions(buf: RolloutBuffers, n: int, spec: EnvSpec) -> Tensor:
    """Replay rows (K, n*E, 2D+3) of the first n steps in ``buf``, in (iteration, env) order,
    with the spec's unshaped reward (CartPole: 1 per step)."""
    _, K, E, D = buf.xs.shape
    term = buf.terminated[:n].view(n, K, E, 1).transpose(0, 1)
    return torch.cat((
        buf.xs[:n].transpose(0, 1),
        buf.final_obs[:n].view(n, K, E, D).transpose(0, 1),
        buf.actions[:n].transpose(0, 1).unsqueeze(-1).to(torch.float32),
        _rewards(spec, term, None if buf.rewards is None
                 else buf.rewards[:n].view(n, K, E, 1).transpose(0, 1)),
        term.to(torch.float32),
    ), -1).reshape(K, n * E, 2 * D + 3)


class _RandomBlocks:
    """The exploration and autoreset randomness, drawn RAND_BLOCK iterations at a time (one
    stream call per block, so the numbers do not depend on the train frequency)."""

    def __init__(self, streams: AgentStreams, envs: int, spec: EnvSpec) -> None:
        self.streams, self.E = streams, envs
        self.A, self.Q = spec.num_actions, spec.noise_dim
        self.block = -1

    def piece(self, it: int, n: int) -> tuple[Tensor, Tensor, Tensor]:
        """Iterations it .. it + T - 1 (T <= n, the rest of the block): epsilon uniforms
        (T, K, E) float32, random actions (T, K, E) (bool for two actions, else int64 indices)
        and reset noise (T, K*E, noise_dim) float64."""
        if it // RAND_BLOCK != self.block:
            self.block = it // RAND_BLOCK
            bits = self.streams.bits("rollout", self.block, (RAND_BLOCK, self.E, 2 + self.Q))
            bits = bits.permute(1, 0, 2, 3)
            self.u = ((bits[..., 0] >> 8).to(torch.float32) * (1.0 / 16777216.0)).contiguous()
            if self.A == 2:
                self.rand_a = (bits[..., 1] & 1).to(torch.bool).contiguous()
            else:
                self.rand_a = (bits[..., 1] % self.A).contiguous()
            self.noise = (bits[..., 2:].to(torch.float64) * (1.0 / 4294967296.0)).reshape(
                RAND_BLOCK, -1, self.Q)
        j = it % RAND_BLOCK
        sl = slice(j, j + min(n, RAND_BLOCK - j))
        return self.u[sl], self.rand_a[sl], self.noise[sl]


class _Replay:
    """K ring buffers of ``capacity`` replay rows each, (K, capacity, 11), written in lockstep."""

    def __init__(self, agents: int, capacity: int, *, device: torch.device, cols: int = ROW
                 ) -> None:
        self.rows = torch.zeros(agents, capacity, cols, device=device)
        self.capacity = capacity
        self.filled, self.write_pos = 0, 0
        self._offset = (torch.arange(agents, device=device) * capacity).unsqueeze(1)

    def add(self, rows: Tensor) -> None:
        """Append rows (K, n, 11) to every agent's buffer, overwriting the oldest."""
        n, cap = rows.shape[1], self.capacity
        pos = (self.write_pos + torch.arange(n, device=rows.device)) % cap
        if n >= cap:  # chunk bigger than the buffer: keep its newest transitions
            rows, pos = rows[:, -cap:], pos[-cap:]
        self.rows.index_copy_(1, pos, rows)
        self.write_pos = (self.write_pos + n) % cap
        self.filled = min(self.filled + n, cap)

    def sample(self, bits: Tensor) -> Tensor:
        """Flat row indices (K, M) into ``rows.view(K * capacity, 11)`` of uniform draws of the
        filled rows, from random bits (K, M) int64."""
        return bits % self.filled + self._offset


class _ChunkedTracker:
    """Feeds an :class:`EpisodeTracker` chunk by chunk, in batches of at least 512 iterations
    (fewer, larger calls)."""

    def __init__(self, tracker: EpisodeTracker, spec: EnvSpec) -> None:
        self.tracker, self.spec = tracker, spec
        self._term: list[Tensor] = []
        self._done: list[Tensor] = []
        self._len: list[Tensor] = []
        self._start, self._rows = 0, 0

    def add(self, buf: RolloutBuffers, n: int, *, flush: bool) -> None:
        """Record the first n steps of ``buf``; pass them on once 512 have gathered or ``flush``."""
        self._done.append(buf.terminated[:n] | buf.truncated[:n])
        # the env's own rewards where it has them, else termination (the spec's rewards)
        self._term.append(buf.terminated[:n].clone() if buf.rewards is None
                          else buf.rewards[:n].clone())
        self._len.append(buf.lengths[:n].clone())
        self._rows += n
        if self._rows < 512 and not flush:
            return
        rows = self._rows
        _, K, E, _ = buf.xs.shape
        shape = (rows, K, E)
        term = torch.cat(self._term).view(shape)
        self.tracker.add(self._start * E, _rewards(self.spec, term, None if
                                                   term.dtype == torch.bool else term),
                         torch.cat(self._done).view(shape), torch.cat(self._len).view(shape))
        self._start += rows
        self._done, self._len, self._term, self._rows = [], [], [], 0
