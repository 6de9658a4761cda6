"""The built-in environments as data: the :class:`~symreward.envs.envspec.EnvSpec` of CartPole
(and its variants), MountainCar-v0 and Acrobot-v1, and :func:`builtin_spec`, their names.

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

Importing this module is cheap (no torch, no gymnasium).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

from symreward.envs.envspec import EnvSpec
from symreward.envs.params import BASE_VARIANT, resolve_env_cartpole, variant_env_id

__all__ = ["CARTPOLE", "MOUNTAINCAR", "ACROBOT", "ENV_SPECS", "builtin_spec"]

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
    gym_api_id=variant_env_id(BASE_VARIANT),  # symreward/CartPole-v1, any CartPoleParams
    legacy_default=True,  # stores from before environments were data: no env name means it
)

#: RL Baselines3 Zoo, ``hyperparams/ppo.yml`` and ``hyperparams/dqn.yml`` (DLR-RM/rl-baselines3-
#: zoo), entry ``MountainCar-v0``. PPO: n_envs 16, n_steps 16, gae_lambda 0.98, gamma 0.99,
#: n_epochs 4, ent_coef 0.0, SB3 defaults elsewhere (learning_rate 3e-4 constant, batch_size 64
#: -> 16*16/64 = 4 minibatches, clip_range 0.2, vf_coef 0.5, max_grad_norm 0.5), ``normalize:
#: true`` (VecNormalize of observations and rewards, gamma 0.99: normalize_obs and
#: normalize_reward). DQN: learning_rate 4e-3, batch_size 128, buffer_size 10000,
#: learning_starts 1000, gamma 0.98, target_update_interval 600 env steps (= 37.5 trains at
#: train_freq 16; 38 trains here, ours count trains), train_freq 16, gradient_steps 8,
#: exploration_fraction 0.2, exploration_final_eps 0.07, net_arch [256, 256].
#: tests/test_envs_zoo_layers.py compares these with the Zoo's files. Not carried: SB3's DQN
#: loss and clipping (smooth L1, norm 10; ``training.dqn.td_loss``, ``max_grad_norm``): with
#: them our DQN here scores as SB3's own does, without them better (artifacts/zoo/sb3.md).
_MOUNTAINCAR_LAYER = MappingProxyType({
    "training.ppo.num_envs": 16, "training.ppo.num_steps": 16, "training.ppo.num_minibatches": 4,
    "training.ppo.update_epochs": 4, "training.ppo.gamma": 0.99, "training.ppo.gae_lambda": 0.98,
    "training.ppo.ent_coef": 0.0, "training.ppo.learning_rate": 3e-4,
    "training.ppo.anneal_lr": False, "training.ppo.clip_coef": 0.2, "training.ppo.vf_coef": 0.5,
    "training.ppo.max_grad_norm": 0.5, "training.ppo.normalize_obs": True,
    "training.ppo.normalize_reward": True,
    "training.dqn.learning_rate": 4e-3, "training.dqn.batch_size": 128,
    "training.dqn.buffer_size": 10_000, "training.dqn.learning_starts": 1000,
    "training.dqn.gamma": 0.98, "training.dqn.target_network_frequency": 38,
    "training.dqn.train_frequency": 16, "training.dqn.gradient_steps": 8,
    "training.dqn.exploration_fraction": 0.2,
    "training.dqn.end_e": 0.07, "training.dqn.hidden": [256, 256],
})

#: RL Baselines3 Zoo, ``hyperparams/ppo.yml`` and ``hyperparams/dqn.yml``, entry ``Acrobot-v1``.
#: PPO: n_envs 16, n_steps 256, gae_lambda 0.94, gamma 0.99, n_epochs 4, ent_coef 0.0, SB3
#: defaults elsewhere (learning_rate 3e-4 constant, batch_size 64 -> 16*256/64 = 64
#: minibatches, clip_range 0.2, vf_coef 0.5, max_grad_norm 0.5), ``normalize: true``
#: (VecNormalize of observations and rewards). DQN: learning_rate 6.3e-4, batch_size 128,
#: buffer_size 50000, learning_starts 0, gamma 0.99, target_update_interval 250 env steps
#: (= 62.5 trains at train_freq 4; 63 here), train_freq 4, gradient_steps -1 (SB3: as many as
#: the env steps of the rollout, train_freq x n_envs 1 = 4), exploration_fraction 0.12,
#: exploration_final_eps 0.1, net_arch [256, 256].
_ACROBOT_LAYER = MappingProxyType({
    "training.ppo.num_envs": 16, "training.ppo.num_steps": 256,
    "training.ppo.num_minibatches": 64, "training.ppo.update_epochs": 4,
    "training.ppo.gamma": 0.99, "training.ppo.gae_lambda": 0.94, "training.ppo.ent_coef": 0.0,
    "training.ppo.learning_rate": 3e-4, "training.ppo.anneal_lr": False,
    "training.ppo.clip_coef": 0.2, "training.ppo.vf_coef": 0.5, "training.ppo.max_grad_norm": 0.5,
    "training.ppo.normalize_obs": True, "training.ppo.normalize_reward": True,
    "training.dqn.learning_rate": 6.3e-4, "training.dqn.batch_size": 128,
    "training.dqn.buffer_size": 50_000, "training.dqn.learning_starts": 0,
    "training.dqn.gamma": 0.99, "training.dqn.target_network_frequency": 63,
    "training.dqn.train_frequency": 4, "training.dqn.gradient_steps": 4,
    "training.dqn.exploration_fraction": 0.12,
    "training.dqn.end_e": 0.1, "training.dqn.hidden": [256, 256],
})

_ZOO = ("RL Baselines3 Zoo (DLR-RM/rl-baselines3-zoo) hyperparams/ppo.yml and "
        "hyperparams/dqn.yml, entry {}")

#: Measured by artifacts/signal_budgets.py (artifacts/signal_budgets/budgets.md: no shaping
#: and the manual baseline trained for the whole final budget on 5 shared seeds, every
#: doubling of the phases read off those trainings): the smallest budget at which the paired
#: difference of their curve scores is more than two standard errors from 0. A DQN phase is
#: the PPO rollout's length (MountainCar 16 x 16 = 256 steps, Acrobot 16 x 256 = 4,096).
_BUDGETS_SOURCE = ("artifacts/signal_budgets.py, 5 seeds per arm: the smallest doubling of "
                   "the phases at which the fitness tells the manual baseline from no shaping")
#: MountainCar: DQN at 128 phases (32,768 steps; at 100 both arms sat at the floor on most
#: seeds); PPO (normalised) leaves the floor by 64 phases but tells the two apart only once,
#: at 1,024 phases, and not at 2,048 or at the final budget: the manual function barely
#: changes PPO there, so its budget stays the 100 phases (25,600 steps) experiment D used.
_MOUNTAINCAR_BUDGETS = MappingProxyType({
    "ppo": MappingProxyType({"training.phases": 100}),
    "dqn": MappingProxyType({"training.phases": 128, "training.dqn_phase_steps": 256}),
})
#: Acrobot: PPO at 16 phases (65,536 steps; at D's earlier 6 phases 2 of 5 seeds of each arm
#: sat at the floor and the difference was within its error). DQN tells the two apart from the
#: first phase on (4,096 steps: manual - none 72, SE 6; at 6 phases 347, SE 28); it keeps D's 6
#: phases (24,576 steps), so its fitness still reads a learning curve (forgetting and
#: volatility need more than one phase).
_ACROBOT_BUDGETS = MappingProxyType({
    "ppo": MappingProxyType({"training.phases": 16}),
    "dqn": MappingProxyType({"training.phases": 6, "training.dqn_phase_steps": 4096}),
})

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
    fitness_budgets=_MOUNTAINCAR_BUDGETS, fitness_source=_BUDGETS_SOURCE,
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
    fitness_budgets=_ACROBOT_BUDGETS, fitness_source=_BUDGETS_SOURCE,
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
    try:
        resolve_env_cartpole(name)
    except ValueError:
        return None
    return CARTPOLE
