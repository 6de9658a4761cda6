"""Batched CartPole (+ the thesis's variants), MountainCar and Acrobot, their specs
(:mod:`symreward.envs.spec`), the gymnasium front ends, and the generic adapter of any
gymnasium environment with a Box observation and Discrete actions (:mod:`symreward.envs.adapter`:
``BatchedGymEnv``, ``GymEnvParams``, ``gym_spec``, loaded on first access).

``CartPoleParams``, ``VARIANTS`` and ``resolve_env`` import without torch; ``BatchedCartPole``
and ``StepResult`` load ``symreward.envs.cartpole`` (torch) on first access.
"""

from __future__ import annotations

from typing import Any

from symreward.envs.params import BASE_VARIANT, VARIANTS, CartPoleParams, variant_env_id
from symreward.envs.spec import ENV_SPECS, EnvSpec, env_spec, resolve_env, spec_of_params

__all__ = [
    "BASE_VARIANT",
    "VARIANTS",
    "BatchedCartPole",
    "BatchedGymEnv",
    "CartPoleParams",
    "ENV_SPECS",
    "EnvSpec",
    "GymEnvParams",
    "StepResult",
    "env_spec",
    "gym_spec",
    "resolve_env",
    "spec_of_params",
    "variant_env_id",
]

_LAZY = {"BatchedCartPole", "StepResult"}
_LAZY_ADAPTER = {"BatchedGymEnv", "GymEnvParams", "gym_spec"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from symreward.envs import cartpole

        return getattr(cartpole, name)
    if name in _LAZY_ADAPTER:
        from symreward.envs import adapter

        return getattr(adapter, name)
    raise AttributeError(f"module 'symreward.envs' has no attribute {name!r}")
