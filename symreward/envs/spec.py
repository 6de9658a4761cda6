"""Environment names resolved to their :class:`EnvSpec` (:func:`env_spec`), and the data-only
specs of adapted environments read back from stores.

:func:`env_spec` returns the built-in specs (:mod:`symreward.envs.builtin`: CartPole and its
variants, MountainCar-v0, Acrobot-v1), then the data-only specs registered from stored runs
(:func:`register_stored_spec`). Any other gymnasium id with a 1-D Box observation and a Discrete
action space (and ``gym:<id>`` for any id, the built-in ones included) has a spec built from the
environment by :func:`symreward.envs.adapter.gym_spec` (variables ``o0 .. o{N-1}``, or a run
config's ``env_variables``; named ``gym:<id>``), which :func:`env_spec` returns; such specs are
not in :data:`ENV_SPECS`.

The data class and the built-in specs live below this module and are re-exported here (their
public path); the adapter is imported only when a name needs it, and never imports this module.
Importing this module is cheap (no torch, no gymnasium).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from symreward.envs.builtin import ACROBOT, CARTPOLE, ENV_SPECS, MOUNTAINCAR, builtin_spec
from symreward.envs.envspec import MEASURES, EnvSpec
from symreward.envs.params import _did_you_mean, _unknown_message, resolve_env_cartpole

__all__ = ["EnvSpec", "ENV_SPECS", "CARTPOLE", "MOUNTAINCAR", "ACROBOT", "env_spec",
           "builtin_spec", "spec_from_record", "register_stored_spec", "stored_spec",
           "spec_of_params", "MEASURES", "resolve_env", "env_name", "manual_shaping",
           "unnamed_env_spec"]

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
        ValueError: a record that is not such an object (one line), e.g. whose variables are not
            identifiers the expression language can name (:func:`symreward.expr.pset.
            check_variable_names`).
    """
    from symreward.expr.names import ACTION_NAME
    from symreward.expr.variables import check_variable_names

    try:
        if not isinstance(record["variables"], (list, tuple)):
            raise TypeError(f"variables must be a list, got {record['variables']!r}")
        check_variable_names([*record["variables"], ACTION_NAME])
        variables = tuple(record["variables"])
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


def unnamed_env_spec() -> EnvSpec:
    """The spec that a record or argument naming no environment means: the built-in one whose
    spec is the :attr:`~EnvSpec.legacy_default` (CartPole's; stores, batch tasks and configs
    from before environments were data name none)."""
    return next(spec for spec in ENV_SPECS.values() if spec.legacy_default)


def env_name(env: Any = None) -> str:
    """Canonical spec name of ``env``, a spec or any name :func:`env_spec` knows (None:
    CartPole)."""
    if env is None:
        return "CartPole"
    return env.name if isinstance(env, EnvSpec) else env_spec(env).name


def manual_shaping(env: Any = None) -> str:
    """The manual shaping baseline of ``env``, a spec or a name (None: CartPole's,
    :data:`symreward.expr.MANUAL_SHAPING`).

    Raises:
        symreward.expr.ExprError: ``env`` has none (an adapted gymnasium environment)."""
    from symreward.expr.errors import ExprError

    spec = env_spec(env_name(env))
    if not spec.manual_shaping:
        raise ExprError(f"{spec.name} has no manual shaping baseline (an adapted gymnasium "
                        "environment); give the shaping as an expression")
    return spec.manual_shaping


def resolve_env(name: str) -> tuple[str, object]:
    """Resolve an environment name to ``(canonical name, default physical parameters)``.

    CartPole and its variants as :func:`symreward.envs.params.resolve_env_cartpole`
    (``CartPoleParams``); the other environments of :data:`ENV_SPECS` by their gymnasium id or
    bare name (``MountainCar-v0`` -> ``("MountainCar-v0", MountainCarParams())``, importing torch).

    Raises:
        ValueError: unknown name; the message lists the known names.
    """
    spec = env_spec(name)
    if spec is CARTPOLE:
        return resolve_env_cartpole(name)
    return spec.name, spec.make_params()


def unknown_env_message(name: object) -> str:
    """One line: the unknown name, the closest known one (gymnasium's registered ids where no
    built-in name is close), and the known environments."""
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
