"""Which environment each stored run trained on, read from its config (``env_spec``).

Every run a store holds records its environment's spec (``config_json["env_spec"]``, written by
:meth:`symreward.envs.spec.EnvSpec.record`); runs stored before specs existed have none and are
CartPole's. The analysis reads expressions with the variables of that spec, probes them in its
box, and compares learning curves with its measure (episode length or return) and threshold.
Groups of different environments are never compared with each other.

A run of a built-in environment (named by ``runs.env``) must record that environment's spec.
Any other run (a gymnasium environment through the adapter, ``gym:<id>``) is read with a
data-only spec built from its record (:func:`symreward.envs.spec.spec_from_record`), named by
``runs.env``: nothing a store holds makes the analysis import a module or build an environment.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from .errors import AnalysisError
from symreward.envs.spec import (CARTPOLE, ENV_SPECS, EnvSpec, builtin_spec, register_stored_spec,
                                 spec_from_record, stored_spec)

__all__ = ["DEFAULT_ENV", "spec_of_config", "spec_named", "measure_label", "is_cartpole_only"]

#: The spec of a run that records none (every store before specs existed).
DEFAULT_ENV: str = CARTPOLE.name

_BY_GYM_ID = {s.gym_id: s for s in ENV_SPECS.values()}


def spec_of_config(config: Any, *, env: str | None = None, where: str = "run") -> EnvSpec:
    """The spec of a stored run: CartPole's where its config records none; else the built-in
    spec of ``env`` (the run's ``runs.env``; None: the built-in spec whose gymnasium id the
    record names), checked against the record; else a data-only spec of the record, named
    ``env`` (None: ``gym:<id>``) and registered for this process
    (:func:`symreward.envs.spec.register_stored_spec`) so its expressions parse.

    Raises:
        AnalysisError: an ``env_spec`` that is not an object with an ``id``, a record of a
            built-in environment that does not list its id and variables, a record that is
            not a spec record, or two runs of one env name with different records (``where``
            names the run in the message).
    """
    record = config.get("env_spec") if isinstance(config, Mapping) else None
    if record is None:
        return CARTPOLE
    if not isinstance(record, Mapping) or not isinstance(record.get("id"), str):
        raise AnalysisError(f"{where}: config env_spec is not an object with an 'id'")
    spec = builtin_spec(env) if env is not None else _BY_GYM_ID.get(record["id"])
    if spec is None:
        name = env if env is not None else f"gym:{record['id']}"
        try:
            return register_stored_spec(spec_from_record(name, record))
        except ValueError as exc:
            raise AnalysisError(f"{where}: {exc}") from None
    if record["id"] != spec.gym_id:
        raise AnalysisError(f"{where}: config env_spec names {record['id']!r}, but the run's "
                            f"environment {spec.name} is {spec.gym_id!r}")
    variables = record.get("variables", list(spec.variables))
    if not isinstance(variables, list) or variables != list(spec.variables):
        raise AnalysisError(f"{where}: config env_spec of {spec.gym_id} lists variables "
                            f"{record.get('variables')!r}, expected {list(spec.variables)}")
    return spec


def spec_named(name: str | None) -> EnvSpec:
    """The spec of a spec name (None: CartPole): a built-in one, or the data-only spec a store
    read in this process registered (:func:`spec_of_config`).

    Raises:
        AnalysisError: a name no built-in or stored spec has.
    """
    key = name or DEFAULT_ENV
    spec = ENV_SPECS.get(key) or stored_spec(key)
    if spec is None:
        raise AnalysisError(f"unknown environment {key!r}: no built-in spec and no stored run "
                            "read in this process records one")
    return spec


def measure_label(spec: EnvSpec) -> str:
    """The axis label of the spec's unshaped measure: ``episode length (unshaped)`` or
    ``episode return (unshaped)``."""
    return f"episode {spec.measure} (unshaped)"


def is_cartpole_only(names: Iterable[str]) -> bool:
    """Whether every spec name in ``names`` is CartPole's (so outputs keep their old shape)."""
    return all(n == DEFAULT_ENV for n in names)
