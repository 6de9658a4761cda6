"""torch versions of the protected-operator kernels (definitions: :mod:`.primitives`).

Inputs are sanitised tensors (finite, ``|.| <= MAX_ABS``) of one floating dtype; outputs keep that
dtype and device. Imported lazily so ``import symreward.expr`` does not import torch.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Callable, Mapping

import torch

from .primitives import EPS, LOG_MAX_ABS, MAX_ABS


def sanitize(a: torch.Tensor) -> torch.Tensor:
    """NaN -> 0, +-inf -> +-MAX_ABS, then clip to [-MAX_ABS, MAX_ABS]."""
    return torch.nan_to_num(a, nan=0.0, posinf=MAX_ABS, neginf=-MAX_ABS).clamp_(-MAX_ABS, MAX_ABS)


def k_add(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a + b).clamp_(-MAX_ABS, MAX_ABS)


def k_sub(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a - b).clamp_(-MAX_ABS, MAX_ABS)


def k_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a * b).clamp_(-MAX_ABS, MAX_ABS)


def k_div(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    sign = torch.where(b >= 0, 1.0, -1.0).to(b.dtype)  # exact in every dtype; signed zeros -> +1
    safe_b = torch.where(b.abs() < EPS, sign * EPS, b)
    return (a / safe_b).clamp_(-MAX_ABS, MAX_ABS)


def k_adiv(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a / (b.abs() + EPS)).clamp_(-MAX_ABS, MAX_ABS)


def k_pow(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    m = a.abs()
    t = b * torch.log(m)  # m == 0: -inf (b > 0), +inf (b < 0), nan (b == 0)
    over = t > LOG_MAX_ABS  # nan compares False
    mag = torch.pow(m, torch.where(over, torch.zeros_like(b), b))
    mag = torch.where(over, torch.full_like(mag, MAX_ABS), mag)
    odd_int = (b == torch.round(b)) & (torch.fmod(b, 2.0) != 0)
    out = torch.where((a < 0) & odd_int, -mag, mag)
    return out.clamp_(-MAX_ABS, MAX_ABS)


def k_neg(a: torch.Tensor) -> torch.Tensor:
    return -a


def k_abs(a: torch.Tensor) -> torch.Tensor:
    return a.abs()


def k_sin(a: torch.Tensor) -> torch.Tensor:
    return torch.sin(a)


def k_cos(a: torch.Tensor) -> torch.Tensor:
    return torch.cos(a)


def k_tanh(a: torch.Tensor) -> torch.Tensor:
    return torch.tanh(a)


def k_exp(a: torch.Tensor) -> torch.Tensor:
    return torch.exp(a.clamp(max=LOG_MAX_ABS)).clamp_(-MAX_ABS, MAX_ABS)


def k_log(a: torch.Tensor) -> torch.Tensor:
    return torch.log(a.abs().clamp(min=EPS))


def k_min(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.minimum(a, b)


def k_max(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.maximum(a, b)


KERNELS: Mapping[str, Callable[..., torch.Tensor]] = MappingProxyType({
    "add": k_add,
    "sub": k_sub,
    "mul": k_mul,
    "div": k_div,
    "pow": k_pow,
    "neg": k_neg,
    "abs": k_abs,
    "adiv": k_adiv,
    "sin": k_sin,
    "cos": k_cos,
    "exp": k_exp,
    "log": k_log,
    "tanh": k_tanh,
    "min": k_min,
    "max": k_max,
})
