"""What a run asks of this machine, checked before anything is written or started.

* **Device.** ``training.device`` is ``cpu``, ``cuda`` or ``cuda:N``, and a CUDA device must
  exist in this torch build and machine.
* **Workers.** The local worker processes (``processes``, or a local Ray) are at most the usable
  CPUs (this process's affinity mask): more only compete for the same cores, and each holds its
  own torch. ``training.workers_force`` (``evolve --force-workers``) allows more.
* **Memory.** :func:`estimate_memory` adds up what the run holds at once and
  :func:`check_memory` refuses a run whose estimate exceeds ``MemAvailable`` in
  ``/proc/meminfo`` (no check where that file does not exist).

The memory estimate is deliberately simple and errs high. Measured here (torch 2.13 CPU,
``ru_maxrss``): a process with torch and the trainer imported holds about 228 MB; each agent of
a training batch adds 0.75-1.2 MB at the default sizes (networks, Adam state, rollout,
activations), plus 44 bytes per DQN replay transition. The estimate is

    processes x 240 MiB + agents training at once x (1 MiB + 32 B x network parameters
                                                      + 128 B x PPO rollout steps
                                                      + 4 B x (2 D + 3) x DQN buffer_size
                                                      + the sizes of one training)

where the network parameters count the environment's observation size D and action count
(:class:`symreward.envs.spec.EnvSpec`; CartPole: D = 4, 2 actions, 44 B per transition), the
processes are the driver plus its local workers, and the agents training at once
are ``min(population, max_batch)`` in-process, ``min(population, workers x max_batch)`` over
local workers, none on a Ray cluster elsewhere. The sizes of one training
(:func:`training_bytes`, N env steps) add per agent

    16 B x hidden units x minibatch rows (PPO: 2 networks; DQN: batch_size rows, online and
    target network, plus each row) + 128 B x DQN rollout steps (num_envs x train_frequency)
    + 16 B x updates (PPO) or trains (DQN) + 24 B x N / 4 (finished episodes)
    + with evaluation: episodes x (512 B + 16 B x (N / eval_every + 1))

The defaults (PPO, in-process) come to 0.36 GiB; the thesis's 500 x 15 with ``--backend
processes`` on 16 CPUs to 5.0 GiB (PPO) and 5.2 GiB (DQN). ``symreward train`` (and
``symreward.train``) check one process training all its seeds at once
(:func:`check_training_memory`): the default 20 seeds x 500,000 steps come to 0.33 GiB (PPO)
and 0.35 GiB (DQN), 4,096 seeds (the most it takes) to 19 GiB and 24 GiB.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from symreward.backends import usable_cpus
from symreward.config import ConfigError

__all__ = [
    "PROCESS_BYTES",
    "AGENT_BYTES",
    "MemoryEstimate",
    "estimate_memory",
    "training_bytes",
    "estimate_training_memory",
    "check_training_memory",
    "available_memory",
    "local_workers",
    "check_device",
    "check_workers",
    "check_memory",
    "check_resources",
]

PROCESS_BYTES: int = 240 * 2**20
"""One Python process with torch and the trainer imported (measured: about 228 MB)."""
AGENT_BYTES: int = 2**20
"""One agent of a batch at the default sizes (measured: 0.75-1.2 MB)."""
PARAM_BYTES: int = 32
"""Per network parameter: fp32 weights, gradients, two Adam moments and bf16 copies."""
ROLLOUT_STEP_BYTES: int = 128
"""Per PPO rollout step (one env): observation, logits, action, value, advantage, return."""
REPLAY_ROW_BYTES: int = 44
"""Per DQN replay transition of CartPole: 11 float32 (``symreward.rl.dqn.ROW``); an observation
of D values makes rows of 2 D + 3 float32 (:func:`replay_row_bytes`)."""
OBS_DIM: int = 4
"""CartPole's observation (x, v, theta, omega), the default input size of the networks."""
ACTIVATION_BYTES: int = 16
"""Per hidden unit per minibatch row: fp32 pre- and post-activation, its gradient, a bf16 copy."""
RECORD_BYTES: int = 16
"""Per PPO update or DQN train of an agent: two float32 loss records and the int64 step."""
EPISODE_BYTES: int = 24
"""Per finished episode: its end step, length (int64) and return (float64)."""
EPISODE_STEPS: int = 4
"""At most one finished episode per this many env steps: CartPole's shortest episodes (one
action throughout) last 8 steps, a heavier gravity or a shorter pole shortens them."""
EVAL_EPISODE_BYTES: int = 512
"""Per greedy episode of one evaluation (all run at once): its env, noise, length and return."""
EVAL_RECORD_BYTES: int = 16
"""Per greedy episode per evaluation point kept in the curve: length (int64), return (float64)."""

_GIB = 2**30
_MIB = 2**20
_DEVICE = re.compile(r"cpu|cuda(?::[0-9]{1,4})?")


@dataclass(frozen=True)
class MemoryEstimate:
    """What a run holds at once: ``processes`` of :data:`PROCESS_BYTES` each and ``agents``
    training at once of ``agent_bytes`` each."""

    processes: int
    agents: int
    agent_bytes: int

    @property
    def total_bytes(self) -> int:
        return self.processes * PROCESS_BYTES + self.agents * self.agent_bytes

    def describe(self) -> str:
        """``"3 processes x ~240 MiB + 128 agents training at once x ~1.3 MiB"``."""
        return (f"{self.processes} process{'es' if self.processes != 1 else ''} x "
                f"~{PROCESS_BYTES / _MIB:.0f} MiB + {self.agents} agents training at once x "
                f"~{self.agent_bytes / _MIB:.1f} MiB")


def replay_row_bytes(obs_dim: int = OBS_DIM) -> int:
    """Bytes of one DQN replay transition with ``obs_dim`` observation values: obs, next obs,
    action, reward, terminated as float32 (CartPole: :data:`REPLAY_ROW_BYTES`)."""
    return 4 * (2 * int(obs_dim) + 3)


def _mlp_params(hidden: tuple[int, ...], outputs: int, inputs: int = OBS_DIM) -> int:
    sizes = (inputs, *hidden, outputs)
    return sum(a * b + b for a, b in zip(sizes, sizes[1:]))


def _env_sizes(env: Any) -> tuple[int, int]:
    """(observation size, action count) of environment name ``env`` (the default
    environment's, CartPole's, where the name is unknown: the preflight reports that)."""
    from symreward.envs.spec import env_spec, unnamed_env_spec

    try:
        spec = env_spec(env)
    except ValueError:
        spec = unnamed_env_spec()
    return spec.obs_dim, spec.num_actions


def training_bytes(algo: str, hyper: Any, *, steps: int, env: Any = "CartPole",
                   evaluation: Any = None) -> int:
    """One agent of a training batch: ``hyper`` (:class:`symreward.hyperparams.PPOHyperparams` /
    ``DQNHyperparams``, or a training config) over ``steps`` env steps on ``env``, with the
    periodic greedy ``evaluation`` (an :class:`symreward.hyperparams.EvalConfig`; None: none).
    See the module docstring."""
    obs_dim, actions = _env_sizes(env)
    steps = int(steps)
    if algo == "ppo":
        p = hyper
        params = (_mlp_params(p.hidden, actions, obs_dim)
                  + _mlp_params(p.hidden, 1, obs_dim))  # actor and critic
        data = ROLLOUT_STEP_BYTES * p.num_envs * p.num_steps
        rows = p.num_envs * p.num_steps // p.num_minibatches
        batch = ACTIVATION_BYTES * 2 * sum(p.hidden) * rows
        updates = steps // (p.num_envs * p.num_steps)
    else:
        d = hyper
        params = 2 * _mlp_params(d.hidden, actions, obs_dim)  # online and target network
        data = (replay_row_bytes(obs_dim) * d.buffer_size
                + ROLLOUT_STEP_BYTES * d.num_envs * d.train_frequency)
        batch = d.batch_size * (replay_row_bytes(obs_dim) + ACTIVATION_BYTES * 2 * sum(d.hidden))
        updates = steps // d.num_envs // d.train_frequency + 1
    records = RECORD_BYTES * updates + EPISODE_BYTES * (steps // EPISODE_STEPS)
    if evaluation is not None:
        points = steps // evaluation.every + 1
        records += evaluation.episodes * (EVAL_EPISODE_BYTES + EVAL_RECORD_BYTES * points)
    return AGENT_BYTES + PARAM_BYTES * params + data + batch + records


def _agent_bytes(training: Any, env: Any = "CartPole") -> int:
    """One agent of a fitness run of ``training`` (a :class:`symreward.config.TrainingConfig`;
    fitness runs never evaluate)."""
    return training_bytes(training.algo, getattr(training, training.algo),
                          steps=training.total_timesteps, env=env)


def _ray_is_local(training: Any) -> bool:
    return not (training.ray_address or os.environ.get("RAY_ADDRESS"))


def local_workers(cfg: Any) -> int:
    """Worker processes ``cfg`` (a :class:`symreward.config.RunConfig`) starts on this machine:
    0 in-process or on a Ray cluster elsewhere, else ``training.workers`` (0: the usable CPUs)."""
    t = cfg.training
    if t.backend == "processes" or (t.backend == "ray" and _ray_is_local(t)):
        return t.workers or usable_cpus()
    return 0


def estimate_memory(cfg: Any) -> MemoryEstimate:
    """The memory ``cfg`` needs at once on this machine (see the module docstring)."""
    t = cfg.training
    workers = local_workers(cfg)
    population = cfg.search.population
    if t.backend == "inprocess":
        agents = min(population, t.max_batch)
    else:
        agents = min(population, workers * t.max_batch)
    return MemoryEstimate(processes=1 + workers, agents=agents,
                          agent_bytes=_agent_bytes(t, getattr(cfg, "env", "CartPole")))


def available_memory(meminfo: str | Path = "/proc/meminfo") -> int | None:
    """``MemAvailable`` in bytes, or None where the file is missing or has no such line."""
    try:
        text = Path(meminfo).read_text(encoding="ascii", errors="replace")
    except OSError:
        return None
    for line in text.splitlines():
        name, _, rest = line.partition(":")
        if name == "MemAvailable":
            fields = rest.split()
            if fields and fields[0].isdigit():
                return int(fields[0]) * 1024  # the file counts kB of 1024 bytes
    return None


def check_device(device: str) -> None:
    """Refuse a device that is not ``cpu``, ``cuda`` or ``cuda:N``, or a CUDA device this
    machine does not have. torch is imported only for a CUDA device.

    Raises:
        ValueError: what is wrong and what is allowed.
    """
    if not _DEVICE.fullmatch(device):
        raise ValueError(f"unknown device {device!r}; use cpu, cuda or cuda:N")
    if device == "cpu":
        return
    import torch

    if not torch.cuda.is_available():
        raise ValueError(f"device {device!r}: CUDA is not available on this machine "
                         f"(torch {torch.__version__}); use cpu")
    index = int(device.partition(":")[2] or 0)
    count = torch.cuda.device_count()
    if index >= count:
        raise ValueError(f"device {device!r}: this machine has {count} CUDA device"
                         f"{'s' if count != 1 else ''} (cuda:0 .. cuda:{count - 1})")


def check_workers(cfg: Any) -> None:
    """Refuse more local workers than usable CPUs unless ``training.workers_force``.

    Raises:
        ConfigError: naming ``training.workers``.
    """
    t = cfg.training
    cpus = usable_cpus()
    if t.workers_force or local_workers(cfg) <= cpus:
        return
    raise ConfigError(
        "training.workers",
        f"{t.workers} local workers is more than the {cpus} usable CPUs of this machine; use "
        f"at most {cpus} (0 = one per CPU), or force it with --force-workers "
        "(training.workers_force = true)",
    )


def check_memory(cfg: Any, *, available: int | None = None) -> None:
    """Refuse a run whose :func:`estimate_memory` exceeds ``available`` bytes (default:
    :func:`available_memory`; no check when that is unknown).

    Raises:
        ConfigError: one line with the estimate, its parts and the memory available.
    """
    knobs = "training.workers, training.max_batch"
    if cfg.training.algo == "dqn":
        knobs += ", training.dqn.buffer_size, training.dqn.batch_size"
    problem = _over_memory("run", estimate_memory(cfg), available, knobs)
    if problem:
        raise ConfigError("", problem, name_key=False)


def _over_memory(what: str, need: MemoryEstimate, available: int | None, knobs: str) -> str:
    """The one-line refusal of ``what`` (a run, a training) whose estimate ``need`` exceeds
    ``available`` bytes (default: :func:`available_memory`), or "" where it fits or the memory
    available is unknown."""
    if available is None:
        available = available_memory()
    if available is None or need.total_bytes <= available:
        return ""
    return (f"the {what} needs ~{need.total_bytes / _GIB:.1f} GiB ({need.describe()}), this "
            f"machine has {available / _GIB:.1f} GiB available; lower {knobs}")


def estimate_training_memory(algo: str, hyper: Any, *, agents: int, steps: int,
                             env: Any = "CartPole", evaluation: Any = None) -> MemoryEstimate:
    """The memory of one process training ``agents`` agents at once (``symreward train``: one
    per seed) with ``hyper`` over ``steps`` env steps each (see :func:`training_bytes`)."""
    return MemoryEstimate(processes=1, agents=int(agents),
                          agent_bytes=training_bytes(algo, hyper, steps=steps, env=env,
                                                     evaluation=evaluation))


def check_training_memory(algo: str, hyper: Any, *, agents: int, steps: int,
                          env: Any = "CartPole", evaluation: Any = None,
                          knobs: str = "seeds, steps", available: int | None = None) -> None:
    """Refuse a training whose :func:`estimate_training_memory` exceeds ``available`` bytes
    (default: :func:`available_memory`; no check when that is unknown).

    Args:
        knobs: what to lower, as the caller names its arguments (``--seeds, --steps``).

    Raises:
        ValueError: one line with the estimate, its parts and the memory available.
    """
    need = estimate_training_memory(algo, hyper, agents=agents, steps=steps, env=env,
                                    evaluation=evaluation)
    problem = _over_memory("training", need, available, knobs)
    if problem:
        raise ValueError(problem)


def check_resources(cfg: Any) -> None:
    """:func:`check_device`, :func:`check_workers` and :func:`check_memory` for ``cfg``.

    Raises:
        ConfigError: naming the key (``training.device``, ``training.workers``) or the memory.
    """
    try:
        check_device(cfg.training.device)
    except ValueError as exc:
        raise ConfigError("training.device", str(exc)) from None
    check_workers(cfg)
    check_memory(cfg)
