"""C kernels for population training (``kernels.c``: networks, losses, Adam, AMX; ``env.c``:
CartPole; ``rollout.c``: whole rollouts; ``rng.c``: random numbers; see each for what it computes).

:func:`kernels` returns a :class:`Kernels` object whose methods take torch tensors and call the
compiled C functions on their memory (no copies), or None where the library cannot be built.
The methods check the dtype, device and contiguity of what they are given; shapes follow the
docstrings in ``kernels.c``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import torch
from torch import Tensor

from symreward.rl.native.build import build_error, load

__all__ = ["kernels", "Kernels", "MLPBuffers", "build_error", "ACT"]

ACT = {"tanh": 0, "relu": 1}
_i64, _f32, _int, _ptr = ctypes.c_int64, ctypes.c_float, ctypes.c_int, ctypes.c_void_p


class _MLP(ctypes.Structure):
    _fields_ = [("I", _i64), ("H1", _i64), ("H2", _i64), ("O", _i64),
                ("W1", _ptr), ("b1", _ptr), ("W2", _ptr), ("b2", _ptr), ("W3", _ptr), ("b3", _ptr)]


class _PPOCoef(ctypes.Structure):
    _fields_ = [("clip_coef", _f32), ("ent_coef", _f32), ("vf_coef", _f32),
                ("norm_adv", ctypes.c_int32), ("clip_vloss", ctypes.c_int32)]


class _Adam(ctypes.Structure):
    _fields_ = [("max_norm", _f32), ("lr", _f32), ("beta1", _f32), ("beta2", _f32), ("eps", _f32),
                ("step", _i64)]


class _EnvConsts(ctypes.Structure):
    _fields_ = [("reset_low", ctypes.c_double), ("reset_high", ctypes.c_double),
                ("x_threshold", ctypes.c_double), ("theta_threshold", ctypes.c_double),
                ("max_steps", _i64)]


class MLPBuffers:
    """The six segments (W1, b1, W2, b2, W3, b3) of one flat buffer of a two-hidden-layer
    StackedMLP, as the C struct the kernels take. ``buf`` must outlive this object."""

    def __init__(self, sizes: Sequence[int], segments: Sequence[Tensor]) -> None:
        if len(sizes) != 4 or len(segments) != 6:
            raise ValueError("the fused kernels need exactly two hidden layers")
        for s in segments:
            _check(s, torch.float32)
        self.struct = _MLP(*[int(v) for v in sizes], *[s.data_ptr() for s in segments])
        self.ref = ctypes.byref(self.struct)


def _check(t: Tensor, dtype: torch.dtype) -> None:
    if t.device.type != "cpu" or t.dtype != dtype or not t.is_contiguous():
        raise ValueError(f"kernel argument must be a contiguous CPU {dtype} tensor, got "
                         f"{t.dtype} on {t.device} (contiguous={t.is_contiguous()})")


def _p(t: Tensor | None) -> int | None:
    return None if t is None else t.data_ptr()


def _amx_ok(rc: int) -> None:
    if rc != 0:
        raise RuntimeError("AMX tiles are not available in this process (arch_prctl refused)")


def _bf(t: Tensor) -> int:
    if t.dtype == torch.bfloat16:
        return 1
    if t.dtype == torch.float32:
        return 0
    raise ValueError(f"expected float32 or bfloat16, got {t.dtype}")


class Kernels:
    """Typed wrappers around the C functions. Row-strided inputs (``x``, minibatches) are given
    as a tensor plus its block and row strides in elements, so views into a larger buffer work."""

    def __init__(self, lib: ctypes.CDLL) -> None:
        self.lib = lib
        sigs = {
            "hidden1_fwd": [_ptr, _i64, _i64, _i64, _i64, _i64, _ptr, _i64, _i64, _int, _ptr, _ptr],
            "head_fwd": [_ptr, _i64, _i64, _i64, _i64, _ptr, _int, _int, _ptr, _ptr],
            "mlp_fwd": [_ptr, _i64, _i64, _i64, _i64, _i64, _ptr, _i64, _i64, _int, _ptr, _int,
                        _ptr],
            "ppo_loss_bwd": [_ptr, _ptr, _i64, _i64, _i64, _ptr, _i64, _ptr, _ptr, _ptr, _int,
                             _ptr, _int, _ptr],
            "dqn_loss_bwd": [_ptr, _ptr, _i64, _i64, _i64, _ptr, _i64, _f32, _ptr, _ptr, _ptr,
                             _int, _ptr, _int, _ptr],
            "hidden1_bwd": [_ptr, _ptr, _i64, _i64, _i64, _i64, _ptr, _i64, _i64, _ptr, _ptr,
                            _int, _int],
            "clip_adam": [_ptr, _ptr, _ptr, _ptr, _i64, _i64, _i64, _ptr, _int, _ptr, _ptr, _ptr,
                          _ptr, _ptr, _ptr, _ptr],
            "refresh_shadows": [_ptr, _i64, _i64, _ptr, _ptr, _ptr, _ptr, _ptr],
            "hash32_fill": [_ptr, _i64, _i64, _i64, _ptr],
            "amx_workspace_floats": [_i64],
            "rollout": [_ptr, _int, _i64, _i64, _i64, _int, _ptr, _int, _ptr, _ptr, _ptr, _ptr,
                        _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr,
                        _ptr],
            "permutations": [_ptr, _i64, _i64, _ptr],
            "cartpole_step": [_i64, _ptr, _ptr, _ptr, _ptr, _ptr, ctypes.c_double, ctypes.c_double,
                              _i64, ctypes.c_double, ctypes.c_double, _ptr, _ptr, _ptr, _ptr, _ptr,
                              _ptr, _ptr],
        }
        for name, args in sigs.items():
            fn = getattr(lib, name)
            fn.argtypes = args
            fn.restype = None
        lib.amx_enable.argtypes, lib.amx_enable.restype = [], _int
        lib.amx_workspace_floats.restype = _i64
        self.has_amx = bool(lib.amx_enable())
        if self.has_amx:
            lib.ppo_agents_step_amx.argtypes = [_ptr, _ptr, _ptr, _ptr, _i64, _i64, _i64, _ptr, _i64,
                                                _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr]
            lib.dqn_agents_step_amx.argtypes = [_ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _i64, _i64,
                                                _i64, _ptr, _i64, _f32, _ptr, _ptr, _ptr, _ptr,
                                                _ptr, _ptr, _ptr]
            lib.ppo_update_amx.argtypes = [_ptr, _ptr, _ptr, _ptr, _i64, _i64, _i64, _i64, _ptr,
                                           _i64, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr]
            lib.ppo_agents_step_amx.restype = lib.dqn_agents_step_amx.restype = _int
            lib.ppo_update_amx.restype = _int

    @staticmethod
    def _strided(x: Tensor) -> tuple[int, int, int]:
        """(pointer, block stride, row stride) of a (blocks, M, features) float32 view whose
        feature axis is contiguous."""
        if x.device.type != "cpu" or x.dtype != torch.float32 or x.dim() != 3 or x.stride(2) != 1:
            raise ValueError("x must be a (blocks, M, features) CPU float32 view with "
                             "contiguous features")
        return x.data_ptr(), x.stride(0), x.stride(1)

    def hidden1_fwd(self, net: MLPBuffers, *, nets: int, net0: int, net_step: int,
                    nets_per_in: int, x: Tensor, act: int, h1: Tensor, h1b: Tensor | None) -> None:
        """h1 (nets, M, H1) = act(x @ W1 + b1); x (nets / nets_per_in, M, I) view."""
        ptr, bs, rs = self._strided(x)
        _check(h1, torch.float32)
        if h1b is not None:
            _check(h1b, torch.bfloat16)
        self.lib.hidden1_fwd(net.ref, nets, net0, net_step, nets_per_in, x.shape[1], ptr, bs, rs,
                             act, h1.data_ptr(), _p(h1b))

    def head_fwd(self, net: MLPBuffers, *, nets: int, net0: int, net_step: int, z2: Tensor,
                 act: int, h2: Tensor | None, out: Tensor) -> None:
        """h2 = act(z2 + b2), out (nets, M, O) = h2 @ W3 + b3; z2 (nets, M, H2)."""
        _check(z2, z2.dtype)
        _check(out, torch.float32)
        if h2 is not None:
            _check(h2, torch.float32)
        self.lib.head_fwd(net.ref, nets, net0, net_step, z2.shape[1], z2.data_ptr(), _bf(z2), act,
                          _p(h2), out.data_ptr())

    def mlp_fwd(self, net: MLPBuffers, *, nets: int, net0: int, net_step: int, nets_per_in: int,
                x: Tensor, act: int, W2b: Tensor | None, out: Tensor, round_z2: bool = True) -> None:
        """Whole forward pass, out (nets, M, O); with ``W2b`` the hidden matmul is done as the
        bf16 training path does it (``round_z2``: torch's bf16 bmm, which rounds its output)."""
        ptr, bs, rs = self._strided(x)
        _check(out, torch.float32)
        if W2b is not None:
            _check(W2b, torch.bfloat16)
        self.lib.mlp_fwd(net.ref, nets, net0, net_step, nets_per_in, x.shape[1], ptr, bs, rs, act,
                         _p(W2b), int(round_z2), out.data_ptr())

    def ppo_loss_bwd(self, net: MLPBuffers, grad: MLPBuffers, *, a0: int, mb: Tensor, h2: Tensor,
                     out: Tensor, coef: _PPOCoef, act: int, dz2: Tensor, stats: Tensor) -> None:
        """PPO loss of agents a0.. (mb (K, M, 9) view), gradients of the output layer, dz2."""
        if mb.dtype != torch.float32 or mb.stride(2) != 1 or mb.stride(1) != 9:
            raise ValueError("mb must be a (K, M, 9) float32 view with contiguous rows")
        for t in (h2, out, stats):
            _check(t, torch.float32)
        _check(dz2, dz2.dtype)
        self.lib.ppo_loss_bwd(net.ref, grad.ref, a0, mb.shape[0], mb.shape[1], mb.data_ptr(),
                              mb.stride(0), h2.data_ptr(), out.data_ptr(), ctypes.byref(coef), act,
                              dz2.data_ptr(), _bf(dz2), stats.data_ptr())

    def dqn_loss_bwd(self, net: MLPBuffers, grad: MLPBuffers, *, a0: int, batch: Tensor,
                     gamma: float, h2: Tensor, out: Tensor, target_out: Tensor, act: int,
                     dz2: Tensor, stats: Tensor) -> None:
        """TD loss of agents a0.. (batch (K, M, 11)), gradients of the output layer, dz2."""
        _check(batch, torch.float32)
        for t in (h2, out, target_out, stats):
            _check(t, torch.float32)
        _check(dz2, dz2.dtype)
        self.lib.dqn_loss_bwd(net.ref, grad.ref, a0, batch.shape[0], batch.shape[1],
                              batch.data_ptr(), batch.stride(0), gamma, h2.data_ptr(),
                              out.data_ptr(), target_out.data_ptr(), act, dz2.data_ptr(),
                              _bf(dz2), stats.data_ptr())

    def hidden1_bwd(self, net: MLPBuffers, grad: MLPBuffers, *, nets: int, net0: int,
                    nets_per_in: int, x: Tensor, h1: Tensor, dh1: Tensor, act: int) -> None:
        """Gradients of the input layer of nets net0.. from dh1 (nets, M, H1)."""
        ptr, bs, rs = self._strided(x)
        _check(h1, torch.float32)
        _check(dh1, dh1.dtype)
        self.lib.hidden1_bwd(net.ref, grad.ref, nets, net0, nets_per_in, x.shape[1], ptr, bs, rs,
                             h1.data_ptr(), dh1.data_ptr(), _bf(dh1), act)

    def clip_adam(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers, v: MLPBuffers, *,
                  a0: int, agents: int, nets_per_agent: int, gW2: Tensor, hyper: _Adam,
                  W2b: Tensor | None, W2tb: Tensor | None, W2t: Tensor | None,
                  norms: Tensor) -> None:
        """Per-agent clipping + Adam for agents a0..a0+agents-1; refreshes the W2 shadows."""
        _check(gW2, gW2.dtype)
        _check(norms, torch.float32)
        self.lib.clip_adam(params.ref, grad.ref, m.ref, v.ref, a0, agents, nets_per_agent,
                           gW2.data_ptr(), _bf(gW2), ctypes.byref(hyper), _p(W2b), _p(W2tb),
                           _p(W2t), None, None, norms.data_ptr())

    def refresh_shadows(self, params: MLPBuffers, *, net0: int, nets: int, W2b: Tensor | None,
                        W2tb: Tensor | None, W2t: Tensor | None, W2v: Tensor | None = None,
                        W2tv: Tensor | None = None) -> None:
        """Recompute the W2 copies (see clip_adam in kernels.c) of nets net0..net0+nets-1."""
        self.lib.refresh_shadows(params.ref, net0, nets, _p(W2b), _p(W2tb), _p(W2t), _p(W2v),
                                 _p(W2tv))

    def amx_workspace(self, rows: int) -> Tensor:
        """Scratch buffer for the AMX steps with minibatches of ``rows`` rows."""
        return torch.empty(int(self.lib.amx_workspace_floats(rows)))

    def _check_amx_outputs(self, ws: Tensor, rows: int, stats: Tensor, norms: Tensor,
                           entries: int, width: int) -> None:
        """The C code trusts these sizes: refuse buffers too small for the call."""
        if ws.numel() < self.lib.amx_workspace_floats(rows):
            raise ValueError(f"AMX workspace too small for minibatches of {rows} rows")
        if stats.numel() < entries * width or norms.numel() < entries:
            raise ValueError("stats / norms buffers too small")

    def ppo_agents_step_amx(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers,
                            v: MLPBuffers, *, a0: int, mb: Tensor, coef: _PPOCoef, hyper: _Adam,
                            W2b: Tensor, W2v: Tensor, W2tv: Tensor, ws: Tensor, stats: Tensor,
                            norms: Tensor) -> None:
        """Whole PPO minibatch step (forward, loss, backward, clip, Adam) of agents a0.. on AMX;
        mb (K, M, 9) view with contiguous rows, M a multiple of 32."""
        if mb.dtype != torch.float32 or mb.stride(2) != 1 or mb.stride(1) != 9 or mb.shape[1] % 32:
            raise ValueError("mb must be a (K, M, 9) float32 view with contiguous rows, M % 32 == 0")
        for t in (W2b, W2v, W2tv):
            _check(t, torch.bfloat16)
        for t in (ws, stats, norms):
            _check(t, torch.float32)
        self._check_amx_outputs(ws, mb.shape[1], stats, norms, mb.shape[0], 3)
        rc = self.lib.ppo_agents_step_amx(params.ref, grad.ref, m.ref, v.ref, a0, mb.shape[0], mb.shape[1],
                                     mb.data_ptr(), mb.stride(0), ctypes.byref(coef),
                                     ctypes.byref(hyper), W2b.data_ptr(), W2v.data_ptr(),
                                     W2tv.data_ptr(), ws.data_ptr(), stats.data_ptr(),
                                     norms.data_ptr())
        _amx_ok(rc)

    def ppo_update_amx(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers, v: MLPBuffers,
                       *, a0: int, data: Tensor, minibatches: int, coef: _PPOCoef, hyper: _Adam,
                       W2b: Tensor, W2v: Tensor, W2tv: Tensor, ws: Tensor, stats: Tensor,
                       norms: Tensor) -> None:
        """A whole PPO update of agents a0.., agent by agent: data (K, minibatches * M, 9)
        contiguous, minibatch i = rows [i M, (i + 1) M), Adam steps hyper.step + i.
        stats (K, minibatches, 3), norms (K, minibatches)."""
        _check(data, torch.float32)
        K, rows = data.shape[0], data.shape[1]
        if data.shape[2] != 9 or rows % minibatches or (rows // minibatches) % 32:
            raise ValueError("data must be (K, minibatches * M, 9) with M a multiple of 32")
        for t in (W2b, W2v, W2tv):
            _check(t, torch.bfloat16)
        for t in (ws, stats, norms):
            _check(t, torch.float32)
        self._check_amx_outputs(ws, rows // minibatches, stats, norms, K * minibatches, 3)
        rc = self.lib.ppo_update_amx(params.ref, grad.ref, m.ref, v.ref, a0, K, rows // minibatches,
                                minibatches, data.data_ptr(), data.stride(0), ctypes.byref(coef),
                                ctypes.byref(hyper), W2b.data_ptr(), W2v.data_ptr(),
                                W2tv.data_ptr(), ws.data_ptr(), stats.data_ptr(), norms.data_ptr())
        _amx_ok(rc)

    def dqn_agents_step_amx(self, params: MLPBuffers, grad: MLPBuffers, m: MLPBuffers,
                            v: MLPBuffers, target: MLPBuffers, target_W2v: Tensor, *, a0: int,
                            batch: Tensor, gamma: float, hyper: _Adam, W2b: Tensor, W2v: Tensor,
                            W2tv: Tensor, ws: Tensor, stats: Tensor, norms: Tensor) -> None:
        """Whole DQN step of agents a0.. on AMX; batch (K, M, 11) contiguous, M % 32 == 0."""
        _check(batch, torch.float32)
        if batch.shape[1] % 32:
            raise ValueError("the AMX step needs a batch size that is a multiple of 32")
        for t in (target_W2v, W2b, W2v, W2tv):
            _check(t, torch.bfloat16)
        for t in (ws, stats, norms):
            _check(t, torch.float32)
        self._check_amx_outputs(ws, batch.shape[1], stats, norms, batch.shape[0], 2)
        rc = self.lib.dqn_agents_step_amx(params.ref, grad.ref, m.ref, v.ref, target.ref,
                                     target_W2v.data_ptr(), a0, batch.shape[0], batch.shape[1],
                                     batch.data_ptr(), batch.stride(0), gamma, ctypes.byref(hyper),
                                     W2b.data_ptr(), W2v.data_ptr(), W2tv.data_ptr(), ws.data_ptr(),
                                     stats.data_ptr(), norms.data_ptr())
        _amx_ok(rc)

    def rollout(self, net: MLPBuffers, *, kind: int, agents: int, envs: int, steps: int, act: int,
                W2b: Tensor | None, round_z2: bool, obs: Tensor, state: Tensor, elapsed: Tensor,
                params: Tensor, consts: _EnvConsts, u: Tensor, rand_a: Tensor | None,
                eps: Tensor | None, noise: Tensor, xs: Tensor, logits: Tensor | None,
                actions: Tensor, final_obs: Tensor, terminated: Tensor, truncated: Tensor,
                lengths: Tensor, scratch: Tensor) -> None:
        """``steps`` env steps of ``agents`` x ``envs`` CartPoles (see rollout in kernels.c).
        Per-step arrays have ``steps`` rows of B = agents * envs entries (x4 for states)."""
        B = agents * envs
        checks = [(obs, torch.float32, B * 4), (state, torch.float64, B * 4),
                  (elapsed, torch.int64, B), (params, torch.float64, B * 7),
                  (u, torch.float32, steps * B), (noise, torch.float64, steps * B * 4),
                  (xs, torch.float32, steps * B * 4), (actions, torch.bool, steps * B),
                  (final_obs, torch.float32, steps * B * 4), (terminated, torch.bool, steps * B),
                  (truncated, torch.bool, steps * B), (lengths, torch.int64, steps * B),
                  (scratch, torch.float32, B * 2)]
        if kind == 0:
            checks.append((logits, torch.float32, steps * B * 2))
        else:
            checks += [(rand_a, torch.bool, steps * B), (eps, torch.float32, steps)]
        for t, dtype, numel in checks:
            _check(t, dtype)
            if t.numel() < numel:
                raise ValueError(f"rollout buffer too small: {t.numel()} < {numel}")
        self.lib.rollout(net.ref, kind, agents, envs, steps, act, _p(W2b), int(round_z2),
                         obs.data_ptr(), state.data_ptr(), elapsed.data_ptr(), params.data_ptr(),
                         ctypes.byref(consts), u.data_ptr(), _p(rand_a), _p(eps), noise.data_ptr(),
                         xs.data_ptr(), _p(logits), actions.data_ptr(), final_obs.data_ptr(),
                         terminated.data_ptr(), truncated.data_ptr(), lengths.data_ptr(),
                         scratch.data_ptr())

    EnvConsts = _EnvConsts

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
        _check(state, torch.float64)
        _check(elapsed, torch.int64)
        _check(push_right, torch.bool)
        _check(params, torch.float64)
        _check(noise, torch.float64)
        new_state = torch.empty(B, 4, dtype=torch.float64)
        new_elapsed = torch.empty(B, dtype=torch.int64)
        obs = torch.empty(B, 4)
        final_obs = torch.empty(B, 4)
        terminated = torch.empty(B, dtype=torch.bool)
        truncated = torch.empty(B, dtype=torch.bool)
        length = torch.empty(B, dtype=torch.int64)
        self.lib.cartpole_step(B, state.data_ptr(), elapsed.data_ptr(), push_right.data_ptr(),
                               params.data_ptr(), noise.data_ptr(), reset_low, reset_high,
                               max_steps, x_threshold, theta_threshold, new_state.data_ptr(),
                               new_elapsed.data_ptr(), obs.data_ptr(), final_obs.data_ptr(),
                               terminated.data_ptr(), truncated.data_ptr(), length.data_ptr())
        return new_state, new_elapsed, obs, final_obs, terminated, truncated, length

    PPOCoef = _PPOCoef
    Adam = _Adam


_kernels: Kernels | None = None


def kernels() -> Kernels | None:
    """The kernel wrappers, or None where the C library cannot be built (see build.py)."""
    global _kernels
    if _kernels is None:
        lib = load()
        if lib is not None:
            _kernels = Kernels(lib)
    return _kernels
