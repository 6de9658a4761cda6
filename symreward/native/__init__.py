"""C kernels for population training (``kernels.c``: networks, losses, Adam, AMX; ``env.c``:
CartPole; ``classic.c``: MountainCar, Acrobot; ``rollout.c``: whole rollouts; ``rng.c``: random
numbers; see each for what it computes).

:func:`kernels` returns a :class:`Kernels` object whose methods take torch tensors and call the
compiled C functions on their memory (no copies), or None where the library cannot be built.
The methods check the dtype, device and contiguity of what they are given; shapes follow the
docstrings in ``kernels.c``. The C interface (``common.h``: structs, sizes, row layouts,
prototypes) is mirrored once, in :mod:`symreward.native.abi`.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Sequence

import torch
from torch import Tensor

from symreward.native import abi
from symreward.native.abi import AMX_ROWS, CP_PARAMS, OBS_DIM, dqn_row, ppo_row
from symreward.native.build import build_error, load

__all__ = ["kernels", "Kernels", "MLPBuffers", "build_error", "ACT"]

ACT = {"tanh": abi.ACT_TANH, "relu": abi.ACT_RELU}


class MLPBuffers:
    """The six segments (W1, b1, W2, b2, W3, b3) of one flat buffer of a two-hidden-layer
    StackedMLP, as the C struct the kernels take. ``buf`` must outlive this object."""

    def __init__(self, sizes: Sequence[int], segments: Sequence[Tensor]) -> None:
        if len(sizes) != 4 or len(segments) != 6:
            raise ValueError("the fused kernels need exactly two hidden layers")
        for s in segments:
            _check(s, torch.float32)
        self.sizes = tuple(int(v) for v in sizes)
        self.struct = abi.MLP(*self.sizes, *[s.data_ptr() for s in segments])
        self.ref = ctypes.byref(self.struct)
        self.address = ctypes.addressof(self.struct)


def _check(t: Tensor, dtype: torch.dtype) -> None:
    if t.device.type != "cpu" or t.dtype != dtype or not t.is_contiguous():
        raise ValueError(f"kernel argument must be a contiguous CPU {dtype} tensor, got "
                         f"{t.dtype} on {t.device} (contiguous={t.is_contiguous()})")


def _check_rows(t: Tensor, width: int, name: str) -> None:
    """``t`` must be a (K, M, width) float32 view whose rows are contiguous."""
    if (t.device.type != "cpu" or t.dtype != torch.float32 or t.dim() != 3
            or t.shape[2] != width or t.stride(2) != 1 or t.stride(1) != width):
        raise ValueError(f"{name} must be a (K, M, {width}) CPU float32 view with contiguous "
                         f"rows, got shape {tuple(t.shape)} and strides {t.stride()}")


def _p(t: Tensor | None) -> int | None:
    return None if t is None else t.data_ptr()


def _amx_ok(rc: int) -> None:
    if rc == -2:
        raise ValueError("the AMX steps take the standard sizes only (see abi.is_standard)")
    if rc != 0:
        raise RuntimeError("AMX tiles are not available in this process (arch_prctl refused)")


def _update_minibatches(data: Tensor, minibatches: int, width: int) -> tuple[int, int]:
    """(K, M) of a whole update phase's data (K, minibatches * M, width): float32, contiguous
    rows, split into ``minibatches`` minibatches of M rows each."""
    _check(data, torch.float32)
    _check_rows(data, width, "data")
    K, rows = data.shape[0], data.shape[1]
    if minibatches < 1 or rows % minibatches:
        raise ValueError(f"data must be (K, minibatches * M, {width}): {rows} rows do not "
                         f"split into {minibatches} minibatches")
    return K, rows // minibatches


def _f32_ok(rc: int) -> None:
    if rc == -2:
        raise ValueError("the fp32 steps take the standard sizes only (see abi.is_standard)")
    if rc == -4:
        raise RuntimeError("the fp32 agent-by-agent steps are not built here (no AVX2/FMA)")
    if rc != 0:
        raise ValueError("the fp32 steps need the trainer's fp32 W2^T and a multiple of 4 rows")


def _bf(t: Tensor) -> int:
    if t.dtype == torch.bfloat16:
        return 1
    if t.dtype == torch.float32:
        return 0
    raise ValueError(f"expected float32 or bfloat16, got {t.dtype}")


def _check_shadows(W2b: Tensor | None, **built_from_it: Tensor | None) -> None:
    """The bf16 copies of W2 other than W2b are built from W2b (see write_shadows in kernels.c)."""
    if W2b is None and any(t is not None for t in built_from_it.values()):
        raise ValueError(f"{', '.join(k for k, t in built_from_it.items() if t is not None)} "
                         "are built from W2b: pass W2b too")


class Kernels:
    """Typed wrappers around the C functions. Row-strided inputs (``x``, minibatches) are given
    as a tensor plus its block and row strides in elements, so views into a larger buffer work.

    The kernels' scratch memory (sized by the minibatch, so never on the C stack) is one buffer
    per thread, allocated here and grown to the largest call seen."""

    EnvConsts = abi.EnvConsts
    PPOCoef = abi.PPOCoef
    Adam = abi.Adam

    def __init__(self, lib: ctypes.CDLL) -> None:
        self.lib = lib
        abi.bind(lib)
        self.has_amx = bool(lib.amx_enable())
        self.has_f32_fma = bool(lib.f32_steps_fma())  # the fp32 steps' AVX2/FMA microkernel
        self._local = threading.local()

    def _scratch(self, net: MLPBuffers, rows: int) -> int:
        """Address of this thread's scratch buffer, at least as large as a kernel call on nets of
        ``net``'s sizes with ``rows`` rows per net needs (``kernel_scratch_floats``)."""
        local = self._local
        try:  # the common case, on every call: a size seen before with the buffer as it is
            return local.address[net.sizes, rows]
        except (AttributeError, KeyError):
            pass
        need = int(self.lib.kernel_scratch_floats(net.ref, rows))
        buf = getattr(local, "scratch", None)
        if buf is None or buf.numel() < need:
            local.scratch = buf = torch.empty(need)
            local.address = {}  # the old buffer is gone
        local.address[net.sizes, rows] = buf.data_ptr()
        return buf.data_ptr()

    @staticmethod
    def _strided(x: Tensor) -> tuple[int, int, int]:
        """(pointer, block stride, row stride) of a (blocks, M, features) float32 view whose
        feature axis is contiguous."""
        if x.device.type != "cpu" or x.dtype != torch.float32 or x.dim() != 3 or x.stride(2) != 1:
            raise ValueError("x must be a (blocks, M, features) CPU float32 view with "
                             "contiguous features")
        return x.data_ptr(), x.stride(0), x.stride(1)

    def _nets(self, net: MLPBuffers, *, nets: int, net0: int, net_step: int, nets_per_in: int,
              M: int, x: Tensor | None, act: int) -> abi.Nets:
        """The nets_t of a call on nets ``net0 + j * net_step`` (j < nets) reading ``x``."""
        ptr, bs, rs = (None, 0, 0) if x is None else self._strided(x)
        return abi.Nets(net.address, nets, net0, net_step, nets_per_in, M, ptr, bs, rs, act,
                        self._scratch(net, M))

    def hidden1_fwd(self, net: MLPBuffers, *, nets: int, net0: int, net_step: int,
                    nets_per_in: int, x: Tensor, act: int, h1: Tensor, h1b: Tensor | None) -> None:
        """h1 (nets, M, H1) = act(x @ W1 + b1); x (nets / nets_per_in, M, I) view."""
        g = self._nets(net, nets=nets, net0=net0, net_step=net_step, nets_per_in=nets_per_in,
                       M=x.shape[1], x=x, act=act)
        _check(h1, torch.float32)
        if h1b is not None:
            _check(h1b, torch.bfloat16)
        self.lib.hidden1_fwd(ctypes.byref(g), h1.data_ptr(), _p(h1b))

    def head_fwd(self, net: MLPBuffers, *, nets: int, net0: int, net_step: int, z2: Tensor,
                 act: int, h2: Tensor | None, out: Tensor) -> None:
        """h2 = act(z2 + b2), out (nets, M, O) = h2 @ W3 + b3; z2 (nets, M, H2)."""
        _check(z2, z2.dtype)
        _check(out, torch.float32)
        if h2 is not None:
            _check(h2, torch.float32)
        g = self._nets(net, nets=nets, net0=net0, net_step=net_step, nets_per_in=1,
                       M=z2.shape[1], x=None, act=act)
        self.lib.head_fwd(ctypes.byref(g), z2.data_ptr(), _bf(z2), _p(h2), out.data_ptr())

    def mlp_fwd(self, net: MLPBuffers, *, nets: int, net0: int, net_step: int, nets_per_in: int,
                x: Tensor, act: int, W2b: Tensor | None, out: Tensor, round_z2: bool = True) -> None:
        """Whole forward pass, out (nets, M, O); with ``W2b`` the hidden matmul is done as the
        bf16 training path does it (``round_z2``: torch's bf16 bmm, which rounds its output)."""
        g = self._nets(net, nets=nets, net0=net0, net_step=net_step, nets_per_in=nets_per_in,
                       M=x.shape[1], x=x, act=act)
        _check(out, torch.float32)
        if W2b is not None:
            _check(W2b, torch.bfloat16)
        self.lib.mlp_fwd(ctypes.byref(g), _p(W2b), int(round_z2), out.data_ptr())

    def _loss(self, net: MLPBuffers, grad: MLPBuffers, *, a0: int, rows: Tensor, h2: Tensor,
              out: Tensor, act: int, dz2: Tensor, stats: Tensor) -> abi.Loss:
        """The loss_t of a loss kernel on the (K, M, row) view ``rows``."""
        for t in (h2, out, stats):
            _check(t, torch.float32)
        _check(dz2, dz2.dtype)
        K, M = rows.shape[0], rows.shape[1]
        return abi.Loss(net.address, grad.address, a0, K, M, rows.data_ptr(), rows.stride(0),
                        h2.data_ptr(), out.data_ptr(), dz2.data_ptr(), _bf(dz2), act,
                        stats.data_ptr(), self._scratch(net, M))

    def ppo_loss_bwd(self, net: MLPBuffers, grad: MLPBuffers, *, a0: int, mb: Tensor, h2: Tensor,
                     out: Tensor, coef: abi.PPOCoef, act: int, dz2: Tensor, stats: Tensor) -> None:
        """PPO loss of agents a0.. (mb (K, M, ppo_row(I)) view), gradients of the output layer,
        dz2."""
        _check_rows(mb, ppo_row(net.sizes[0]), "mb")
        loss = self._loss(net, grad, a0=a0, rows=mb, h2=h2, out=out, act=act, dz2=dz2, stats=stats)
        self.lib.ppo_loss_bwd(ctypes.byref(loss), ctypes.byref(coef))

    def dqn_loss_bwd(self, net: MLPBuffers, grad: MLPBuffers, *, a0: int, batch: Tensor,
                     gamma: float, beta: float, h2: Tensor, out: Tensor, target_out: Tensor,
                     act: int, dz2: Tensor, stats: Tensor) -> None:
        """TD loss of agents a0.. (batch (K, M, dqn_row(I))), gradients of the output layer, dz2.
        beta: 0 for the squared error, > 0 for smooth L1 with that beta."""
        _check(batch, torch.float32)
        _check_rows(batch, dqn_row(net.sizes[0]), "batch")
        _check(target_out, torch.float32)
        loss = self._loss(net, grad, a0=a0, rows=batch, h2=h2, out=out, act=act, dz2=dz2,
                          stats=stats)
        self.lib.dqn_loss_bwd(ctypes.byref(loss), target_out.data_ptr(), gamma, beta)

    def hidden1_bwd(self, net: MLPBuffers, grad: MLPBuffers, *, nets: int, net0: int,
                    nets_per_in: int, x: Tensor, h1: Tensor, dh1: Tensor, act: int) -> None:
        """Gradients of the input layer of nets net0.. from dh1 (nets, M, H1)."""
        g = self._nets(net, nets=nets, net0=net0, net_step=1, nets_per_in=nets_per_in,
                       M=x.shape[1], x=x, act=act)
        _check(h1, torch.float32)
        _check(dh1, dh1.dtype)
        self.lib.hidden1_bwd(ctypes.byref(g), grad.address, h1.data_ptr(), dh1.data_ptr(),
                             _bf(dh1))

    @staticmethod
    def _trainer(params: MLPBuffers, grad: MLPBuffers | None = None, m: MLPBuffers | None = None,
                 v: MLPBuffers | None = None, *, W2b: Tensor | None = None,
                 W2tb: Tensor | None = None, W2t: Tensor | None = None, W2v: Tensor | None = None,
                 W2tv: Tensor | None = None) -> abi.Trainer:
        """The trainer_t of a trainer's buffers (None: not kept, or not needed by the call)."""
        _check_shadows(W2b, W2tb=W2tb, W2v=W2v, W2tv=W2tv)
        for t in (W2b, W2tb, W2v, W2tv):
            if t is not None:
                _check(t, torch.bfloat16)
        if W2t is not None:
            _check(W2t, torch.float32)
        others = (None if b is None else b.address for b in (grad, m, v))
        return abi.Trainer(params.address, *others, _p(W2b), _p(W2tb), _p(W2t), _p(W2v), _p(W2tv))

    def clip_adam(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers, v: MLPBuffers, *,
                  a0: int, agents: int, nets_per_agent: int, gW2: Tensor, hyper: abi.Adam,
                  W2b: Tensor | None, W2tb: Tensor | None, W2t: Tensor | None,
                  norms: Tensor) -> None:
        """Per-agent clipping + Adam for agents a0..a0+agents-1; refreshes the W2 shadows."""
        _check(gW2, gW2.dtype)
        _check(norms, torch.float32)
        t = self._trainer(params, grad, m, v, W2b=W2b, W2tb=W2tb, W2t=W2t)
        self.lib.clip_adam(ctypes.byref(t), ctypes.byref(hyper), a0, agents, nets_per_agent,
                           gW2.data_ptr(), _bf(gW2), norms.data_ptr())

    def refresh_shadows(self, params: MLPBuffers, *, net0: int, nets: int, W2b: Tensor | None,
                        W2tb: Tensor | None, W2t: Tensor | None, W2v: Tensor | None = None,
                        W2tv: Tensor | None = None) -> None:
        """Recompute the W2 copies (see clip_adam in kernels.c) of nets net0..net0+nets-1."""
        t = self._trainer(params, W2b=W2b, W2tb=W2tb, W2t=W2t, W2v=W2v, W2tv=W2tv)
        self.lib.refresh_shadows(ctypes.byref(t), net0, nets)

    def amx_workspace(self, rows: int) -> Tensor:
        """Scratch buffer for the AMX steps with minibatches of ``rows`` rows."""
        return torch.empty(int(self.lib.amx_workspace_floats(rows)))

    def _amx_batch(self, a0: int, rows: Tensor, M: int, ws: Tensor, stats: Tensor,
                   norms: Tensor, entries: int, width: int, *,
                   multiple: int = AMX_ROWS) -> abi.AMXBatch:
        """The amx_batch_t of agents a0..a0 + rows.shape[0] - 1 with minibatches of M rows (a
        multiple of ``multiple``: AMX_ROWS for the AMX steps, 4 for the fp32 ones). The C code
        trusts the sizes: refuse buffers too small for the call."""
        for t in (ws, stats, norms):
            _check(t, torch.float32)
        if M % multiple:
            raise ValueError(f"the agent-by-agent steps need minibatches of a multiple of "
                             f"{multiple} rows, got {M}")
        if ws.numel() < self.lib.amx_workspace_floats(M):
            raise ValueError(f"AMX workspace too small for minibatches of {M} rows")
        if stats.numel() < entries * width or norms.numel() < entries:
            raise ValueError("stats / norms buffers too small")
        return abi.AMXBatch(a0, rows.shape[0], M, rows.data_ptr(), rows.stride(0), ws.data_ptr(),
                            stats.data_ptr(), norms.data_ptr())

    def ppo_agents_step_amx(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers,
                            v: MLPBuffers, *, a0: int, mb: Tensor, coef: abi.PPOCoef,
                            hyper: abi.Adam, W2b: Tensor, W2v: Tensor, W2tv: Tensor, ws: Tensor,
                            stats: Tensor, norms: Tensor) -> None:
        """Whole PPO minibatch step (forward, loss, backward, clip, Adam) of agents a0.. on AMX;
        mb (K, M, ppo_row(I)) view with contiguous rows, M a multiple of AMX_ROWS."""
        _check_rows(mb, ppo_row(params.sizes[0]), "mb")
        t = self._trainer(params, grad, m, v, W2b=W2b, W2v=W2v, W2tv=W2tv)
        b = self._amx_batch(a0, mb, mb.shape[1], ws, stats, norms, mb.shape[0], 3)
        _amx_ok(self.lib.ppo_agents_step_amx(ctypes.byref(t), ctypes.byref(b), ctypes.byref(coef),
                                             ctypes.byref(hyper)))

    def ppo_update_amx(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers, v: MLPBuffers,
                       *, a0: int, data: Tensor, minibatches: int, coef: abi.PPOCoef,
                       hyper: abi.Adam, W2b: Tensor, W2v: Tensor, W2tv: Tensor, ws: Tensor,
                       stats: Tensor, norms: Tensor) -> None:
        """A whole PPO update of agents a0.., agent by agent: data (K, minibatches * M,
        ppo_row(I)) contiguous, minibatch i = rows [i M, (i + 1) M), Adam steps hyper.step + i.
        stats (K, minibatches, 3), norms (K, minibatches)."""
        K, M = _update_minibatches(data, minibatches, ppo_row(params.sizes[0]))
        t = self._trainer(params, grad, m, v, W2b=W2b, W2v=W2v, W2tv=W2tv)
        b = self._amx_batch(a0, data, M, ws, stats, norms, K * minibatches, 3)
        _amx_ok(self.lib.ppo_update_amx(ctypes.byref(t), ctypes.byref(b), minibatches,
                                        ctypes.byref(coef), ctypes.byref(hyper)))

    def dqn_agents_step_amx(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers,
                            v: MLPBuffers, target: MLPBuffers, target_W2v: Tensor, *, a0: int,
                            batch: Tensor, gamma: float, beta: float, hyper: abi.Adam,
                            W2b: Tensor, W2v: Tensor, W2tv: Tensor, ws: Tensor, stats: Tensor,
                            norms: Tensor) -> None:
        """Whole DQN step of agents a0.. on AMX; batch (K, M, dqn_row(I)) contiguous, M a
        multiple of AMX_ROWS."""
        _check(batch, torch.float32)
        _check_rows(batch, dqn_row(params.sizes[0]), "batch")
        t = self._trainer(params, grad, m, v, W2b=W2b, W2v=W2v, W2tv=W2tv)
        _check(target_W2v, torch.bfloat16)
        tt = abi.Trainer(target.address, None, None, None, None, None, None,
                         target_W2v.data_ptr(), None)
        b = self._amx_batch(a0, batch, batch.shape[1], ws, stats, norms, batch.shape[0], 2)
        _amx_ok(self.lib.dqn_agents_step_amx(ctypes.byref(t), ctypes.byref(b), ctypes.byref(tt),
                                             gamma, beta, ctypes.byref(hyper)))


    # The fp32 agent-by-agent steps (CPUs without AMX): the AMX steps' calls with the trainer's
    # fp32 W2^T (W2t) instead of its bf16 copies; minibatches of a multiple of 4 rows.
    def ppo_agents_step_f32(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers,
                            v: MLPBuffers, *, a0: int, mb: Tensor, coef: abi.PPOCoef,
                            hyper: abi.Adam, W2t: Tensor, ws: Tensor, stats: Tensor,
                            norms: Tensor) -> None:
        """Whole PPO minibatch step of agents a0.. in fp32, as :meth:`ppo_agents_step_amx`."""
        _check_rows(mb, ppo_row(params.sizes[0]), "mb")
        t = self._trainer(params, grad, m, v, W2t=W2t)
        b = self._amx_batch(a0, mb, mb.shape[1], ws, stats, norms, mb.shape[0], 3, multiple=4)
        _f32_ok(self.lib.ppo_agents_step_f32(ctypes.byref(t), ctypes.byref(b), ctypes.byref(coef),
                                             ctypes.byref(hyper)))

    def ppo_update_f32(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers, v: MLPBuffers,
                       *, a0: int, data: Tensor, minibatches: int, coef: abi.PPOCoef,
                       hyper: abi.Adam, W2t: Tensor, ws: Tensor, stats: Tensor,
                       norms: Tensor) -> None:
        """A whole PPO update phase of agents a0.. in fp32, as :meth:`ppo_update_amx`."""
        K, M = _update_minibatches(data, minibatches, ppo_row(params.sizes[0]))
        t = self._trainer(params, grad, m, v, W2t=W2t)
        b = self._amx_batch(a0, data, M, ws, stats, norms, K * minibatches, 3, multiple=4)
        _f32_ok(self.lib.ppo_update_f32(ctypes.byref(t), ctypes.byref(b), minibatches,
                                        ctypes.byref(coef), ctypes.byref(hyper)))

    def dqn_agents_step_f32(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers,
                            v: MLPBuffers, target: MLPBuffers, *, a0: int, batch: Tensor,
                            gamma: float, beta: float, hyper: abi.Adam, W2t: Tensor, ws: Tensor,
                            stats: Tensor, norms: Tensor) -> None:
        """Whole DQN step of agents a0.. in fp32, as :meth:`dqn_agents_step_amx`; the target
        networks ``target`` in fp32."""
        _check(batch, torch.float32)
        _check_rows(batch, dqn_row(params.sizes[0]), "batch")
        t = self._trainer(params, grad, m, v, W2t=W2t)
        tt = abi.Trainer(target.address, None, None, None, None, None, None, None, None)
        b = self._amx_batch(a0, batch, batch.shape[1], ws, stats, norms, batch.shape[0], 2,
                            multiple=4)
        _f32_ok(self.lib.dqn_agents_step_f32(ctypes.byref(t), ctypes.byref(b), ctypes.byref(tt),
                                             gamma, beta, ctypes.byref(hyper)))

    #: per env kind (rollout_t.env_kind): (state width, observation width, reset-noise width,
    #: per-env parameters) of the arrays a rollout reads
    ENV_DIMS = {abi.ENV_CARTPOLE: (OBS_DIM, OBS_DIM, OBS_DIM, CP_PARAMS),
                abi.ENV_MOUNTAINCAR: (abi.MC_STATE_DIM, abi.MC_OBS_DIM, abi.MC_NOISE_DIM,
                                      abi.MC_PARAMS),
                abi.ENV_ACROBOT: (abi.AC_STATE_DIM, abi.AC_OBS_DIM, abi.AC_NOISE_DIM,
                                  abi.AC_PARAMS)}

    def rollout(self, net: MLPBuffers, *, kind: int, agents: int, envs: int, steps: int, act: int,
                W2b: Tensor | None, round_z2: bool, obs: Tensor, state: Tensor, elapsed: Tensor,
                params: Tensor, consts: abi.EnvConsts, u: Tensor, rand_a: Tensor | None,
                eps: Tensor | None, noise: Tensor, xs: Tensor, logits: Tensor | None,
                actions: Tensor, final_obs: Tensor, terminated: Tensor, truncated: Tensor,
                lengths: Tensor, scratch: Tensor, env_kind: int = abi.ENV_CARTPOLE,
                rewards: Tensor | None = None) -> None:
        """``steps`` env steps of ``agents`` x ``envs`` environments of ``env_kind`` by the policy
        of ``kind`` (0 PPO, 1 DQN, 2 PPO greedy; see rollout in rollout.c). Per-step arrays have ``steps`` rows of B = agents * envs entries (x the
        env's widths, :attr:`ENV_DIMS`, for states, observations and noise; x O for logits). The
        net's inputs must be the env's
        observation width and a classic env's actions 0..2 (O = 3). ``actions`` and ``rand_a``
        are bool (two actions) or uint8 action indices; ``scratch`` (B, O) receives DQN's
        Q-values; ``rewards`` (steps, B) float32, when given, the env's rewards."""
        if env_kind not in self.ENV_DIMS:
            raise ValueError(f"unknown env kind {env_kind}")
        S, OB, N, P = self.ENV_DIMS[env_kind]
        B, I, O = agents * envs, net.sizes[0], net.sizes[3]
        if I != OB:
            raise ValueError(f"the net has {I} inputs, the env {OB} observations")
        if env_kind != abi.ENV_CARTPOLE and O != 3:
            raise ValueError(f"the classic envs take 3 actions, the net has {O} outputs")
        act_dtype = torch.bool if O == 2 else torch.uint8
        checks = [(obs, torch.float32, B * OB), (state, torch.float64, B * S),
                  (elapsed, torch.int64, B), (params, torch.float64, B * P),
                  (u, torch.float32, steps * B), (noise, torch.float64, steps * B * N),
                  (xs, torch.float32, steps * B * OB), (actions, act_dtype, steps * B),
                  (final_obs, torch.float32, steps * B * OB),
                  (terminated, torch.bool, steps * B), (truncated, torch.bool, steps * B),
                  (lengths, torch.int64, steps * B), (scratch, torch.float32, B * O)]
        if kind not in (0, 1, 2):
            raise ValueError(f"rollout kind must be 0 (PPO), 1 (DQN) or 2 (PPO greedy), got {kind}")
        if kind != 1:
            checks.append((logits, torch.float32, steps * B * O))
        else:
            checks += [(rand_a, act_dtype, steps * B), (eps, torch.float32, steps)]
        if rewards is not None:
            checks.append((rewards, torch.float32, steps * B))
        for t, dtype, numel in checks:
            _check(t, dtype)
            if t.numel() < numel:
                raise ValueError(f"rollout buffer too small: {t.numel()} < {numel}")
        if env_kind != abi.ENV_CARTPOLE and kind == 1 and bool((rand_a[:steps] > 2).any()):
            raise ValueError("rand_a must hold actions 0..2")
        if W2b is not None:
            _check(W2b, torch.bfloat16)
        r = abi.Rollout(net.address, kind, act, _p(W2b), int(round_z2), agents, envs, steps,
                        obs.data_ptr(), state.data_ptr(), elapsed.data_ptr(), params.data_ptr(),
                        ctypes.addressof(consts), u.data_ptr(), _p(rand_a), _p(eps),
                        noise.data_ptr(), xs.data_ptr(), _p(logits), actions.data_ptr(),
                        final_obs.data_ptr(), terminated.data_ptr(), truncated.data_ptr(),
                        lengths.data_ptr(), scratch.data_ptr(), self._scratch(net, envs),
                        _p(rewards), env_kind)
        self.lib.rollout(ctypes.byref(r))

    def hash32_fill(self, keys: Tensor, counter: int, n: int) -> Tensor:
        """(K, n) int64: :func:`symreward.rl.rng.hash32` of (keys[k], counter, lane i)."""
        _check(keys, torch.int64)
        out = torch.empty(keys.shape[0], n, dtype=torch.int64)
        self.lib.hash32_fill(keys.data_ptr(), keys.shape[0], int(counter), n, out.data_ptr())
        return out

    def permutations(self, bits: Tensor) -> Tensor:
        """Fisher-Yates permutations (R, n) int64 from 32-bit numbers bits (R, n)."""
        _check(bits, torch.int64)
        out = torch.empty_like(bits)
        self.lib.permutations(bits.data_ptr(), bits.shape[0], bits.shape[1], out.data_ptr())
        return out

    def cartpole_step(self, state: Tensor, elapsed: Tensor, push_right: Tensor, params: Tensor,
                      noise: Tensor, *, reset_low: float, reset_high: float, max_steps: int,
                      x_threshold: float, theta_threshold: float) -> tuple[Tensor, ...]:
        """One step of B CartPoles (see env.c): returns new_state (B, 4) float64, new_elapsed,
        obs (B, 4) float32, final_obs, terminated, truncated, episode_length."""
        B = state.shape[0]
        for t, dtype, numel in ((state, torch.float64, B * OBS_DIM), (elapsed, torch.int64, B),
                                (push_right, torch.bool, B), (params, torch.float64, B * CP_PARAMS),
                                (noise, torch.float64, B * OBS_DIM)):
            _check(t, dtype)
            if t.numel() < numel:
                raise ValueError(f"cartpole_step input too small: {t.numel()} < {numel}")
        new_state = torch.empty(B, OBS_DIM, dtype=torch.float64)
        new_elapsed = torch.empty(B, dtype=torch.int64)
        obs = torch.empty(B, OBS_DIM)
        final_obs = torch.empty(B, OBS_DIM)
        terminated = torch.empty(B, dtype=torch.bool)
        truncated = torch.empty(B, dtype=torch.bool)
        length = torch.empty(B, dtype=torch.int64)
        step = abi.CartPoleStep(B, state.data_ptr(), elapsed.data_ptr(), push_right.data_ptr(),
                                params.data_ptr(), noise.data_ptr(), new_state.data_ptr(),
                                new_elapsed.data_ptr(), obs.data_ptr(), final_obs.data_ptr(),
                                terminated.data_ptr(), truncated.data_ptr(), length.data_ptr())
        consts = abi.EnvConsts(reset_low, reset_high, x_threshold, theta_threshold, max_steps)
        self.lib.cartpole_step(ctypes.byref(step), ctypes.byref(consts))
        return new_state, new_elapsed, obs, final_obs, terminated, truncated, length

    # --- classic.c: MountainCar-v0 and Acrobot-v1 ---------------------------------------------
    def _classic_step(self, fn: object, dims: tuple[int, int, int, int], state: Tensor,
                      elapsed: Tensor, actions: Tensor, params: Tensor, noise: Tensor, *,
                      reset_low: float, reset_high: float,
                      max_steps: int) -> tuple[Tensor, ...] | int:
        """One step of B envs by ``fn`` (classic.c) with (state, obs, noise, params) widths
        ``dims``: the outputs, or the index of the first action outside 0..2."""
        S, O, N, P = dims
        B = state.shape[0]
        for t, dtype, numel in ((state, torch.float64, B * S), (elapsed, torch.int64, B),
                                (actions, torch.int64, B), (params, torch.float64, B * P),
                                (noise, torch.float64, B * N)):
            _check(t, dtype)
            if t.numel() < numel:
                raise ValueError(f"classic step input too small: {t.numel()} < {numel}")
        out = (torch.empty(B, S, dtype=torch.float64), torch.empty(B, dtype=torch.int64),
               torch.empty(B, O), torch.empty(B, O), torch.empty(B),
               torch.empty(B, dtype=torch.bool), torch.empty(B, dtype=torch.bool),
               torch.empty(B, dtype=torch.int64))
        step = abi.ClassicStep(B, state.data_ptr(), elapsed.data_ptr(), actions.data_ptr(),
                               params.data_ptr(), noise.data_ptr(),
                               *(t.data_ptr() for t in out), reset_low, reset_high, max_steps)
        bad = fn(ctypes.byref(step))
        return int(bad) if bad >= 0 else out

    def mountaincar_step(self, state: Tensor, elapsed: Tensor, actions: Tensor, params: Tensor,
                         noise: Tensor, *, reset_low: float, reset_high: float,
                         max_steps: int) -> tuple[Tensor, ...] | int:
        """One step of B MountainCars (classic.c): state (B, 2) float64, elapsed (B,) int64,
        actions (B,) int64, params (B, MC_PARAMS), noise (B, 1) float64. Returns new_state,
        new_elapsed, obs (B, 2) float32, final_obs, reward (B,) float32, terminated, truncated,
        episode_length; or the index of the first action outside 0..2."""
        dims = (abi.MC_STATE_DIM, abi.MC_OBS_DIM, abi.MC_NOISE_DIM, abi.MC_PARAMS)
        return self._classic_step(self.lib.mountaincar_step, dims, state, elapsed, actions,
                                  params, noise, reset_low=reset_low, reset_high=reset_high,
                                  max_steps=max_steps)

    def acrobot_step(self, state: Tensor, elapsed: Tensor, actions: Tensor, params: Tensor,
                     noise: Tensor, *, reset_low: float, reset_high: float,
                     max_steps: int) -> tuple[Tensor, ...] | int:
        """One step of B Acrobots (classic.c): state (B, 4) float64, elapsed (B,) int64,
        actions (B,) int64, params (B, AC_PARAMS), noise (B, 4) float64. Returns new_state,
        new_elapsed, obs (B, 6) float32, final_obs, reward (B,) float32, terminated, truncated,
        episode_length; or the index of the first action outside 0..2."""
        dims = (abi.AC_STATE_DIM, abi.AC_OBS_DIM, abi.AC_NOISE_DIM, abi.AC_PARAMS)
        return self._classic_step(self.lib.acrobot_step, dims, state, elapsed, actions, params,
                                  noise, reset_low=reset_low, reset_high=reset_high,
                                  max_steps=max_steps)


_kernels: Kernels | None = None


def kernels() -> Kernels | None:
    """The kernel wrappers, or None where the C library cannot be built (see build.py)."""
    global _kernels
    if _kernels is None:
        lib = load()
        if lib is not None:
            _kernels = Kernels(lib)
    return _kernels
