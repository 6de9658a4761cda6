"""The :class:`EnvSpec` data class: what the toolkit needs to know about one environment.

Everything that used to be CartPole's constant reads its environment's spec: the expression
language's variables, the canonical-key probe box and the fitness's domain box, the action count
and observation size of the trainers, the unshaped performance measure and its success
threshold, the manual shaping baseline and the per-environment training settings. The built-in
specs are in :mod:`symreward.envs.builtin`, the name resolver in :mod:`symreward.envs.spec`.

Importing this module is cheap (no torch, no gymnasium); :meth:`EnvSpec.make_params` and
:meth:`EnvSpec.make_env` import the batched environment on first use.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

__all__ = ["EnvSpec", "MEASURES"]

#: The unshaped performance measures: episode length (CartPole, 1 per step) or episode return.
MEASURES: tuple[str, ...] = ("length", "return")


@dataclass(frozen=True)
class EnvSpec:
    """What the toolkit needs to know about one environment (all fields plain data).

    Attributes:
        name: canonical name (``"CartPole"``, ``"MountainCar-v0"``, ``"Acrobot-v1"``): what
            :func:`symreward.envs.resolve_env` returns and the store's ``env`` column holds.
        gym_id: gymnasium id of the environment the batched one reproduces.
        variables: expression-language names of the observation columns, in order.
        obs_low, obs_high: the box of the fitness's domain / constant penalty states, one bound
            per variable.
        probe_low, probe_high: the box of the canonical-key probe states.
        num_actions: discrete actions ``0 .. num_actions - 1``.
        noise_dim: uniforms one reset takes (the batched env's ``NOISE_DIM``).
        episode_limit: truncation length (gymnasium's ``max_episode_steps``).
        measure: ``"length"`` or ``"return"``, the unshaped performance measure.
        threshold: gymnasium's ``reward_threshold``, compared with that measure.
        step_reward, terminal_reward: the unshaped reward of a step that did not / did
            terminate the episode (gymnasium's; all three rewards are of this form).
        worst_return: the measure of an episode that never succeeds (-episode_limit for the
            sparse tasks): what the learning curve holds before the first episode ends.
        manual_shaping: the manual baseline, in the expression language (prefix form).
        manual_source: where the baseline comes from.
        variants: names of the physical variants (CartPole's transfer variants; none elsewhere).
        params_class: ``"module:Class"`` of the physical parameters.
        env_class: ``"module:Class"`` of the batched environment.
        training_layer: the per-environment training settings (a config layer of dotted keys,
            applied right after the defaults; empty for CartPole).
        training_source: where those settings come from.
        fitness_budgets: per algorithm, the fitness run's budget (a config layer of dotted
            keys, ``training.phases`` and for DQN ``training.dqn_phase_steps``), applied after
            ``training_layer`` for the algorithm the config chooses; chosen by measurement
            (``artifacts/signal_budgets.py``: the smallest budget at which the fitness tells the
            manual baseline from no shaping), stated in ``fitness_source``. Empty: the
            defaults' 50 phases.
        env_rewards: the unshaped reward is the environment's own per step (the trainers read
            ``StepResult.reward``), not a function of termination (:meth:`reward`); True for
            the gymnasium adapter (:mod:`symreward.envs.adapter`).
        params_args: keyword arguments of ``params_class`` in :meth:`make_params`.
        gymnasium_version: the gymnasium version an adapted environment comes from (recorded;
            "" for the built-in environments, which are gymnasium-exact by their tests).
        gym_api_id: gymnasium id of this package's own front end of the environment, which
            takes the physical parameters (:meth:`make_params`' ``as_dict()``) as keyword
            arguments (registered by :mod:`symreward.envs.registration`); "" where there is none
            and the environment is gymnasium's ``gym_id`` with its own physics.
        legacy_default: True only for the environment that stores, batch tasks and arguments
            naming no environment mean: the one whose records were written before environments
            were data (CartPole's). Its records keep naming none, so they stay what they were
            (:meth:`stored_record`, :meth:`stored_name`).
    """

    name: str
    gym_id: str
    variables: tuple[str, ...]
    obs_low: tuple[float, ...]
    obs_high: tuple[float, ...]
    probe_low: tuple[float, ...]
    probe_high: tuple[float, ...]
    num_actions: int
    noise_dim: int
    episode_limit: int
    measure: str
    threshold: float
    step_reward: float
    terminal_reward: float
    worst_return: float
    manual_shaping: str
    manual_source: str
    params_class: str
    env_class: str
    variants: tuple[str, ...] = ()
    training_layer: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}),
                                              hash=False)
    training_source: str = ""
    fitness_budgets: Mapping[str, Mapping[str, Any]] = field(
        default_factory=lambda: MappingProxyType({}), hash=False)
    fitness_source: str = ""
    env_rewards: bool = False
    params_args: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}),
                                           hash=False)
    gymnasium_version: str = ""
    gym_api_id: str = ""
    legacy_default: bool = False

    def __post_init__(self) -> None:
        n = len(self.variables)
        for box in ("obs_low", "obs_high", "probe_low", "probe_high"):
            if len(getattr(self, box)) != n:
                raise ValueError(f"EnvSpec {self.name}: {box} needs {n} entries")
        if any(not lo < hi for lo, hi in zip(self.obs_low, self.obs_high)):
            raise ValueError(f"EnvSpec {self.name}: obs_low must be < obs_high")
        if any(not lo < hi for lo, hi in zip(self.probe_low, self.probe_high)):
            raise ValueError(f"EnvSpec {self.name}: probe_low must be < probe_high")
        if self.measure not in MEASURES:
            raise ValueError(f"EnvSpec {self.name}: measure must be one of {MEASURES}")
        if self.num_actions < 2:
            raise ValueError(f"EnvSpec {self.name}: needs at least 2 actions")

    @property
    def obs_dim(self) -> int:
        """Observation size (= number of variables)."""
        return len(self.variables)

    @property
    def is_cartpole(self) -> bool:
        """True for CartPole (and its variants)."""
        return self.name == "CartPole"

    def record(self) -> dict[str, Any]:
        """The JSON-ready record of this spec that every stored run keeps (``env_spec``)."""
        out = {"id": self.gym_id, "variables": list(self.variables),
               "low": list(self.obs_low), "high": list(self.obs_high),
               "actions": self.num_actions, "measure": self.measure,
               "threshold": self.threshold, "episode_limit": self.episode_limit}
        if self.gymnasium_version:  # the adapter's: which gymnasium the env comes from
            out["gymnasium"] = self.gymnasium_version
        return out

    def stored_record(self) -> dict[str, Any] | None:
        """The ``env_spec`` a stored run or arm of this environment keeps: :meth:`record`, or
        None for the :attr:`legacy_default` environment, whose records predate specs and name
        none (so its stored JSON and resume comparisons stay what they were)."""
        return None if self.legacy_default else self.record()

    def stored_name(self) -> str | None:
        """The environment name a record of this environment (a batch task, a provenance
        entry) carries: :attr:`name`, or None for the :attr:`legacy_default` environment, which
        a record naming none means."""
        return None if self.legacy_default else self.name

    def make_params(self, variant: str | None = None) -> Any:
        """The physical parameters of ``variant`` (None: the default ones)."""
        if self.is_cartpole:
            from symreward.envs.params import BASE_VARIANT, VARIANTS

            return VARIANTS[variant or BASE_VARIANT]
        if variant not in (None, self.name):
            raise ValueError(f"{self.name} has no variants, got {variant!r}")
        return _load(self.params_class)(**self.params_args)

    def make_env(self, params: Sequence[Any], *, device: Any = "cpu") -> Any:
        """The batched environment of ``params`` (one per env), on ``device``."""
        return _load(self.env_class)(list(params), device=device)

    def reward(self, terminated: Any) -> Any:
        """Unshaped rewards (same shape, float32) of steps with the bool tensor ``terminated``."""
        import torch

        if self.env_rewards:
            raise ValueError(f"{self.name}: the unshaped reward is the environment's own "
                             "(StepResult.reward), not a function of termination")
        if self.step_reward == self.terminal_reward:
            return torch.full(terminated.shape, self.step_reward, dtype=torch.float32,
                              device=terminated.device)
        return torch.where(terminated, self.terminal_reward, self.step_reward).to(torch.float32)


def _load(path: str) -> Any:
    import importlib

    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)
