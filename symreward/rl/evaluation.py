"""Periodic greedy evaluation of a population's policies (rl-zoo's ``EvalCallback`` convention).

Every ``EvalConfig.every`` env steps, each of the K agents plays ``EvalConfig.episodes``
episodes with its current weights, acting greedily: the argmax of its outputs (the actor's
logits for PPO, Q for DQN; ties pick the lowest action, as argmax does). All K x episodes
episodes run at once in one batched env of the agents' environment
(:class:`symreward.envs.protocol.BatchedEnv`), separate from the training envs, each for exactly
one episode (at most the env's episode limit, 500 steps for CartPole), and are scored by the
unshaped reward.

The policy is the one the training rollouts run: with the fused kernels the rollout kernel
itself (:meth:`symreward.rl.fused.FusedMLPTrainer.greedy_rollout`, in the trainer's precision),
otherwise torch's forward pass (:func:`greedy_policy`), both on the live weights. Start states
come from the agent's own ``EVAL_STREAM``, keyed by its seed and the evaluation's index
(:func:`eval_reset_noise`); the training never draws from that stream and the evaluation touches
no training state, so training is bit-identical with evaluation on or off
(tests/test_convergence_eval.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from symreward.envs.protocol import BatchedEnv
from symreward.envs.params import CartPoleParams
from symreward.rl.config import EvalConfig
from symreward.rl.fused import FusedMLPTrainer
from symreward.rl.network import StackedMLP
from symreward.rl.results import EvalCurve
from symreward.rl.rng import STREAMS, AgentStreams, hash32

__all__ = ["EVAL_STREAM", "Policy", "Rollout", "eval_reset_noise", "greedy_policy",
           "greedy_rollout", "greedy_rollout_of", "PeriodicEvaluator"]

#: Stream id of the evaluation's start states; distinct from every training stream.
EVAL_STREAM = 5
if EVAL_STREAM in STREAMS.values():  # pragma: no cover - a guard for whoever adds a stream
    raise RuntimeError(f"EVAL_STREAM {EVAL_STREAM} is also a training stream in symreward.rl.rng")

#: A batched policy: observations (K, n, D) float32 -> (K, n) bool, True = action 1 (two
#: actions), or (K, n) int64 action indices (more).
Policy = Callable[[Tensor], Tensor]
#: One greedy episode per env: (env, start noise (K, n, noise_dim)) -> lengths (K, n), returns
#: (K, n). The rollouts here also take ``obs_transform=`` (keyword): a map of the raw
#: observations (K, n, D) to what the policy reads (PPO's normalize_obs, frozen statistics).
Rollout = Callable[[BatchedEnv, Tensor], tuple[np.ndarray, np.ndarray]]


def eval_reset_noise(seeds: Sequence[int], index: int, episodes: int, *,
                     device: str | torch.device = "cpu", noise_dim: int = 4) -> Tensor:
    """Uniform [0, 1) noise (K, episodes, noise_dim) float64 of evaluation ``index`` (0, 1,
    ...): the start states of the agents' evaluation episodes (noise_dim: uniforms one reset
    takes, 4 for CartPole). Row k depends only on (seeds[k], index)."""
    keys = torch.tensor([AgentStreams.agent_key(int(s), EVAL_STREAM) for s in seeds],
                        dtype=torch.int64, device=device)
    lanes = torch.arange(episodes * noise_dim, dtype=torch.int64, device=device)
    bits = hash32(keys.unsqueeze(1), int(index), lanes.unsqueeze(0))
    return (bits.to(torch.float64) * (1.0 / 4294967296.0)).view(len(seeds), episodes, noise_dim)


def greedy_policy(net: StackedMLP, *, first: int = 0, step: int = 1) -> Policy:
    """The greedy policy of nets ``first, first + step, ...`` of ``net`` (one per agent; PPO's
    actors are ``first=0, step=2``), reading the weights live, so it always acts with the
    current ones."""
    weights = [w[first::step] for w in net.weights]
    biases = [b[first::step] for b in net.biases]
    act = torch.tanh if net.activation == "tanh" else torch.relu

    def policy(x: Tensor) -> Tensor:
        h = x
        for i, (w, b) in enumerate(zip(weights, biases)):
            h = torch.baddbmm(b, h, w)
            if i < len(weights) - 1:
                h = act(h)
        if h.shape[-1] == 2:
            return h[..., 1] > h[..., 0]
        return h.argmax(-1)  # ties: the first maximal action

    return policy


def greedy_rollout(policy: Policy, env: BatchedEnv, noise: Tensor, *,
                   obs_transform: Callable[[Tensor], Tensor] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """One episode in each of ``env``'s K x n envs (env j belongs to agent j // n), started from
    ``noise`` (K, n, noise_dim). Returns unshaped lengths (K, n) int64 and returns (K, n)
    float64. ``obs_transform``: what the policy reads of the raw observations (K, n, D)."""
    K, n, q = noise.shape[0], noise.shape[1], noise.shape[2]
    obs = env.reset_states(noise.reshape(K * n, q))
    alive = torch.ones(K * n, dtype=torch.bool, device=env.device)
    lengths = torch.zeros(K * n, dtype=torch.int64, device=env.device)
    returns = torch.zeros(K * n, dtype=torch.float64, device=env.device)
    unused = torch.zeros(K * n, q, dtype=torch.float64, device=env.device)  # autoreset noise
    while bool(alive.any()):
        x = obs.view(K, n, -1)
        res = env.step(policy(x if obs_transform is None else obs_transform(x)).reshape(K * n),
                       reset_noise=unused)
        returns += torch.where(alive, res.reward.to(torch.float64), 0.0)
        ended = alive & (res.terminated | res.truncated)
        lengths = torch.where(ended, res.episode_length, lengths)
        alive &= ~ended
        obs = res.obs
    return lengths.view(K, n).cpu().numpy(), returns.view(K, n).cpu().numpy()


def greedy_rollout_of(net: StackedMLP, fused: FusedMLPTrainer | None, *, first: int = 0,
                      step: int = 1) -> Rollout:
    """The greedy :data:`Rollout` of a trainer's agents: the fused rollout kernel where the
    trainer runs on it, else :func:`greedy_rollout` of :func:`greedy_policy` (nets ``first``,
    ``first + step``, ... of ``net``)."""
    if fused is not None:
        return fused.greedy_rollout
    policy = greedy_policy(net, first=first, step=step)
    return lambda env, noise, **kw: greedy_rollout(policy, env, noise, **kw)


class PeriodicEvaluator:
    """The evaluations of one population training. The trainer calls :meth:`after_update` with
    the agents' env-step count after every update; an evaluation runs when that count has reached
    the next multiple of ``config.every``.

    Args:
        seeds: one per agent.
        env_params: one per agent (its training env's physics; one environment spec for all).
        config: how often, how many episodes.
        rollout: the agents' greedy rollout (see :func:`greedy_rollout_of`).
        device: of the evaluation envs.
    """

    def __init__(self, seeds: Sequence[int], env_params: Sequence[CartPoleParams],
                 config: EvalConfig, rollout: Rollout, *, device: str | torch.device = "cpu"
                 ) -> None:
        from symreward.envs.spec import spec_of_params

        self.seeds = [int(s) for s in seeds]
        self.config = config
        self.rollout = rollout
        self.device = torch.device(device)
        params = list(env_params)
        spec = spec_of_params(params[0])
        self.noise_dim = spec.noise_dim
        self.env = spec.make_env([p for p in params for _ in range(config.episodes)],
                                 device=self.device)
        self._next = config.every
        self._steps: list[int] = []
        self._lengths: list[np.ndarray] = []
        self._returns: list[np.ndarray] = []

    def after_update(self, step: int) -> None:
        """Evaluate if ``step`` (agent env steps so far) has reached the next evaluation point."""
        if step < self._next:
            return
        self.evaluate(step)
        self._next = (step // self.config.every + 1) * self.config.every

    def evaluate(self, step: int) -> None:
        """Run evaluation number ``len(points)`` now and record it at ``step``."""
        noise = eval_reset_noise(self.seeds, len(self._steps), self.config.episodes,
                                 device=self.device, noise_dim=self.noise_dim)
        lengths, returns = self.rollout(self.env, noise)
        self._steps.append(int(step))
        self._lengths.append(lengths)
        self._returns.append(returns)

    def curves(self) -> list[EvalCurve]:
        """One :class:`EvalCurve` per agent, in agent order."""
        n = self.config.episodes
        steps = np.asarray(self._steps, dtype=np.int64)
        lengths = (np.stack(self._lengths, 1) if self._lengths
                   else np.zeros((len(self.seeds), 0, n), dtype=np.int64))
        returns = (np.stack(self._returns, 1) if self._returns
                   else np.zeros((len(self.seeds), 0, n), dtype=np.float64))
        return [EvalCurve(steps=steps.copy(), lengths=lengths[k], returns=returns[k])
                for k in range(len(self.seeds))]
