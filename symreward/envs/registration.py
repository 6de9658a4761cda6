"""Register the batched CartPole and its variants with gymnasium.

Ids: ``symreward/CartPole-v1`` (base) and ``symreward/CartPole-<Variant>-v1`` for every
variant in :data:`symreward.envs.params.VARIANTS`. Entry points are strings, so torch is imported
only when an environment is made. Registering again (second import, ``importlib.reload``) is a
no-op and emits no warning.

gymnasium 1.x dropped the plugin entry points of 0.x (the ``gymnasium.envs`` group), so nothing
registers these ids before ``symreward`` is imported; ``gymnasium.make`` imports it when the id
names the module: ``gymnasium.make("symreward:symreward/CartPole-v1")``.
"""

from __future__ import annotations

from symreward.envs.params import VARIANTS, variant_env_id

__all__ = ["ENTRY_POINT", "VECTOR_ENTRY_POINT", "register_gymnasium_envs", "registered_env_ids"]

ENTRY_POINT = "symreward.envs.gym_api:CartPoleEnv"
VECTOR_ENTRY_POINT = "symreward.envs.gym_api:CartPoleVectorEnv"
_MAX_EPISODE_STEPS = 500
_REWARD_THRESHOLD = 475.0  # gymnasium's CartPole-v1 value


def registered_env_ids() -> tuple[str, ...]:
    """The gymnasium ids this package registers, base first."""
    return tuple(variant_env_id(variant) for variant in VARIANTS)


def register_gymnasium_envs() -> None:
    """Register every variant with gymnasium (idempotent)."""
    import gymnasium

    for variant, params in VARIANTS.items():
        env_id = variant_env_id(variant)
        kwargs = params.as_dict()
        existing = gymnasium.registry.get(env_id)
        if existing is not None:
            if (
                existing.entry_point == ENTRY_POINT
                and existing.vector_entry_point == VECTOR_ENTRY_POINT
                and existing.kwargs == kwargs
                and existing.max_episode_steps == _MAX_EPISODE_STEPS
            ):
                continue
            # a stale spec (older version of this package in the same process): replace quietly
            del gymnasium.registry[env_id]
        gymnasium.register(
            id=env_id,
            entry_point=ENTRY_POINT,
            vector_entry_point=VECTOR_ENTRY_POINT,
            max_episode_steps=_MAX_EPISODE_STEPS,
            reward_threshold=_REWARD_THRESHOLD,
            kwargs=kwargs,
        )
