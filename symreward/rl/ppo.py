"""Population-batched PPO (CleanRL ``ppo.py`` semantics, thesis appendix A.2 defaults).

K agents x E envs run as one batched env (:class:`symreward.envs.protocol.BatchedEnv`). Actor
and critic of every agent are two networks of one :class:`StackedMLP` (2K nets; the critic head
is padded to two outputs whose second column stays exactly zero), so a rollout step or a
minibatch is three batched matmuls for the whole population. Losses are per agent (means over
that agent's minibatch) and the gradients are computed by hand, so agent k's gradient comes from
agent k's data only. Advantage normalisation, minibatch permutations and gradient clipping are
per agent. All randomness comes from per-agent counter-based streams (:mod:`symreward.rl.rng`),
so agent k's run does not depend on K or on the other agents.

Sampling: action 1 is taken iff ``logit(u) < l1 - l0`` for a uniform u, i.e. with probability
``softmax(l)[1]``. With more than two actions (MountainCar, Acrobot) the action is the inverse
CDF of ``softmax(l)`` at u (the first action whose cumulative probability exceeds u).

The environment, its observation size and action count come from the agents' env parameters'
spec (:func:`symreward.envs.spec.spec_of_params`); the fused kernels step CartPole,
MountainCar-v0 and Acrobot-v1 (:func:`symreward.rl.fused.fused_refusal`), other environments
run on the torch reference path.

``normalize_obs`` / ``normalize_reward`` (the RL Zoo's ``normalize: true``): SB3's VecNormalize
per agent (:mod:`symreward.rl.normalize`). The networks read, and the update rows hold, the
observations normalised with the statistics of the step that produced them; the shaping reads the
raw ones; the rewards GAE sees are the total (env + shaping) rewards divided by the running std
of their discounted return; the periodic evaluation normalises with the statistics of its moment
and updates none. The statistics after each update are update metrics (``obs_mean.<variable>``,
``obs_var.<variable>``, ``return_var``), the final ones ``TrainingResult.normalization``.

This module is the algorithm; how the networks run (the torch reference, the fused C kernels
around torch's bmm, or on AMX tiles) is one :class:`symreward.rl.ppo_impl.PPOImpl`, chosen once
by :func:`symreward.rl.ppo_impl.make_ppo_impl`. ``implementation="torch"`` forces the reference
(also the fallback where the kernels cannot be built, and on CUDA).
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from symreward.envs.spec import EnvSpec, spec_of_params
from symreward.rl.config import AgentSpec, PPOConfig
from symreward.rl.evaluation import PeriodicEvaluator
from symreward.rl.fused import check_implementation as _check_implementation
from symreward.rl.fused import RolloutBuffers, fused_refusal
from symreward.rl.network import StackedMLP
from symreward.rl.normalize import normalizer_of
from symreward.rl.ppo_impl import UPDATE_COLS, make_ppo_impl, ppo_minibatch_grads
from symreward.rl.ppo_impl import kernel_coef as _kernel_coef  # noqa: F401 (tests use it)
from symreward.rl.threads import torch_threads
from symreward.rl.results import EpisodeTracker, TrainingResult, collect_results
from symreward.rl.rng import AgentStreams
from symreward.rl.shaping import PopulationShaping

if TYPE_CHECKING:
    from symreward.envs.protocol import BatchedEnv
    from symreward.rl.normalize import Normalizer
    from symreward.rl.ppo_impl import PPOImpl

__all__ = ["train_ppo", "ppo_minibatch_grads", "build_ppo_net", "agents_spec"]

OBS_DIM = 4
DEFAULT_AGENT_GROUP = 16


def agents_spec(agents: Sequence[AgentSpec]) -> EnvSpec:
    """The one environment spec of all ``agents``' env parameters.

    Raises:
        ValueError: the agents train in different environments.
    """
    specs = {spec_of_params(a.env).name: spec_of_params(a.env) for a in agents}
    if len(specs) != 1:
        raise ValueError(f"one population trains in one environment, got {', '.join(specs)}")
    return next(iter(specs.values()))


_TOLD: set[str] = set()


def use_fused_for(spec: EnvSpec, use_fused: bool) -> bool:
    """Whether the fused kernels may train ``spec``; says once per process on stderr when
    they would have been used but cannot (an environment the kernels do not step)."""
    why = fused_refusal(spec) if use_fused else None
    if why is None:
        return use_fused
    if spec.name not in _TOLD:
        _TOLD.add(spec.name)
        print(f"symreward: {why}", file=sys.stderr)
    return False


def build_ppo_net(seeds: Sequence[int], config: PPOConfig, *, device: torch.device,
                  obs_dim: int = OBS_DIM, n_actions: int = 2) -> StackedMLP:
    """2K-net MLP (obs_dim -> hidden -> n_actions): net 2k is agent k's actor, net 2k+1 its
    critic (CleanRL orthogonal init: hidden std sqrt(2), actor head 0.01, critic head 1.0, zero
    biases; critic drawn first from the agent's ``torch.Generator(seed)``; the critic's value is
    output 0, its other outputs stay exactly zero)."""
    K = len(seeds)
    sizes = (obs_dim, *config.hidden, n_actions)
    net = StackedMLP(2 * K, sizes, activation="tanh", device=device)
    gens = []
    for s in seeds:
        g = torch.Generator().manual_seed(int(s))
        gens.extend([g, g])
    # CleanRL's Agent builds the critic before the actor; draw in that order.
    order = [j for k in range(K) for j in (2 * k + 1, 2 * k)]
    net_gen_order = StackedMLP(1, sizes, activation="tanh")
    for j in order:
        is_critic = j % 2 == 1
        net_gen_order.init_cleanrl([gens[j]], head_std=[1.0 if is_critic else 0.01],
                                   zero_out_cols=[list(range(1, n_actions)) if is_critic else []])
        for p_all, p_one in zip(net.params, net_gen_order.params):
            p_all[j].copy_(p_one[0])
    return net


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
    :func:`symreward.rl.ppo_impl.make_ppo_impl`), "bmm" (the fused kernels with torch's bmm for
    the hidden matmuls, never agent by agent) or "torch" (the reference torch code).
    """
    device = torch.device(device)
    _check_implementation(implementation)
    with torch_threads(num_threads), torch.inference_mode():
        return _train(agents, config, device, progress, shaping, agent_group, keep_params,
                      implementation)


@dataclass
class _PPORun:
    """What one PPO training sets up before its loop: the population's environment, networks,
    buffers, normaliser, evaluator and streams, the first observations and the preallocated
    per-update metrics."""

    seeds: list[int]
    spec: EnvSpec
    shaping: PopulationShaping
    env: BatchedEnv
    streams: AgentStreams
    net: StackedMLP
    impl: PPOImpl
    tracker: EpisodeTracker
    buf: RolloutBuffers
    norm: Normalizer | None
    obs_norm: Normalizer | None  # ``norm`` where it normalises observations
    evaluator: PeriodicEvaluator | None
    obs: Tensor  # (K, E, D), raw
    vl_all: Tensor  # (K, num_updates) value losses
    en_all: Tensor  # (K, num_updates) entropies
    norm_all: Tensor | None  # (K, num_updates, statistics) the normaliser's after each update


def _setup(agents: Sequence[AgentSpec], cfg: PPOConfig, device: torch.device,
           shaping: PopulationShaping | None, agent_group: int | None,
           implementation: str) -> _PPORun:
    """Build everything the training loop of :func:`_train` reads, up to the first
    observations (the initial reset, from the agents' ``init_reset`` streams)."""
    K, E, T = len(agents), cfg.num_envs, cfg.num_steps
    seeds = [a.seed for a in agents]
    spec = agents_spec(agents)
    D, A = spec.obs_dim, spec.num_actions
    use_fused = use_fused_for(spec, implementation != "torch")
    if shaping is None:
        shaping = PopulationShaping([a.shaping for a in agents], device=device, env=spec)
    env = spec.make_env([a.env for a in agents for _ in range(E)], device=device)
    streams = AgentStreams(seeds, device=device)
    net = build_ppo_net(seeds, cfg, device=device, obs_dim=D, n_actions=A)
    impl = make_ppo_impl(net, cfg, use_fused=use_fused, agent_group=agent_group,
                         agent_steps=implementation == "auto")
    tracker = EpisodeTracker(K, E, device=device)
    buf = RolloutBuffers(T + 1, K, E, logits=True, device=device,  # + the bootstrap obs
                         obs_dim=D, n_actions=A)
    if spec.env_rewards:  # the env's own rewards (the gymnasium adapter; torch path only)
        buf.rewards = torch.empty(T + 1, K * E, device=device)
    # VecNormalize (normalize_obs / normalize_reward; None: neither): obs stays raw here, the
    # networks read norm.normalize_obs of it
    norm = normalizer_of(cfg, K, E, D, device=device)
    obs_norm = norm if norm is not None and norm.norm_obs else None
    if obs_norm is not None:
        buf.raw_xs = torch.empty(T, K, E, D, device=device)
    greedy = impl.greedy_rollout
    if obs_norm is not None:  # evaluation reads the training statistics of its moment
        greedy = functools.partial(greedy, obs_transform=obs_norm.normalize_obs)
    evaluator = (PeriodicEvaluator(seeds, [a.env for a in agents], cfg.eval, greedy,
                                   device=device) if cfg.eval is not None else None)
    noise0 = streams.uniform("init_reset", 0, (E, spec.noise_dim), dtype=torch.float64)
    obs = env.reset_states(noise0.reshape(K * E, spec.noise_dim)).view(K, E, D)
    if obs_norm is not None:
        obs_norm.observe(obs)                                       # VecNormalize.reset
    # preallocated (small long-lived allocations between big temporaries fragment the heap)
    vl_all = torch.zeros(K, cfg.num_updates, device=device)
    en_all = torch.zeros(K, cfg.num_updates, device=device)
    norm_all = (None if norm is None else
                torch.zeros(K, cfg.num_updates, norm.snapshot().shape[1], dtype=torch.float64,
                            device=device))
    return _PPORun(seeds, spec, shaping, env, streams, net, impl, tracker, buf, norm, obs_norm,
                   evaluator, obs, vl_all, en_all, norm_all)


def _train(agents: Sequence[AgentSpec], cfg: PPOConfig, device: torch.device,
           progress: Callable[[int, int], None] | None,
           shaping: PopulationShaping | None, agent_group: int | None,
           keep_params: bool, implementation: str) -> list[TrainingResult]:
    """The PPO training of :func:`train_ppo`: setup, the loop of rollouts and updates, results."""
    K, E, T, N = len(agents), cfg.num_envs, cfg.num_steps, cfg.batch_size
    run = _setup(agents, cfg, device, shaping, agent_group, implementation)
    spec, env, streams, impl, buf = run.spec, run.env, run.streams, run.impl, run.buf
    shaping, tracker, norm, obs_norm = run.shaping, run.tracker, run.norm, run.obs_norm
    evaluator, vl_all, en_all, norm_all = run.evaluator, run.vl_all, run.en_all, run.norm_all
    D, A, obs = spec.obs_dim, spec.num_actions, run.obs
    n_mb = cfg.update_epochs * cfg.num_minibatches

    for update in range(1, cfg.num_updates + 1):
        logit_u, noise = _rollout_randomness(streams, update, T, K * E, spec.noise_dim)
        obs = impl.rollout(env, obs, logit_u=logit_u, noise=noise, out=buf, norm=obs_norm)
        # bootstrap observations (normalised with the statistics they were produced with)
        buf.xs[T] = obs if obs_norm is None else obs_norm.normalize_obs(obs)
        v_all = impl.values(buf.xs.permute(1, 0, 2, 3).reshape(K, (T + 1) * E, D))
        v_all = v_all.view(K, T + 1, E).permute(1, 0, 2)            # (T + 1, K, E)
        values, next_value = v_all[:T], v_all[T]
        obs_b, act_b = buf.xs[:T], buf.actions[:T].to(torch.float32)  # (T, K, E, D), (T, K, E)
        if buf.rewards is not None:
            rew_b = buf.rewards[:T].view(T, K, E)
        else:  # the unshaped reward is a function of termination (spec.reward; CartPole: 1)
            rew_b = spec.reward(buf.terminated[:T]).view(T, K, E)
        done_b = (buf.terminated[:T] | buf.truncated[:T]).view(T, K, E)
        tracker.add((update - 1) * N, rew_b, done_b, buf.lengths[:T].view(T, K, E))
        if shaping.active:  # the shaping reads raw observations, normalised or not
            raw_b = obs_b if buf.raw_xs is None else buf.raw_xs
            rew_b = rew_b + shaping.term(raw_b if shaping.has_potential else None,
                                         buf.final_obs[:T].view(T, K, E, D),
                                         buf.terminated[:T].view(T, K, E), agent_dim=1,
                                         gamma=cfg.gamma)
        if norm is not None and norm.norm_reward:  # the total (env + shaping) reward
            rew_b = norm.scale_rewards(rew_b, done_b)
        if A == 2:
            d = buf.logits[:T, ..., 1] - buf.logits[:T, ..., 0]
            logp = -F.softplus(d) + act_b * d
        else:
            logp = torch.log_softmax(buf.logits[:T], -1).gather(
                -1, buf.actions[:T].unsqueeze(-1)).squeeze(-1)
        adv = _gae(rew_b, values, next_value, done_b, cfg.gamma, cfg.gae_lambda)
        data = torch.cat((obs_b, act_b.unsqueeze(-1), logp.unsqueeze(-1), adv.unsqueeze(-1),
                          (adv + values).unsqueeze(-1), values.unsqueeze(-1)), -1)  # (T, K, E, D+5)
        data = data.permute(1, 0, 2, 3).reshape(K, N, D + UPDATE_COLS - OBS_DIM)
        perm = streams.permutations("minibatch", update, (cfg.update_epochs, N)).view(
            K, cfg.update_epochs * N)
        vl_all[:, update - 1], en_all[:, update - 1] = impl.update(
            data, perm, lr=_learning_rate(cfg, update), first_step=(update - 1) * n_mb + 1)
        if norm_all is not None:
            norm_all[:, update - 1] = norm.snapshot()
        if evaluator is not None:
            evaluator.after_update(update * N)
        if progress is not None:
            progress(update * N, cfg.num_updates * N)

    return _results(run, cfg, keep_params)


def _results(run: _PPORun, cfg: PPOConfig, keep_params: bool) -> list[TrainingResult]:
    """The per-agent results of a finished training: episodes, per-update metrics (with the
    normaliser's statistics), final weights where kept, shaping statistics and evaluations."""
    N, net, norm = cfg.batch_size, run.net, run.norm

    def params_of(k: int) -> dict[str, np.ndarray]:
        return {**net.net_arrays(2 * k, "actor"), **net.net_arrays(2 * k + 1, "critic", out_cols=1)}

    metrics = {"value_loss": run.vl_all.cpu().numpy().astype(np.float64),
               "entropy": run.en_all.cpu().numpy().astype(np.float64)}
    if norm is not None:  # the statistics after each update; the last are the final ones
        stats = run.norm_all.cpu().numpy()
        metrics.update({name: stats[..., j]
                        for j, name in enumerate(norm.metric_names(run.spec.variables))})
    return collect_results(run.seeds, run.tracker, total_steps=cfg.num_updates * N, spec=run.spec,
                           steps=np.arange(1, cfg.num_updates + 1, dtype=np.int64) * N,
                           metrics=metrics,
                           params_of=params_of if keep_params else None,
                           shaping_stats=run.shaping.stats(),
                           eval_curves=None if run.evaluator is None else run.evaluator.curves(),
                           normalization=None if norm is None else norm.state)


def _learning_rate(cfg: PPOConfig, update: int) -> float:
    """The learning rate of update ``update`` (1-based): annealed linearly to 0 over the
    schedule's horizon, so a run stopped early anneals like the longer one. With
    ``lr_schedule = "arena"``, ARENA's ``PPOScheduler`` arithmetic (``lr + frac * (0 - lr)``,
    ``frac`` = scheduler steps so far / ``cfg.lr_horizon``, one step per update)."""
    if not cfg.anneal_lr:
        return cfg.learning_rate
    if cfg.lr_schedule == "arena":
        frac = (update - 1) / cfg.lr_horizon
        return cfg.learning_rate + frac * (0.0 - cfg.learning_rate)
    return (1.0 - (update - 1.0) / cfg.schedule_updates) * cfg.learning_rate


def _rollout_randomness(streams: AgentStreams, update: int, steps: int, envs: int,
                        noise_dim: int = OBS_DIM) -> tuple[Tensor, Tensor]:
    """All of a rollout's randomness at once: logits of the action uniforms (T, K, E) and the
    autoreset noise (T, K*E, noise_dim), from one draw of (T, K, E, 1 + noise_dim) bits
    (envs = K*E; CartPole: noise_dim 4)."""
    per_agent = envs // streams.num_agents
    bits = streams.bits("rollout", update, (steps, per_agent, 1 + noise_dim)).permute(1, 0, 2, 3)
    u = (bits[..., 0] >> 8).to(torch.float32) * (1.0 / 16777216.0)
    noise = (bits[..., 1:].to(torch.float64) * (1.0 / 4294967296.0)).reshape(steps, envs,
                                                                              noise_dim)
    return torch.log(u) - torch.log1p(-u), noise


def _gae(rewards: Tensor, values: Tensor, next_value: Tensor, done: Tensor, gamma: float,
         lam: float) -> Tensor:
    """Generalised advantage estimates (T, K, E) of rewards, values (T, K, E), the bootstrap
    value (K, E) and done flags (T, K, E) (CleanRL's recursion, backwards in time)."""
    T = rewards.shape[0]
    nonterminal = 1.0 - done.to(torch.float32)
    next_values = torch.cat((values[1:], next_value.unsqueeze(0)), 0)
    delta = rewards + gamma * next_values * nonterminal - values
    coef = (gamma * lam) * nonterminal
    adv = torch.empty_like(delta)
    adv[T - 1] = delta[T - 1]
    for t in range(T - 2, -1, -1):
        torch.addcmul(delta[t], coef[t], adv[t + 1], out=adv[t])
    return adv
