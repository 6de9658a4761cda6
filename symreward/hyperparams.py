"""The one declaration of every RL hyperparameter: defaults and validation rules, torch-free.

* :class:`PPOHyperparams` / :class:`DQNHyperparams`: what a user tunes (thesis appendix A). The
  run config of ``evolve`` / ``random-search`` holds them as ``training.ppo`` /
  ``training.dqn`` (:mod:`symreward.config`).
* :class:`PPOConfig` / :class:`DQNConfig`: the same fields plus the length of one training
  (``total_timesteps``), its schedule's horizon and its periodic greedy evaluation: what
  :func:`symreward.rl.train_population` takes. :func:`build_rl_config` makes one from the
  hyperparameters; ``train``, the searches, the experiments and ``bench`` all go through it.

Each field carries its rule (:func:`rule`) in its metadata. Direct construction checks it
(``ValueError`` naming ``Class.field``); :mod:`symreward.config` checks the same rule and names
the dotted config key instead.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "PRECISIONS",
    "VALUE_LOSSES",
    "LR_SCHEDULES",
    "TD_LOSS_BETA",
    "UNSTORED_DEFAULTS",
    "FINAL_STEPS",
    "MAX_STEPS",
    "MAX_EVAL_EPISODES",
    "MAX_UPDATE_EPOCHS",
    "FieldError",
    "rule",
    "rule_problem",
    "EvalConfig",
    "PPOHyperparams",
    "DQNHyperparams",
    "PPOConfig",
    "DQNConfig",
    "build_rl_config",
    "config_to_dict",
    "config_from_dict",
]

PRECISIONS = ("auto", "bf16", "fp32")
VALUE_LOSSES = ("cleanrl", "arena")
LR_SCHEDULES = ("cleanrl", "arena")
LEARNING_RATE = 2.5e-4
"""Adam's learning rate of both algorithms (thesis appendix A.1 and A.2)."""
FINAL_STEPS = 500_000
"""Env steps of a final training per agent (thesis appendix A): ``train``'s default length."""
MAX_STEPS = 10**10
"""Most env steps of one training per agent (``train --steps``, ``training.final_steps``, a
fitness run, ``eval_every``): 20,000 times the thesis's final training, days of CPU time per
agent; every per-update record of a training scales with it."""
MAX_EVAL_EPISODES = 1000
"""Most greedy episodes per evaluation (``--eval-episodes``, ``training.eval_episodes``): all
of them run at once, one env each, and every evaluation point stores each one's length and
return; 200 times the default of 5, ten times the 100 episodes of CartPole's "solved"."""
MAX_UPDATE_EPOCHS = 1000
"""Most PPO epochs per update: each one passes over the whole rollout again (CleanRL: 4, the RL
Zoo's settings at most 20)."""
MAX_GRADIENT_STEPS = 10_000
"""Most DQN gradient steps per train (``training.dqn.gradient_steps``; the RL Zoo's settings
use at most a few hundred)."""
TD_LOSS_BETA: dict[str, float] = {"mse": 0.0, "smooth_l1": 1.0}
"""DQN's TD losses and the smooth-L1 beta each one means to the kernels (0: squared error)."""
_PRECISION_DOC = ("hidden matmuls of the fused CPU kernels; auto = bf16 where the CPU has AMX or "
                  "AVX512-BF16 (the resolved value is stored with each run)")


class FieldError(ValueError):
    """A hyperparameter value its rule refuses; ``field`` names the field, ``problem`` says
    what is wrong ("must be ...")."""

    def __init__(self, owner: str, field_name: str, problem: str) -> None:
        super().__init__(f"{owner}.{field_name} {problem}")
        self.field = field_name
        self.problem = problem


def rule(check: str = "", doc: str = "", most: int | None = None) -> dict[str, Any]:
    """Field metadata: ``check`` a rule of :func:`rule_problem`, ``most`` an upper bound
    (inclusive), ``doc`` a short description."""
    return {"check": check, "doc": doc, "most": most}


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float))


def rule_problem(check: str, value: Any) -> str | None:  # noqa: C901 - one branch per rule
    """What is wrong with ``value`` under rule ``check`` ("must be ..."), or None.

    Rules: ``>=X`` / ``>X`` (numbers), ``prob`` (in [0, 1]), ``choice:a,b`` (one of them),
    ``nonempty`` (a non-blank string), ``hidden`` (one or more positive ints), ``clip`` ([] or
    [low, high]), ``box`` (4 bounds). None passes every rule (only optional fields hold it).
    """
    if not check or value is None:
        return None
    if check.startswith(">") or check == "prob":
        if not _is_number(value):
            return f"must be a number, got {value!r}"
    if check.startswith(">="):
        return None if value >= float(check[2:]) else f"must be >= {check[2:]}, got {value!r}"
    if check.startswith(">"):
        return None if value > float(check[1:]) else f"must be > {check[1:]}, got {value!r}"
    if check == "prob":
        return None if 0.0 <= value <= 1.0 else f"must be in [0, 1], got {value!r}"
    if check.startswith("choice:"):
        choices = check[len("choice:"):].split(",")
        return None if value in choices else f"must be one of {', '.join(choices)}; got {value!r}"
    if check == "nonempty":
        return None if isinstance(value, str) and value.strip() else "must not be empty"
    if check == "hidden":
        ok = len(value) >= 1 and all(_is_number(v) and int(v) == v and v >= 1 for v in value)
        return None if ok else (f"must be one or more positive integers (hidden layer widths), "
                                f"got {list(value)}")
    if check == "clip":
        ok = len(value) in (0, 2) and (len(value) == 0 or value[0] < value[1])
        return None if ok else f"must be [] or [low, high] with low < high, got {list(value)}"
    if check == "box":
        ok = len(value) == 4
        return None if ok else f"must list 4 bounds (x, v, theta, omega), got {list(value)}"
    raise AssertionError(f"unknown rule {check!r}")


def _validate_fields(obj: Any) -> None:
    """Check every field of a dataclass instance against its rule and bound."""
    for fld in dataclasses.fields(obj):
        value = getattr(obj, fld.name)
        problem = rule_problem(fld.metadata.get("check", ""), value)
        most = fld.metadata.get("most")
        if problem is None and most is not None and value > most:
            problem = f"must be <= {most}, got {value!r}"
        if problem is not None:
            raise FieldError(type(obj).__name__, fld.name, problem)


def _check_int(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{type(obj).__name__}.{name} must be an int, got {value!r}")


@dataclass(frozen=True)
class EvalConfig:
    """Periodic greedy evaluation during training (rl-zoo's ``EvalCallback`` convention).

    Every ``every`` env steps of an agent (checked after each PPO update / DQN train, so a point
    lands on the first update at or after each multiple of ``every``), ``episodes`` episodes of
    the agent's current policy, acting greedily (argmax of the actor's logits / of Q), run on envs
    of their own, unshaped. Their start states come from a stream of the agent's seed that
    training never draws from, so training results are bit-identical with and without evaluation
    (see :mod:`symreward.rl.evaluation`).
    """

    every: int = field(default=5120, metadata=rule(">=1", most=MAX_STEPS))
    episodes: int = field(default=5, metadata=rule(">=1", most=MAX_EVAL_EPISODES))

    def __post_init__(self) -> None:
        for name in ("every", "episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"EvalConfig.{name} must be an int >= 1, got {value!r}")
        _validate_fields(self)


@dataclass(frozen=True)
class PPOHyperparams:
    """PPO hyperparameters; defaults are the thesis's appendix A.2 (CleanRL ``ppo.py`` except
    ``vf_coef``). Truncated episodes are treated as terminal (CleanRL's convention).

    ``value_loss``, ``weight_decay`` and ``lr_schedule`` choose between CleanRL's trainer (the
    defaults) and the ARENA tutorial's that the thesis followed (``--preset thesis``, see
    :mod:`symreward.presets`): ``value_loss = "arena"`` weighs ``mean((v - ret)^2)`` by
    ``vf_coef`` (CleanRL: half of it, or of the clipped error where larger); ``weight_decay``
    > 0 makes Adam AdamW (``p *= 1 - lr * weight_decay`` before each step); ``lr_schedule =
    "arena"`` anneals over ``update_epochs * num_minibatches`` times the updates but steps once
    per update, as ARENA's ``PPOScheduler`` does, so the rate falls only by ``1 /
    (update_epochs * num_minibatches)`` of itself over a run.

    ``normalize_obs`` / ``normalize_reward``: SB3's ``VecNormalize`` (the RL Zoo's ``normalize:
    true``) per agent, see :mod:`symreward.rl.normalize`; the shaping expression still reads the
    raw observation, and the reward normalised is the shaped one.
    """

    num_envs: int = field(default=4, metadata=rule(">=1"))
    num_steps: int = field(default=128, metadata=rule(">=1"))
    num_minibatches: int = field(default=4, metadata=rule(">=1"))
    update_epochs: int = field(default=4, metadata=rule(">=1", most=MAX_UPDATE_EPOCHS))
    learning_rate: float = field(default=LEARNING_RATE, metadata=rule(">0.0"))
    anneal_lr: bool = True
    gamma: float = field(default=0.99, metadata=rule("prob"))
    gae_lambda: float = field(default=0.95, metadata=rule("prob"))
    clip_coef: float = field(default=0.2, metadata=rule(">=0.0"))
    ent_coef: float = field(default=0.01, metadata=rule(">=0.0"))
    vf_coef: float = field(default=0.25, metadata=rule(">=0.0"))
    max_grad_norm: float = field(default=0.5, metadata=rule(">0.0"))
    norm_adv: bool = True
    clip_vloss: bool = True
    hidden: tuple[int, ...] = field(default=(64, 64), metadata=rule("hidden"))
    adam_eps: float = field(default=1e-5, metadata=rule(">0.0"))
    precision: str = field(default="auto", metadata=rule("choice:" + ",".join(PRECISIONS),
                                                         _PRECISION_DOC))
    value_loss: str = field(default="cleanrl", metadata=rule(
        "choice:" + ",".join(VALUE_LOSSES), "cleanrl: 0.5 * mean(max(unclipped, clipped) sq. "
        "error) (clip_vloss); arena: mean((v - ret)^2), no 1/2, no clipping (the thesis's)"))
    weight_decay: float = field(default=0.0, metadata=rule(
        ">=0.0", "AdamW's decoupled weight decay on every parameter; 0 = Adam"))
    lr_schedule: str = field(default="cleanrl", metadata=rule(
        "choice:" + ",".join(LR_SCHEDULES), "anneal_lr's horizon: cleanrl = the run's updates; "
        "arena = updates x update_epochs x num_minibatches, stepped once per update"))
    normalize_obs: bool = field(default=False, metadata=rule(
        doc="SB3 VecNormalize of the network's input: per-agent running mean/var of the raw "
            "observations, clipped to +-10 (the RL Zoo's normalize: true); shaping reads raw"))
    normalize_reward: bool = field(default=False, metadata=rule(
        doc="SB3 VecNormalize of the (env + shaping) reward: divided by the running std of the "
            "discounted return (gamma), clipped to +-10 (the RL Zoo's normalize: true)"))

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        _check_int(self, "num_envs", "num_steps", "num_minibatches", "update_epochs")
        _validate_fields(self)
        if self.batch_size % self.num_minibatches:
            raise FieldError(type(self).__name__, "num_minibatches",
                             f"must divide num_envs * num_steps = {self.batch_size}")

    @property
    def batch_size(self) -> int:
        """Env steps per update: ``num_envs * num_steps``."""
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches


@dataclass(frozen=True)
class DQNHyperparams:
    """DQN hyperparameters; defaults are the thesis's appendix A.1 (learning starts when the
    buffer is full, target network copied every 100 trains). Q-network: ReLU MLP, torch's
    default ``nn.Linear`` initialisation, MSE TD loss, Adam; truncation bootstraps.
    ``max_grad_norm``: clip the gradient's global norm (None: no clipping, the thesis's).
    ``weight_decay`` > 0 makes Adam AdamW (ARENA's DQN trainer: ``AdamW(lr)``, decay 0.01).
    ``gradient_steps``: TD updates (Adam steps, each on its own replay minibatch) per train,
    SB3's ``gradient_steps`` (the RL Zoo's MountainCar: 8 per 16 steps); the target network is
    still copied every ``target_network_frequency`` trains. ``td_loss``: ``"mse"`` or
    ``"smooth_l1"`` (torch's ``smooth_l1_loss`` at beta 1, which SB3's DQN minimises)."""

    num_envs: int = field(default=1, metadata=rule(">=1"))
    buffer_size: int = field(default=10_000, metadata=rule(">=1"))
    batch_size: int = field(default=128, metadata=rule(">=1"))
    learning_rate: float = field(default=LEARNING_RATE, metadata=rule(">0.0"))
    gamma: float = field(default=0.99, metadata=rule("prob"))
    train_frequency: int = field(default=10, metadata=rule(">=1"))
    target_network_frequency: int = field(default=100, metadata=rule(">=1", "in trains"))
    start_e: float = field(default=1.0, metadata=rule("prob"))
    end_e: float = field(default=0.1, metadata=rule("prob"))
    exploration_fraction: float = field(default=0.2, metadata=rule("prob"))
    learning_starts: int = field(default=10_000, metadata=rule(">=0", "absolute env steps"))
    hidden: tuple[int, ...] = field(default=(64, 64), metadata=rule("hidden"))
    adam_eps: float = field(default=1e-8, metadata=rule(">0.0"))
    precision: str = field(default="auto", metadata=rule("choice:" + ",".join(PRECISIONS),
                                                         _PRECISION_DOC))
    max_grad_norm: float | None = field(default=None, metadata=rule(
        ">0.0", "clip the gradient's global norm; unset = no clipping"))
    weight_decay: float = field(default=0.0, metadata=rule(
        ">=0.0", "AdamW's decoupled weight decay on every parameter; 0 = Adam"))
    gradient_steps: int = field(default=1, metadata=rule(
        ">=1", "TD updates per train (each on a fresh minibatch; SB3's gradient_steps)",
        most=MAX_GRADIENT_STEPS))
    td_loss: str = field(default="mse", metadata=rule(
        "choice:" + ",".join(TD_LOSS_BETA), "TD loss: mse (mean squared TD error, the thesis's "
        "and CleanRL's) or smooth_l1 (Huber at beta 1, SB3's DQN loss)"))

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        _check_int(self, "num_envs", "buffer_size", "batch_size", "train_frequency",
                   "target_network_frequency", "learning_starts", "gradient_steps")
        _validate_fields(self)


def _check_schedule(obj: Any) -> None:
    """``schedule_timesteps``: None, or an int >= ``total_timesteps`` (a schedule shorter than
    the run would drive PPO's learning rate below zero)."""
    horizon = obj.schedule_timesteps
    if horizon is None:
        return
    if (isinstance(horizon, bool) or not isinstance(horizon, int)
            or not obj.total_timesteps <= horizon <= MAX_STEPS):
        raise ValueError(f"{type(obj).__name__}.schedule_timesteps must be None or an int in "
                         f"[total_timesteps ({obj.total_timesteps}), {MAX_STEPS}], got {horizon!r}")


def _check_eval(obj: Any) -> None:
    """``eval``: None (no evaluation) or an :class:`EvalConfig`; a dict (a config read back from
    JSON) becomes one."""
    if isinstance(obj.eval, dict):
        object.__setattr__(obj, "eval", EvalConfig(**obj.eval))
    if obj.eval is not None and not isinstance(obj.eval, EvalConfig):
        raise ValueError(f"{type(obj).__name__}.eval must be None or an EvalConfig, "
                         f"got {obj.eval!r}")


@dataclass(frozen=True)
class PPOConfig(PPOHyperparams):
    """One PPO training: :class:`PPOHyperparams` over ``total_timesteps`` env steps per agent.

    ``schedule_timesteps``: the horizon of the learning-rate annealing (None: ``total_timesteps``).
    With ``schedule_timesteps = S > total_timesteps = N`` the run is the first N steps of an
    S-step run, stopped early (``fitness.schedule = "final"``). ``eval``: periodic greedy
    evaluation (None: off, as in fitness runs)."""

    total_timesteps: int = field(default=FINAL_STEPS, metadata=rule(">=1", most=MAX_STEPS))
    schedule_timesteps: int | None = None
    eval: EvalConfig | None = None

    def __post_init__(self) -> None:
        _check_eval(self)
        super().__post_init__()
        _check_int(self, "total_timesteps")
        _check_schedule(self)
        if self.num_updates < 1:
            raise ValueError("PPOConfig.total_timesteps must be >= num_envs * num_steps")

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.batch_size

    @property
    def schedule_updates(self) -> int:
        """Updates of the schedule's horizon (``num_updates`` by default)."""
        if self.schedule_timesteps is None:
            return self.num_updates
        return self.schedule_timesteps // self.batch_size

    @property
    def lr_horizon(self) -> int:
        """Scheduler steps over which the learning rate would reach 0: ``schedule_updates``,
        times ``update_epochs * num_minibatches`` with ``lr_schedule = "arena"`` (ARENA's
        ``total_training_steps``, thesis appendix A.2), which is stepped once per update."""
        if self.lr_schedule == "arena":
            return self.schedule_updates * self.update_epochs * self.num_minibatches
        return self.schedule_updates


@dataclass(frozen=True)
class DQNConfig(DQNHyperparams):
    """One DQN training: :class:`DQNHyperparams` over ``total_timesteps`` env steps per agent.

    ``schedule_timesteps``: the horizon of the epsilon schedule (None: ``total_timesteps``);
    epsilon reaches ``end_e`` at ``exploration_fraction * schedule_timesteps``. As for PPO, a
    run with a longer schedule is the beginning of that longer run. ``learning_starts`` is an
    absolute step count either way. ``eval``: periodic greedy evaluation (None: off)."""

    total_timesteps: int = field(default=FINAL_STEPS, metadata=rule(">=1", most=MAX_STEPS))
    schedule_timesteps: int | None = None
    eval: EvalConfig | None = None

    def __post_init__(self) -> None:
        _check_eval(self)
        super().__post_init__()
        _check_int(self, "total_timesteps")
        _check_schedule(self)
        if self.num_iterations < 1:
            raise ValueError("DQNConfig.total_timesteps must be >= num_envs")

    @property
    def num_iterations(self) -> int:
        return self.total_timesteps // self.num_envs

    @property
    def schedule_horizon(self) -> int:
        """Env steps over which epsilon decays (``total_timesteps`` by default)."""
        return self.total_timesteps if self.schedule_timesteps is None else self.schedule_timesteps


_TRAINING_CLASSES: dict[str, tuple[type, type]] = {
    "ppo": (PPOHyperparams, PPOConfig),
    "dqn": (DQNHyperparams, DQNConfig),
}


def build_rl_config(
    algo: str,
    hyper: PPOHyperparams | DQNHyperparams | None = None,
    *,
    total_timesteps: int,
    schedule_timesteps: int | None = None,
    eval: EvalConfig | None = None,  # noqa: A002 - the field's name
    **overrides: Any,
) -> PPOConfig | DQNConfig:
    """The training config of ``algo``: ``hyper`` (default: the defaults) with ``overrides``
    (field name -> value), over ``total_timesteps`` steps per agent.

    Raises:
        ValueError: an unknown algo or field, or a value its rule refuses.
    """
    hyper_cls, config_cls = _classes(algo)
    base = hyper_cls() if hyper is None else hyper
    if not isinstance(base, hyper_cls):
        raise TypeError(f"algo {algo!r} needs {hyper_cls.__name__}, got {type(base).__name__}")
    values = {f.name: getattr(base, f.name) for f in dataclasses.fields(hyper_cls)}
    values.update(overrides)
    return config_cls(total_timesteps=total_timesteps, schedule_timesteps=schedule_timesteps,
                      eval=eval, **values)


def _classes(algo: str) -> tuple[type, type]:
    if algo not in _TRAINING_CLASSES:
        raise ValueError(f"unknown algo {algo!r} (known: {', '.join(_TRAINING_CLASSES)})")
    return _TRAINING_CLASSES[algo]


UNSTORED_DEFAULTS: dict[str, Any] = {"value_loss": "cleanrl", "weight_decay": 0.0,
                                     "lr_schedule": "cleanrl", "normalize_obs": False,
                                     "normalize_reward": False, "gradient_steps": 1,
                                     "td_loss": "mse"}
"""Training-config fields added after stores existed, with the value that means what those
stores did: :func:`config_to_dict` leaves a field out at that value."""


def config_to_dict(config: PPOConfig | DQNConfig) -> dict[str, Any]:
    """JSON-ready dict of a training config (tuples become lists): the shape every run stores.
    ``schedule_timesteps`` is left out when it is None (the run's own length), and so is
    ``eval`` (no evaluation) and every field of :data:`UNSTORED_DEFAULTS` at its value, so
    configs stored before they existed still compare equal to the same config now."""
    out = dataclasses.asdict(config)
    if out.get("schedule_timesteps") is None:
        out.pop("schedule_timesteps", None)
    if out.get("eval") is None:
        out.pop("eval", None)
    for name, value in UNSTORED_DEFAULTS.items():
        if name in out and out[name] == value:
            del out[name]
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def config_from_dict(algo: str, data: dict[str, Any]) -> PPOConfig | DQNConfig:
    """Inverse of :func:`config_to_dict`: the training config of ``algo`` a stored or sent dict
    describes (lists become tuples, ``eval`` an :class:`EvalConfig`).

    Raises:
        ValueError: an unknown algo, or a value its rule refuses.
        TypeError: an unknown field.
    """
    _, config_cls = _classes(algo)
    return config_cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
