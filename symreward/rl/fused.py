"""Population training on the fused C kernels (:mod:`symreward.native`).

A :class:`FusedMLPTrainer` owns a two-hidden-layer :class:`StackedMLP`, its Adam moments and
copies of the hidden-to-hidden weights W2 in the layouts the matmuls want. It runs

* rollouts: :meth:`FusedMLPTrainer.rollout` steps every agent's envs for a whole rollout (PPO)
  or chunk (DQN) in one C call: policy forward, action, env step (CartPole, MountainCar or
  Acrobot);
* training steps, on one of two paths:

  - AMX (``self.amx``: bf16, the standard sizes (``abi.is_standard``: 2, 4 or 6 inputs, 64-64
    hidden, 2 or 3 outputs), minibatches of a multiple of 32 rows
    and a CPU with AMX tiles): one C call runs the step, or a whole PPO update, agent by agent
    (forward, loss, backward, clipping, Adam), with the three hidden matmuls on AMX tiles, so an
    agent's activations, weights and Adam state stay in cache;
  - otherwise, per group of agents: hidden1_fwd (C) -> z2 = h1 @ W2 (torch bmm) -> head, loss
    and output-layer backward (C) -> gW2 = h1^T dz2, dh1 = dz2 W2^T (torch bmm) -> hidden1_bwd
    (C) -> clip + Adam (C); torch runs only the big matmuls (bf16 where asked).

In bf16 the hidden matmuls' operands are rounded to bf16 and accumulated in fp32 (torch's bmm
also rounds its result to bf16; the AMX path keeps it fp32); master weights, Adam state,
activations and every other operation stay fp32.

Agent k's step reads only agent k's rows and parameters, so results do not depend on which
agents share a group or call (tests/test_rl_fused.py and tests/test_rl_equivalence.py check
this, and the agreement with the torch implementation).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch
from torch import Tensor

from symreward.envs.protocol import NativeBatchedEnv
from symreward.provenance import cpu_has_bf16_matmul
from symreward.rl.config import PRECISIONS
from symreward.native import ACT, Kernels, MLPBuffers, abi, kernels
from symreward.rl.network import StackedMLP

if TYPE_CHECKING:
    from symreward.envs.spec import EnvSpec

__all__ = ["FusedMLPTrainer", "RolloutBuffers", "make_fused_trainer", "resolve_precision",
           "check_implementation", "IMPLEMENTATIONS", "describe_implementation", "fused_refusal",
           "NATIVE_ENV_CLASSES"]

IMPLEMENTATIONS = ("auto", "bmm", "torch")
Precision = Literal["bf16", "fp32"]


def check_implementation(implementation: str) -> bool:
    """Validate a trainer's ``implementation`` argument; True if the fused kernels may be used.
    ``"auto"``: the fused kernels, agent by agent where ``FusedMLPTrainer.agent_steps`` allows;
    ``"bmm"``: the fused kernels with torch's bmm for the hidden matmuls always (the path the
    agent-by-agent steps replace, kept to compare); ``"torch"``: the reference."""
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(f"implementation must be one of {', '.join(IMPLEMENTATIONS)}, "
                         f"got {implementation!r}")
    return implementation != "torch"


def resolve_precision(precision: str) -> Precision:
    """``"auto"`` -> ``"bf16"`` where the CPU has bf16 matrix instructions, else ``"fp32"``."""
    if precision == "auto":
        return "bf16" if cpu_has_bf16_matmul() else "fp32"
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return precision  # type: ignore[return-value]


class RolloutBuffers:
    """Per-step outputs of a rollout of ``steps`` steps of K agents x E envs (all contiguous),
    D = ``obs_dim`` (CartPole 4), A = ``n_actions`` (CartPole 2):
    xs (steps, K, E, D) observations acted on, logits (steps, K, E, A) actor outputs (PPO only),
    actions (steps, K, E) bool with two actions, else int64 action indices, final_obs
    (steps, K*E, D) observation after the step (before any reset), terminated, truncated
    (steps, K*E) bool, lengths (steps, K*E) int64 length of the episode that ended (0 where none
    did)."""

    def __init__(self, steps: int, agents: int, envs: int, *, logits: bool,
                 device: str | torch.device = "cpu", obs_dim: int = 4, n_actions: int = 2
                 ) -> None:
        B = agents * envs
        kw = {"device": device}
        self.xs = torch.empty(steps, agents, envs, obs_dim, **kw)
        self.logits = torch.empty(steps, agents, envs, n_actions, **kw) if logits else None
        self.actions = torch.empty(steps, agents, envs,
                                   dtype=torch.bool if n_actions == 2 else torch.int64, **kw)
        self.final_obs = torch.empty(steps, B, obs_dim, **kw)
        self.terminated = torch.empty(steps, B, dtype=torch.bool, **kw)
        self.truncated = torch.empty(steps, B, dtype=torch.bool, **kw)
        self.lengths = torch.empty(steps, B, dtype=torch.int64, **kw)
        self.scratch = torch.empty(B, n_actions, **kw)
        # (steps, B) float32 env rewards: a trainer whose env's reward is its own (torch path,
        # EnvSpec.env_rewards) allocates it and the torch rollouts fill it
        self.rewards: torch.Tensor | None = None
        # (steps, K, E, D) the raw observations acted on, where xs holds normalised ones
        # (PPO's normalize_obs: the trainer allocates it, the rollouts fill it)
        self.raw_xs: torch.Tensor | None = None


def native_env_kind(env: object) -> int | None:
    """The rollout kernel's env kind (``abi.ENV_*``) of a batched env, its class's
    ``NATIVE_KIND`` (:class:`symreward.envs.classic.BatchedClassicEnv`), or None where the
    fused rollout cannot step it."""
    return getattr(type(env), "NATIVE_KIND", None)


def _rollout_env(env: object) -> tuple[int, Tensor, Tensor, Tensor, Kernels.EnvConsts]:
    """(env kind, state, elapsed, per-env constants, consts) of ``env`` for the rollout kernel,
    which advances state and elapsed in place; the env supplies all of them
    (``NATIVE_KIND``, ``native_rollout_views``, ``native_consts``)."""
    kind = native_env_kind(env)
    if kind is None:
        raise ValueError(f"the fused rollout cannot step {type(env).__name__}")
    state, elapsed, params = env.native_rollout_views()
    return kind, state, elapsed, params, env.native_consts()


class _Workspace:
    """Per-group scratch buffers, reused across steps: nets n, rows M."""

    def __init__(self, n: int, m: int, sizes: tuple[int, ...], mm_dtype: torch.dtype) -> None:
        _, h1, h2, o = sizes
        self.h1 = torch.empty(n, m, h1)
        self.h1b = torch.empty(n, m, h1, dtype=torch.bfloat16) if mm_dtype == torch.bfloat16 else None
        self.z2 = torch.empty(n, m, h2, dtype=mm_dtype)
        self.h2 = torch.empty(n, m, h2)
        self.out = torch.empty(n, m, o)
        self.dz2 = torch.empty(n, m, h2, dtype=mm_dtype)
        self.gW2 = torch.empty(n, h1, h2, dtype=mm_dtype)
        self.dh1 = torch.empty(n, m, h1, dtype=mm_dtype)
        self.ppo_stats = torch.empty(n, 3)
        self.dqn_stats = torch.empty(n, 2)
        self.norms = torch.empty(n)


class FusedMLPTrainer:
    """Forward passes and Adam training steps of a population's StackedMLP on the C kernels.

    Args:
        net: the population's networks; agent k owns nets ``k * nets_per_agent ...``.
        nets_per_agent: 2 for PPO (actor, critic), 1 for DQN.
        kernels: from :func:`symreward.native.kernels`.
        precision: "bf16" or "fp32" for the hidden-to-hidden matmuls.
        betas, eps: Adam's.
        weight_decay: AdamW's decoupled weight decay (0: Adam).
        batch_rows: rows of the training steps' minibatches. With the standard sizes
            (``abi.is_standard``), each step runs agent by agent in one C call
            (``self.agent_steps``): ``"amx"`` on AMX tiles (bf16, a multiple of 32 rows, a CPU
            with AMX), ``"f32"`` by the fp32 FMA microkernels (fp32, a multiple of 4 rows, a
            build with AVX2 and FMA); otherwise (None) torch's bmm does the hidden matmuls
            between the C kernels.
    """

    def __init__(self, net: StackedMLP, *, nets_per_agent: int, kernels: Kernels,
                 precision: Precision, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8, batch_rows: int | None = None,
                 weight_decay: float = 0.0) -> None:
        if len(net.sizes) != 4:
            raise ValueError("FusedMLPTrainer needs exactly two hidden layers")
        if net.flat.device.type != "cpu":
            raise ValueError("the fused kernels run on the CPU only")
        self.net, self.k, self.npa = net, kernels, nets_per_agent
        self.act = ACT[net.activation]
        self.precision = precision
        self.mm_dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        self.betas, self.eps, self.weight_decay = betas, eps, float(weight_decay)
        self.m_flat = torch.zeros_like(net.flat)
        self.v_flat = torch.zeros_like(net.flat)
        sizes = net.sizes
        self.P = MLPBuffers(sizes, net.params)
        self.G = MLPBuffers(sizes, net.grads)
        self.M1 = MLPBuffers(sizes, net._views(self.m_flat))
        self.M2 = MLPBuffers(sizes, net._views(self.v_flat))
        n, h1, h2 = net.n, sizes[1], sizes[2]
        standard = abi.is_standard(tuple(sizes)) and batch_rows is not None
        self.agent_steps: str | None = None
        if standard and precision == "bf16" and kernels.has_amx and batch_rows % 32 == 0:
            self.agent_steps = "amx"
        elif standard and precision == "fp32" and kernels.has_f32_fma and batch_rows % 4 == 0:
            self.agent_steps = "f32"
        self.amx = self.agent_steps == "amx"
        self.W2v = self.W2tv = None
        if self.amx:
            self.W2 = torch.empty(n, h1, h2, dtype=torch.bfloat16)     # for rollouts, forward()
            self.W2t = None
            self.W2v = torch.empty(n, h1 * h2, dtype=torch.bfloat16)   # AMX operand of h1 @ W2
            self.W2tv = torch.empty(n, h1 * h2, dtype=torch.bfloat16)  # ... of dz2 @ W2^T
            self._amx_ws = kernels.amx_workspace(int(batch_rows))
        elif self.mm_dtype == torch.bfloat16:
            self.W2 = torch.empty(n, h1, h2, dtype=torch.bfloat16)     # W2 in bf16
            self.W2t = torch.empty(n, h2, h1, dtype=torch.bfloat16)    # W2^T in bf16
        else:
            self.W2 = net.params[2]                                      # the fp32 weights
            self.W2t = torch.empty(n, h2, h1)                            # W2^T in fp32
            if self.agent_steps == "f32":
                self._amx_ws = kernels.amx_workspace(int(batch_rows))    # (the same layout)
        self.refresh_shadows()
        self._ws: dict[tuple[int, int], _Workspace] = {}
        self._amx_out: dict[tuple[int, int], tuple[Tensor, Tensor]] = {}

    def refresh_shadows(self) -> None:
        """Recompute the W2 copies from the fp32 weights (after writing ``net.flat`` directly)."""
        bf = self.mm_dtype == torch.bfloat16
        self.k.refresh_shadows(self.P, net0=0, nets=self.net.n, W2b=self.W2 if bf else None,
                               W2tb=self.W2t if bf else None, W2t=None if bf else self.W2t,
                               W2v=self.W2v, W2tv=self.W2tv)

    def _adam(self, lr: float, max_norm: float | None, step: int) -> Kernels.Adam:
        return Kernels.Adam(max_norm=-1.0 if max_norm is None else float(max_norm), lr=float(lr),
                            beta1=self.betas[0], beta2=self.betas[1], eps=self.eps,
                            decay=1.0 - float(lr) * self.weight_decay, step=int(step))

    def workspace(self, nets: int, rows: int) -> _Workspace:
        """Scratch buffers for ``nets`` networks x ``rows`` rows (allocated once per shape)."""
        key = (nets, rows)
        if key not in self._ws:
            self._ws[key] = _Workspace(nets, rows, self.net.sizes, self.mm_dtype)
        return self._ws[key]

    # ------------------------------------------------------------------------------------------
    def forward_small(self, x: Tensor, out: Tensor, *, net0: int = 0, net_step: int = 1,
                      nets_per_in: int | None = None) -> Tensor:
        """Rollout forward of every net: x (K, E, I) view -> out (n, E, O) (fp32 in C, the hidden
        matmul rounded as the training path rounds it)."""
        npi = self.npa if nets_per_in is None else nets_per_in
        nets = out.shape[0]
        self.k.mlp_fwd(self.P, nets=nets, net0=net0, net_step=net_step, nets_per_in=npi, x=x,
                       act=self.act, W2b=self.W2 if self.mm_dtype == torch.bfloat16 else None,
                       out=out, round_z2=not self.amx)
        return out

    def forward(self, x: Tensor, *, net0: int, nets: int, net_step: int = 1,
                nets_per_in: int | None = None) -> Tensor:
        """Training-path forward of nets ``net0 + j * net_step`` (j < nets) on x
        (nets / nets_per_in, M, I): returns out (nets, M, O), a workspace buffer that the next
        call with the same shape overwrites."""
        npi = self.npa if nets_per_in is None else nets_per_in
        return self._bmm_forward(x, net0=net0, nets=nets, net_step=net_step, nets_per_in=npi,
                                 keep=False).out

    def _bmm_forward(self, x: Tensor, *, net0: int, nets: int, net_step: int, nets_per_in: int,
                     keep: bool) -> _Workspace:
        """hidden1_fwd (C), z2 = h1 @ W2 (torch bmm), head_fwd (C) into a workspace; ``keep``
        stores h2 for a backward pass."""
        ws = self.workspace(nets, x.shape[1])
        self.k.hidden1_fwd(self.P, nets=nets, net0=net0, net_step=net_step,
                           nets_per_in=nets_per_in, x=x, act=self.act, h1=ws.h1, h1b=ws.h1b)
        lhs = ws.h1b if ws.h1b is not None else ws.h1
        torch.bmm(lhs, self.W2[net0::net_step][:nets], out=ws.z2)
        self.k.head_fwd(self.P, nets=nets, net0=net0, net_step=net_step, z2=ws.z2, act=self.act,
                        h2=ws.h2 if keep else None, out=ws.out)
        return ws

    def _backward_and_step(self, ws: _Workspace, x: Tensor, *, a0: int, agents: int, lr: float,
                           max_norm: float | None, step: int) -> None:
        nets, net0 = agents * self.npa, a0 * self.npa
        lhs = ws.h1b if ws.h1b is not None else ws.h1
        torch.bmm(lhs.transpose(1, 2), ws.dz2, out=ws.gW2)
        torch.bmm(ws.dz2, self.W2t[net0:net0 + nets], out=ws.dh1)
        self.k.hidden1_bwd(self.P, self.G, nets=nets, net0=net0, nets_per_in=self.npa, x=x,
                           h1=ws.h1, dh1=ws.dh1, act=self.act)
        hyper = self._adam(lr, max_norm, step)
        bf = self.mm_dtype == torch.bfloat16
        self.k.clip_adam(self.P, self.G, self.M1, self.M2, a0=a0, agents=agents,
                         nets_per_agent=self.npa, gW2=ws.gW2, hyper=hyper,
                         W2b=self.W2 if bf else None, W2tb=self.W2t if bf else None,
                         W2t=None if bf else self.W2t, norms=ws.norms[:agents])

    # ------------------------------------------------------------------------------------------
    def ppo_step(self, mb: Tensor, *, a0: int, coef: object, lr: float, max_norm: float,
                 step: int) -> Tensor:
        """One PPO minibatch step of agents ``a0..a0+G-1``; mb (G, M, 9) view (see
        :func:`symreward.rl.ppo_impl.ppo_minibatch_grads`). Returns stats (G, 3): loss, value loss,
        entropy (a workspace view: copy before the next call)."""
        agents = mb.shape[0]
        if self.amx:
            stats, norms = self._amx_outputs(agents, 3)
            self.k.ppo_agents_step_amx(self.P, self.G, self.M1, self.M2, a0=a0, mb=mb, coef=coef,
                                       hyper=self._adam(lr, max_norm, step), W2b=self.W2,
                                       W2v=self.W2v, W2tv=self.W2tv, ws=self._amx_ws,
                                       stats=stats, norms=norms)
            return stats
        if self.agent_steps == "f32":
            stats, norms = self._amx_outputs(agents, 3)
            self.k.ppo_agents_step_f32(self.P, self.G, self.M1, self.M2, a0=a0, mb=mb, coef=coef,
                                       hyper=self._adam(lr, max_norm, step), W2t=self.W2t,
                                       ws=self._amx_ws, stats=stats, norms=norms)
            return stats
        x = mb[..., :self.net.sizes[0]]
        ws = self._bmm_forward(x, net0=2 * a0, nets=2 * agents, net_step=1, nets_per_in=2,
                               keep=True)
        stats = ws.ppo_stats[:agents]
        self.k.ppo_loss_bwd(self.P, self.G, a0=a0, mb=mb, h2=ws.h2, out=ws.out, coef=coef,
                            act=self.act, dz2=ws.dz2, stats=stats)
        self._backward_and_step(ws, x, a0=a0, agents=agents, lr=lr, max_norm=max_norm, step=step)
        return stats

    def ppo_update(self, data: Tensor, *, a0: int, minibatches: int, coef: object, lr: float,
                   max_norm: float, first_step: int) -> Tensor:
        """A whole PPO update phase of agents ``a0..a0+K-1`` agent by agent (requires
        ``self.agent_steps``): data (K, minibatches * M, 9) with minibatch i in rows
        [i M, (i + 1) M), Adam steps first_step + i. Agent by agent, so each agent's parameters
        stay in cache. Returns stats (K, minibatches, 3): loss, value loss, entropy."""
        if self.agent_steps is None:
            raise RuntimeError("ppo_update needs an agent-by-agent path (see "
                               "FusedMLPTrainer.agent_steps)")
        K = data.shape[0]
        stats = torch.empty(K, minibatches, 3)
        norms = torch.empty(K, minibatches)
        hyper = self._adam(lr, max_norm, first_step)
        if self.amx:
            self.k.ppo_update_amx(self.P, self.G, self.M1, self.M2, a0=a0,
                                  data=data.contiguous(), minibatches=minibatches, coef=coef,
                                  hyper=hyper, W2b=self.W2, W2v=self.W2v, W2tv=self.W2tv,
                                  ws=self._amx_ws, stats=stats, norms=norms)
        else:
            self.k.ppo_update_f32(self.P, self.G, self.M1, self.M2, a0=a0,
                                  data=data.contiguous(), minibatches=minibatches, coef=coef,
                                  hyper=hyper, W2t=self.W2t, ws=self._amx_ws, stats=stats,
                                  norms=norms)
        return stats

    def rollout(self, env: NativeBatchedEnv, obs: Tensor, *, steps: int, u: Tensor,
                noise: Tensor, out: RolloutBuffers, start: int = 0, rand_a: Tensor | None = None,
                eps: Tensor | None = None, rewards: Tensor | None = None,
                greedy: bool = False) -> Tensor:
        """``steps`` steps of every agent's E envs in one C call, written into ``out`` rows
        ``start..start+steps-1``. env: a BatchedCartPole, BatchedMountainCar or BatchedAcrobot
        (:func:`native_env_kind`) whose observation width is the net's inputs I. PPO (2 nets per
        agent), u (steps, K, E) logits of uniforms: with two actions, action 1 iff u < logit1 -
        logit0; with O > 2, the inverse CDF of softmax(logits) at sigmoid(u), as
        TorchPPO.rollout samples (up to an ulp of exp). DQN: epsilon-greedy with u (steps, K, E) uniforms, rand_a (steps, K, E)
        random actions (bool; with O > 2 integer indices), eps (steps,). noise (steps, K*E, N)
        the env's reset noise. obs (K, E, I): the current observations; returns the next ones.
        rewards: (steps, K*E) float32 buffer for the env's rewards (None: not kept). greedy
        (PPO): act by argmax of the logits (ties: the lowest), u unused. Acrobot: the
        C step rounds a reset observation's cos/sin through float64, within one float32 ulp of
        the env's own step (see BatchedAcrobot._fix_reset_observations)."""
        K, E = obs.shape[0], obs.shape[1]
        env_kind, state, elapsed, params, consts = _rollout_env(env)
        cur = obs.contiguous().clone()
        sl = slice(start, start + steps)
        actions = out.actions[sl]
        if actions.dtype not in (torch.bool, torch.uint8):  # the kernel writes uint8 indices
            actions = torch.empty(actions.shape, dtype=torch.uint8)
        if rand_a is not None and rand_a.dtype not in (torch.bool, torch.uint8):
            rand_a = rand_a.to(torch.uint8)
        kind = (2 if greedy else 0) if self.npa == 2 else 1
        self.k.rollout(self.P, kind=kind, agents=K, envs=E, steps=steps,
                       act=self.act, W2b=self.W2 if self.mm_dtype == torch.bfloat16 else None,
                       round_z2=not self.amx, obs=cur, state=state, elapsed=elapsed,
                       params=params, consts=consts, u=u.contiguous(),
                       rand_a=None if rand_a is None else rand_a.contiguous(),
                       eps=None if eps is None else eps.contiguous(), noise=noise.contiguous(),
                       xs=out.xs[sl], logits=None if out.logits is None else out.logits[sl],
                       actions=actions, final_obs=out.final_obs[sl],
                       terminated=out.terminated[sl], truncated=out.truncated[sl],
                       lengths=out.lengths[sl], scratch=out.scratch, env_kind=env_kind,
                       rewards=None if rewards is None else rewards[sl])
        if actions.data_ptr() != out.actions[sl].data_ptr():
            out.actions[sl] = actions
        return cur

    def greedy_rollout(self, env: NativeBatchedEnv, noise: Tensor, *, chunk: int = 50,
                       obs_transform: Callable[[Tensor], Tensor] | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """One greedy episode in each of ``env``'s K x n envs (env j belongs to agent j // n),
        started from ``noise`` (K, n, N) (N: the env's reset-noise width, 4 for CartPole): the
        rollout kernel with the action noise switched off (PPO: argmax of the actor's logits,
        with two actions as u = 0, so action 1 iff logit1 > logit0; DQN: eps = 0, so argmax Q;
        ties -> the lowest action). Runs ``chunk`` steps per call until every env has ended its
        first episode; what the autoreset starts afterwards is ignored. Returns the unshaped
        lengths (K, n) int64 and returns (K, n) float64 (an env whose reward is 1 per step,
        ``UNIT_REWARD``, CartPole: the length; otherwise the sum of the env's rewards). Reads the weights only: training
        state is untouched. ``obs_transform``: what the policy reads of the raw observations
        (K, n, D) (PPO's normalize_obs); then one step per call, transformed in between."""
        if obs_transform is not None:
            chunk = 1
        K, n, N = noise.shape[0], noise.shape[1], noise.shape[2]
        B, D, O = K * n, self.net.sizes[0], self.net.sizes[-1]
        obs = env.reset_states(noise.reshape(B, N)).view(K, n, D)
        buf = RolloutBuffers(chunk, K, n, logits=self.npa == 2, obs_dim=D, n_actions=O)
        u = torch.zeros(chunk, K, n)
        reset = torch.zeros(chunk, B, N, dtype=torch.float64)
        rand_dtype = torch.bool if O == 2 else torch.uint8
        dqn = {} if self.npa == 2 else {"rand_a": torch.zeros(chunk, K, n, dtype=rand_dtype),
                                        "eps": torch.zeros(chunk)}
        unit_reward = bool(getattr(type(env), "UNIT_REWARD", False))  # return = length
        rewards = None if unit_reward else torch.empty(chunk, B)
        lengths = torch.zeros(B, dtype=torch.int64)
        returns = torch.zeros(B, dtype=torch.float64)
        ended = torch.zeros(B, dtype=torch.bool)
        cols = torch.arange(B)
        steps_in = torch.arange(chunk).unsqueeze(1)
        while not bool(ended.all()):
            x = obs if obs_transform is None else obs_transform(obs)
            obs = self.rollout(env, x, steps=chunk, u=u, noise=reset, out=buf, rewards=rewards,
                               greedy=self.npa == 2 and O > 2, **dqn)
            done = buf.terminated | buf.truncated                       # (chunk, B)
            first = done.to(torch.uint8).argmax(0)                      # first end in the chunk
            if rewards is not None:  # rewards up to and including the first end in the chunk
                upto = torch.where(done.any(0), first, chunk - 1)
                keep = (steps_in <= upto) & ~ended
                returns += (rewards.to(torch.float64) * keep).sum(0)
            new = done.any(0) & ~ended
            lengths = torch.where(new, buf.lengths[first, cols], lengths)
            ended |= new
        out = lengths.view(K, n).numpy()
        if unit_reward:
            return out, out.astype(np.float64)
        return out, returns.view(K, n).numpy()

    def _amx_outputs(self, agents: int, width: int) -> tuple[Tensor, Tensor]:
        """stats (agents, width) and norms (agents,) buffers of the AMX steps, reused."""
        key = (agents, width)
        if key not in self._amx_out:
            self._amx_out[key] = (torch.empty(agents, width), torch.empty(agents))
        return self._amx_out[key]

    def dqn_step(self, batch: Tensor, *, target: FusedMLPTrainer, a0: int, gamma: float,
                 lr: float, max_norm: float | None, step: int, beta: float = 0.0) -> Tensor:
        """One DQN step of agents ``a0..a0+G-1``; batch (G, M, 11) replay rows, ``target`` the
        target networks' trainer (forward passes only); beta 0 for the squared TD error, > 0
        for smooth L1 at that beta. Returns stats (G, 2): TD loss, mean Q of the taken actions
        (a workspace view)."""
        agents = batch.shape[0]
        if self.amx and target.amx:
            stats, norms = self._amx_outputs(agents, 2)
            self.k.dqn_agents_step_amx(self.P, self.G, self.M1, self.M2, target.P, target.W2v,
                                       a0=a0, batch=batch, gamma=gamma, beta=beta,
                                       hyper=self._adam(lr, max_norm, step), W2b=self.W2,
                                       W2v=self.W2v, W2tv=self.W2tv, ws=self._amx_ws,
                                       stats=stats, norms=norms)
            return stats
        if self.agent_steps == "f32" and target.agent_steps == "f32":
            stats, norms = self._amx_outputs(agents, 2)
            self.k.dqn_agents_step_f32(self.P, self.G, self.M1, self.M2, target.P, a0=a0,
                                       batch=batch, gamma=gamma, beta=beta,
                                       hyper=self._adam(lr, max_norm, step), W2t=self.W2t,
                                       ws=self._amx_ws, stats=stats, norms=norms)
            return stats
        I = self.net.sizes[0]
        target_out = target.forward(batch[..., I:2 * I], net0=a0, nets=agents)
        x = batch[..., :I]
        ws = self._bmm_forward(x, net0=a0, nets=agents, net_step=1, nets_per_in=1, keep=True)
        stats = ws.dqn_stats[:agents]
        self.k.dqn_loss_bwd(self.P, self.G, a0=a0, batch=batch, gamma=gamma, beta=beta,
                            h2=ws.h2, out=ws.out, target_out=target_out, act=self.act,
                            dz2=ws.dz2, stats=stats)
        self._backward_and_step(ws, x, a0=a0, agents=agents, lr=lr, max_norm=max_norm, step=step)
        return stats


def make_fused_trainer(net: StackedMLP, *, nets_per_agent: int, precision: str, eps: float,
                       betas: tuple[float, float] = (0.9, 0.999),
                       batch_rows: int | None = None, weight_decay: float = 0.0,
                       agent_steps: bool = True) -> FusedMLPTrainer | None:
    """A :class:`FusedMLPTrainer` for ``net``, or None where the trainers must use their torch
    implementation: a device other than the CPU, a network without exactly two hidden layers, or
    no kernel library (``SYMREWARD_NATIVE=0``, no C compiler). ``precision`` may be "auto".
    ``agent_steps`` False: torch's bmm for the hidden matmuls even where an agent-by-agent path
    applies (``implementation="bmm"``)."""
    if net.flat.device.type != "cpu" or len(net.sizes) != 4:
        return None
    lib = kernels()
    if lib is None:
        return None
    return FusedMLPTrainer(net, nets_per_agent=nets_per_agent, kernels=lib,
                           precision=resolve_precision(precision), betas=betas, eps=eps,
                           batch_rows=batch_rows if agent_steps else None,
                           weight_decay=weight_decay)


#: The batched environments (``EnvSpec.env_class``) that the rollout kernel steps itself
#: (rollout.c: CartPole in env.c, MountainCar and Acrobot in classic.c).
NATIVE_ENV_CLASSES = frozenset({"symreward.envs.cartpole:BatchedCartPole",
                                "symreward.envs.mountaincar:BatchedMountainCar",
                                "symreward.envs.acrobot:BatchedAcrobot"})


def fused_refusal(env: str | EnvSpec | None) -> str | None:
    """Why the fused kernels cannot train environment ``env`` (a name or its spec), or None
    where they can (None: CartPole): they step only the environments written in C
    (:data:`NATIVE_ENV_CLASSES`: CartPole and its variants, MountainCar-v0, Acrobot-v1)."""
    if env is None:
        return None
    from symreward.envs.spec import env_spec

    spec = env_spec(env) if isinstance(env, str) else env
    if spec.env_class in NATIVE_ENV_CLASSES:
        return None
    return (f"the fused C kernels step CartPole, MountainCar-v0 and Acrobot-v1 only; "
            f"{spec.name} trains on the torch reference path")


def describe_implementation(device: str | torch.device, precision: str = "auto",
                            implementation: str = "auto", env: str | EnvSpec | None = None
                            ) -> dict[str, str]:
    """What the trainers run with these settings, for reports and provenance:
    ``{"kernels": "fused C" | "torch", "precision": "bf16" | "fp32", ["amx": "yes" | "no"],
    ["agent_steps": how a training step runs agent by agent, or why not], ["why": reason the
    kernels are not used]}``. ``agent_steps`` holds where the networks have the standard sizes
    (``abi.is_standard``: I -> 64 -> 64 -> O) and the minibatch rows fit the path (a multiple
    of 32 for AMX, of 4 for fp32); other networks train on torch's bmm. ``env``: the
    environment's name or spec (None: CartPole)."""
    from symreward.native import build_error

    refusal = fused_refusal(env) if implementation == "auto" else None
    if refusal is not None:
        return {"kernels": "torch", "precision": "fp32", "why": refusal}
    on_cpu = torch.device(device).type == "cpu"
    lib = kernels() if on_cpu and check_implementation(implementation) else None
    if lib is None:
        why = build_error() if on_cpu and implementation == "auto" else None
        return {"kernels": "torch", "precision": "fp32", **({"why": why} if why else {})}
    resolved = resolve_precision(precision)
    amx = resolved == "bf16" and lib.has_amx
    if implementation == "bmm":
        steps = "no (torch bmm for the hidden matmuls, implementation=bmm)"
    elif amx:
        steps = "AMX tiles"
    elif resolved == "fp32" and lib.has_f32_fma:
        steps = "fp32 FMA microkernels (AVX2)"
    else:
        steps = ("no (bf16 without AMX: torch bmm)" if resolved == "bf16"
                 else "no (no AVX2/FMA build: torch bmm)")
    return {"kernels": "fused C", "precision": resolved, "amx": "yes" if amx else "no",
            "agent_steps": steps}
