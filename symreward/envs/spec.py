"""Environments as data: one frozen :class:`EnvSpec` per supported environment.

Everything that used to be CartPole's constant reads its environment's spec: the expression
language's variables, the canonical-key probe box and the fitness's domain box, the action count
and observation size of the trainers, the unshaped performance measure and its success
threshold, the manual shaping baseline and the per-environment training settings.

Importing this module is cheap (no torch, no gymnasium); :meth:`EnvSpec.make_params` and
:meth:`EnvSpec.make_env` import the batched environment on first use.

Variables (the expression language's names, in observation order):

* ``CartPole-v1``: ``x, v, theta, omega`` (cart position, cart velocity, pole angle, pole
  angular velocity), as before.
* ``MountainCar-v0``: ``position, velocity``.
* ``Acrobot-v1``: ``cos1, sin1, cos2, sin2, omega1, omega2`` (cos/sin of the two joint angles,
  then the two angular velocities), gymnasium's observation order.

Ranges are gymnasium's documented observation bounds (``observation_space``) where they are
finite; CartPole's velocities are unbounded there, so its box keeps the +-3.0 / +-3.5 the fitness
has always used, and its canonical-key probe box stays :data:`symreward.canonical.PROBE_LOW` /
``PROBE_HIGH``.

Any other gymnasium id with a 1-D Box observation and a Discrete action space (and ``gym:<id>``
for any id, the built-in ones included) has a spec built from the environment by
:func:`symreward.envs.adapter.gym_spec` (variables ``o0 .. o{N-1}``, or a run config's
``env_variables``; named ``gym:<id>``), which
:func:`env_spec` returns; such specs are not in :data:`ENV_SPECS`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

__all__ = ["EnvSpec", "ENV_SPECS", "CARTPOLE", "MOUNTAINCAR", "ACROBOT", "env_spec",
           "builtin_spec", "spec_from_record", "register_stored_spec", "stored_spec",
           "spec_of_params", "MEASURES"]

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
        env_rewards: the unshaped reward is the environment's own per step (the trainers read
            ``StepResult.reward``), not a function of termination (:meth:`reward`); True for
            the gymnasium adapter (:mod:`symreward.envs.adapter`).
        params_args: keyword arguments of ``params_class`` in :meth:`make_params`.
        gymnasium_version: the gymnasium version an adapted environment comes from (recorded;
            "" for the built-in environments, which are gymnasium-exact by their tests).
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
    env_rewards: bool = False
    params_args: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}),
                                           hash=False)
    gymnasium_version: str = ""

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


_CARTPOLE_VARIANTS = ("CartPole", "ShortPole", "LongPole", "HeavyPole", "LightPole", "HeavyCart",
                      "LowGravity", "HighGravity")

CARTPOLE = EnvSpec(
    name="CartPole", gym_id="CartPole-v1", variables=("x", "v", "theta", "omega"),
    obs_low=(-4.8, -3.0, -0.418, -3.5), obs_high=(4.8, 3.0, 0.418, 3.5),
    probe_low=(-2.4, -2.5, -0.2095, -3.0), probe_high=(2.4, 2.5, 0.2095, 3.0),
    num_actions=2, noise_dim=4, episode_limit=500, measure="length", threshold=475.0,
    step_reward=1.0, terminal_reward=1.0, worst_return=0.0,
    manual_shaping="sub(1, div(add(abs(div(theta, 0.2095)), abs(div(x, 2.4))), 2))",
    manual_source="the thesis's manual shaping (section 5.2.2): 1 - (|theta|/0.2095 + |x|/2.4)/2",
    params_class="symreward.envs.params:CartPoleParams",
    env_class="symreward.envs.cartpole:BatchedCartPole",
    variants=_CARTPOLE_VARIANTS,
)

#: RL Baselines3 Zoo, ``hyperparams/ppo.yml`` and ``hyperparams/dqn.yml`` (DLR-RM/rl-baselines3-
#: zoo), entry ``MountainCar-v0``. PPO: n_envs 16, n_steps 16, gae_lambda 0.98, gamma 0.99,
#: n_epochs 4, ent_coef 0.0, SB3 defaults elsewhere (learning_rate 3e-4 constant, batch_size 64
#: -> 16*16/64 = 4 minibatches, clip_range 0.2, vf_coef 0.5, max_grad_norm 0.5); ``normalize:
#: true`` (VecNormalize of the observations) has no counterpart here. DQN: learning_rate 4e-3,
#: batch_size 128, buffer_size 10000, learning_starts 1000, gamma 0.98, target_update_interval
#: 600 env steps (= 37.5 trains at train_freq 16; 38 trains here, ours count trains),
#: train_freq 16, exploration_fraction 0.2, exploration_final_eps 0.07, net_arch [256, 256];
#: gradient_steps 8 has no counterpart (one gradient step per train here).
_MOUNTAINCAR_LAYER = MappingProxyType({
    "training.ppo.num_envs": 16, "training.ppo.num_steps": 16, "training.ppo.num_minibatches": 4,
    "training.ppo.update_epochs": 4, "training.ppo.gamma": 0.99, "training.ppo.gae_lambda": 0.98,
    "training.ppo.ent_coef": 0.0, "training.ppo.learning_rate": 3e-4,
    "training.ppo.anneal_lr": False, "training.ppo.clip_coef": 0.2, "training.ppo.vf_coef": 0.5,
    "training.ppo.max_grad_norm": 0.5,
    "training.dqn.learning_rate": 4e-3, "training.dqn.batch_size": 128,
    "training.dqn.buffer_size": 10_000, "training.dqn.learning_starts": 1000,
    "training.dqn.gamma": 0.98, "training.dqn.target_network_frequency": 38,
    "training.dqn.train_frequency": 16, "training.dqn.exploration_fraction": 0.2,
    "training.dqn.end_e": 0.07, "training.dqn.hidden": [256, 256],
})

#: RL Baselines3 Zoo, ``hyperparams/ppo.yml`` and ``hyperparams/dqn.yml``, entry ``Acrobot-v1``.
#: PPO: n_envs 16, n_steps 256, gae_lambda 0.94, gamma 0.99, n_epochs 4, ent_coef 0.0, SB3
#: defaults elsewhere (learning_rate 3e-4 constant, batch_size 64 -> 16*256/64 = 64
#: minibatches, clip_range 0.2, vf_coef 0.5, max_grad_norm 0.5); ``normalize: true``
#: (VecNormalize) has no counterpart. DQN: learning_rate 6.3e-4, batch_size 128, buffer_size
#: 50000, learning_starts 0, gamma 0.99, target_update_interval 250 env steps (= 62.5 trains at
#: train_freq 4; 63 here), train_freq 4, exploration_fraction 0.12, exploration_final_eps 0.1,
#: net_arch [256, 256]; gradient_steps -1 (as many as env steps) has no counterpart.
_ACROBOT_LAYER = MappingProxyType({
    "training.ppo.num_envs": 16, "training.ppo.num_steps": 256,
    "training.ppo.num_minibatches": 64, "training.ppo.update_epochs": 4,
    "training.ppo.gamma": 0.99, "training.ppo.gae_lambda": 0.94, "training.ppo.ent_coef": 0.0,
    "training.ppo.learning_rate": 3e-4, "training.ppo.anneal_lr": False,
    "training.ppo.clip_coef": 0.2, "training.ppo.vf_coef": 0.5, "training.ppo.max_grad_norm": 0.5,
    "training.dqn.learning_rate": 6.3e-4, "training.dqn.batch_size": 128,
    "training.dqn.buffer_size": 50_000, "training.dqn.learning_starts": 0,
    "training.dqn.gamma": 0.99, "training.dqn.target_network_frequency": 63,
    "training.dqn.train_frequency": 4, "training.dqn.exploration_fraction": 0.12,
    "training.dqn.end_e": 0.1, "training.dqn.hidden": [256, 256],
})

_ZOO = ("RL Baselines3 Zoo (DLR-RM/rl-baselines3-zoo) hyperparams/ppo.yml and "
        "hyperparams/dqn.yml, entry {}; VecNormalize and gradient_steps have no counterpart")

MOUNTAINCAR = EnvSpec(
    name="MountainCar-v0", gym_id="MountainCar-v0", variables=("position", "velocity"),
    obs_low=(-1.2, -0.07), obs_high=(0.6, 0.07),
    probe_low=(-1.2, -0.07), probe_high=(0.6, 0.07),
    num_actions=3, noise_dim=1, episode_limit=200, measure="return", threshold=-110.0,
    step_reward=-1.0, terminal_reward=-1.0, worst_return=-200.0,
    # (kinetic energy / its maximum + progress along the track) / 2, in [0, 1]
    manual_shaping=("div(add(mul(div(velocity, 0.07), div(velocity, 0.07)), "
                    "div(add(position, 1.2), 1.8)), 2)"),
    manual_source=(
        "mechanical-energy potential for MountainCar (potential-based shaping: Ng, Harada & "
        "Russell 1999): kinetic energy v^2 normalised by gymnasium's max_speed 0.07, plus the "
        "height term; gymnasium's hill height 0.45*sin(3x)+0.55 needs sin, which the "
        "expression language lacks, so the height is stood in for by the normalised position "
        "(x + 1.2)/1.8, which increases with the height on the goal's slope (x > -pi/6)"),
    params_class="symreward.envs.mountaincar:MountainCarParams",
    env_class="symreward.envs.mountaincar:BatchedMountainCar",
    training_layer=_MOUNTAINCAR_LAYER, training_source=_ZOO.format("MountainCar-v0"),
)

_PI = math.pi
ACROBOT = EnvSpec(
    name="Acrobot-v1", gym_id="Acrobot-v1",
    variables=("cos1", "sin1", "cos2", "sin2", "omega1", "omega2"),
    obs_low=(-1.0, -1.0, -1.0, -1.0, -4 * _PI, -9 * _PI),
    obs_high=(1.0, 1.0, 1.0, 1.0, 4 * _PI, 9 * _PI),
    probe_low=(-1.0, -1.0, -1.0, -1.0, -4 * _PI, -9 * _PI),
    probe_high=(1.0, 1.0, 1.0, 1.0, 4 * _PI, 9 * _PI),
    num_actions=3, noise_dim=4, episode_limit=500, measure="return", threshold=-100.0,
    step_reward=-1.0, terminal_reward=0.0, worst_return=-500.0,
    # tip height h = -cos(t1) - cos(t1 + t2) = sin1*sin2 - cos1 - cos1*cos2, in [-2, 2] -> (h+2)/4
    manual_shaping="div(add(sub(sub(mul(sin1, sin2), cos1), mul(cos1, cos2)), 2), 4)",
    manual_source=(
        "tip height -cos(t1) - cos(t1 + t2) (gymnasium's Acrobot termination test, Sutton & "
        "Barto 1998 section 11.3), written with the observation's cos/sin terms and scaled "
        "from [-2, 2] to [0, 1]"),
    params_class="symreward.envs.acrobot:AcrobotParams",
    env_class="symreward.envs.acrobot:BatchedAcrobot",
    training_layer=_ACROBOT_LAYER, training_source=_ZOO.format("Acrobot-v1"),
)

ENV_SPECS: Mapping[str, EnvSpec] = MappingProxyType(
    {s.name: s for s in (CARTPOLE, MOUNTAINCAR, ACROBOT)})

_ALIASES = {"mountaincar": MOUNTAINCAR, "mountaincar-v0": MOUNTAINCAR,
            "acrobot": ACROBOT, "acrobot-v1": ACROBOT}


def builtin_spec(name: object) -> EnvSpec | None:
    """The built-in spec of ``name`` (the spellings :func:`env_spec` accepts for CartPole and
    its variants, MountainCar and Acrobot), or None; never imports gymnasium or any module."""
    if not isinstance(name, str):
        return None
    key = name.strip().lower().removeprefix("symreward/")
    if key in _ALIASES:
        return _ALIASES[key]
    from symreward.envs.params import resolve_env_cartpole

    try:
        resolve_env_cartpole(name)
    except ValueError:
        return None
    return CARTPOLE


#: data-only specs of adapted environments read back from stores (:func:`register_stored_spec`)
_STORED: dict[str, EnvSpec] = {}


def spec_from_record(name: str, record: Mapping[str, Any]) -> EnvSpec:
    """A data-only spec of an adapted environment, built from a stored ``env_spec`` record
    (:meth:`EnvSpec.record`: id, variables, low, high, actions, measure, threshold,
    episode_limit, gymnasium) and named ``name`` (the run's spec name). Never imports gymnasium
    or the environment's module: a store's contents are data. The box serves as variable box
    and probe box (as the adapter's own spec does); ``worst_return`` is not recorded and is
    taken as ``-episode_limit`` (the analysis's floor for runs with no curve).

    Raises:
        ValueError: a record that is not such an object (one line).
    """
    try:
        variables = tuple(str(v) for v in record["variables"])
        low = tuple(float(v) for v in record["low"])
        high = tuple(float(v) for v in record["high"])
        limit = int(record["episode_limit"])
        gym_id = str(record["id"])
        return EnvSpec(
            name=name, gym_id=gym_id, variables=variables, obs_low=low, obs_high=high,
            probe_low=low, probe_high=high, num_actions=int(record["actions"]), noise_dim=1,
            episode_limit=limit, measure=str(record["measure"]),
            threshold=float(record["threshold"]), step_reward=0.0, terminal_reward=0.0,
            worst_return=-float(limit), manual_shaping="", manual_source="",
            params_class="symreward.envs.adapter:GymEnvParams",
            env_class="symreward.envs.adapter:BatchedGymEnv", env_rewards=True,
            params_args={"gym_id": gym_id},
            gymnasium_version=str(record.get("gymnasium", "")))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"environment {name!r}: stored env_spec is not a spec record "
                         f"({type(exc).__name__}: {exc})") from None


def register_stored_spec(spec: EnvSpec) -> EnvSpec:
    """Make the data-only ``spec`` (:func:`spec_from_record`) what :func:`env_spec` returns for
    its name in this process (so expressions of a stored adapted run parse and probe without
    gymnasium); returns the registered spec.

    Raises:
        ValueError: the name is built in, or registered already with another record.
    """
    if builtin_spec(spec.name) is not None:
        raise ValueError(f"environment {spec.name!r} is built in; its record is not data")
    known = _STORED.setdefault(spec.name, spec)
    if known.record() != spec.record():
        raise ValueError(f"environment {spec.name!r}: stored runs record different specs "
                         f"({known.record()} and {spec.record()})")
    return known


def stored_spec(name: str) -> EnvSpec | None:
    """The data-only spec registered for ``name`` (:func:`register_stored_spec`), or None."""
    return _STORED.get(name)


def env_spec(name: str) -> EnvSpec:
    """The spec of an environment name: ``MountainCar-v0`` / ``MountainCar``, ``Acrobot-v1`` /
    ``Acrobot`` (case-insensitive, optional ``symreward/`` prefix), or any CartPole spelling
    :func:`symreward.envs.resolve_env` accepts (variants included); else the data-only spec a
    stored run (or a config's ``env_variables``) registered under that name or its id
    (:func:`register_stored_spec`); else any id registered
    with gymnasium, or ``gym:<id>`` (also for the built-in ids), through the generic adapter
    (:func:`symreward.envs.adapter.gym_spec`, imports gymnasium).

    Raises:
        ValueError: unknown name (one line with the closest known or registered name), or an
            environment the adapter cannot take (missing dependency, unsupported spaces).
    """
    builtin = builtin_spec(name)
    if builtin is not None:
        return builtin
    if isinstance(name, str):
        if name.strip() in _STORED:
            return _STORED[name.strip()]
        from symreward.envs.adapter import GYM_PREFIX, gym_spec, registered_id

        text = name.strip()
        gym_id = (text.removeprefix(GYM_PREFIX) if text.startswith(GYM_PREFIX)
                  else registered_id(text))
        if gym_id is not None:  # a registered spec of its name (renamed variables) first
            return _STORED.get(GYM_PREFIX + gym_id) or gym_spec(gym_id)
    raise ValueError(unknown_env_message(name))


def unknown_env_message(name: object) -> str:
    """One line: the unknown name, the closest known one (gymnasium's registered ids where no
    built-in name is close), and the known environments."""
    from symreward.envs.params import _did_you_mean, _unknown_message

    text = name if isinstance(name, str) else repr(name)
    message = _unknown_message(text)
    if isinstance(name, str) and not _did_you_mean(name):
        import difflib

        import gymnasium

        close = difflib.get_close_matches(name.strip(), list(gymnasium.registry), n=1, cutoff=0.6)
        if close:
            message = message.replace(f"{text!r};", f"{text!r} (did you mean {close[0]!r}?);", 1)
    return message + ", or a gymnasium id"


def spec_of_params(params: Any) -> EnvSpec:
    """The spec whose ``params_class`` ``params`` is an instance of (by class name)."""
    cls = type(params)
    path = f"{cls.__module__}:{cls.__qualname__}"
    if path == "symreward.envs.adapter:GymEnvParams":
        from symreward.envs.adapter import gym_spec

        return gym_spec(params.gym_id)
    for spec in ENV_SPECS.values():
        if spec.params_class == path:
            return spec
    raise TypeError(f"no environment spec for parameters of type {cls.__name__}")
