"""symreward: reward shaping discovered by genetic programming.

Importing the package registers the batched CartPole and its variants with gymnasium
(``symreward/CartPole-v1``, ``symreward/CartPole-<Variant>-v1``).
"""

from __future__ import annotations

__version__ = "0.1.0"

from symreward.envs.registration import register_gymnasium_envs as _register_gymnasium_envs

_register_gymnasium_envs()
