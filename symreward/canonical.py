"""Canonical keys: equal keys mean "the same shaping function", so one training serves both.

The key is semantic: the tree's outputs on a fixed probe set of states, rounded to 9 significant
digits (values below 1e-9 in magnitude count as 0, so ``x - x`` and ``0`` agree), hashed. Trees
that differ only in form (``add(x, v)`` / ``add(v, x)``, ``mul(x, 1)`` / ``x``) get the same key.
The probe set is part of the key's definition (:data:`KEY_VERSION`) and never depends on the
config, so keys compare across runs and stores.

The primitive set is part of the key too: a tree of the thesis's set (``search.division =
thesis``, whose division is ``adiv``) gets a key of version :data:`THESIS_KEY_VERSION`, so
keys of the two sets never collide, while the signed set's keys are those of every store made
before the option existed.

The environment is part of the key too: CartPole's keys (its variants share its language) are
those of every store made before environments were data; another environment's tree is probed
on states from its spec's probe box (:mod:`symreward.envs.spec`), and its key is
``<version>@<gym id>:`` + a hash over the gym id, the variable names and the values, so keys of
different environments never collide (see also :func:`evaluation_fingerprint`).

Training is a function of the shaping values the agent sees, so reuse is only valid between
evaluations with the same training setup and fitness definition: :func:`evaluation_fingerprint`
says which stored evaluations a new one may reuse.
"""

from __future__ import annotations

import functools
import hashlib
import json
from typing import Any

import numpy as np

from symreward.config import RunConfig, to_dict

__all__ = ["KEY_VERSION", "THESIS_KEY_VERSION", "key_version", "PROBE_LOW", "PROBE_HIGH",
           "probe_states", "canonical_key", "key_from_values", "evaluation_fingerprint"]

KEY_VERSION = "sem1"
THESIS_KEY_VERSION = "sem1-adiv"
_KEY_VERSIONS = {"signed": KEY_VERSION, "thesis": THESIS_KEY_VERSION}
_PROBE_SEED = 20_240_515
_PROBE_COUNT = 256
PROBE_LOW: tuple[float, ...] = (-2.4, -2.5, -0.2095, -3.0)
PROBE_HIGH: tuple[float, ...] = (2.4, 2.5, 0.2095, 3.0)
"""The probe-state box (x, v, theta, omega): the region CartPole visits before an episode
terminates, plus a margin. Canonical keys and the analysis's behaviour distances
(:mod:`analysis.semantics`) both sample it."""


@functools.cache
def _probes(n_vars: int) -> np.ndarray:
    rng = np.random.default_rng(_PROBE_SEED)
    lo = np.array(PROBE_LOW + (-1.0,) * max(0, n_vars - 4))[:n_vars]
    hi = np.array(PROBE_HIGH + (1.0,) * max(0, n_vars - 4))[:n_vars]
    states = lo + (hi - lo) * rng.random((_PROBE_COUNT, n_vars))
    states[0] = 0.0  # the upright rest state
    states.setflags(write=False)
    return states


@functools.cache
def _env_probes(env: str) -> np.ndarray:
    from symreward.envs.spec import env_spec

    spec = env_spec(env)
    rng = np.random.default_rng(_PROBE_SEED)
    lo, hi = np.array(spec.probe_low), np.array(spec.probe_high)
    states = lo + (hi - lo) * rng.random((_PROBE_COUNT, spec.obs_dim))
    states.setflags(write=False)
    return states


def _env_of(env: Any) -> str:
    from symreward.envs.spec import env_name

    return env_name(env)


def probe_states(n_vars: int = 4, *, env: Any = None) -> np.ndarray:
    """The fixed (256, n_vars) float64 probe states (read-only). With a non-CartPole ``env``
    (a spec or its name): (256, its obs_dim) states uniform in its spec's probe box."""
    name = _env_of(env)
    return _probes(n_vars) if name == "CartPole" else _env_probes(name)


def key_version(division: str = "signed") -> str:
    """Key version of the primitive set ``division`` (``search.division``)."""
    if division not in _KEY_VERSIONS:
        raise ValueError(f"unknown division {division!r}; known: {', '.join(_KEY_VERSIONS)}")
    return _KEY_VERSIONS[division]


def key_from_values(values: np.ndarray, *, division: str = "signed", env: Any = None) -> str:
    """Key of a (N,) array of outputs on the probe states: ``"sem1:" + 32 hex digits`` for the
    signed set, ``"sem1-adiv:" + 32 hex digits`` for the thesis's (CartPole); for another
    ``env``, ``"<version>@<gym id>:" + 32 hex digits`` of a hash that includes its gym id and
    variables."""
    version = key_version(division)
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = np.where(np.abs(v) < 1e-9, 0.0, v)
    text = ",".join(format(x, ".9g") for x in v.tolist())
    name = _env_of(env)
    if name != "CartPole":
        from symreward.envs.spec import env_spec

        spec = env_spec(name)
        version = f"{version}@{spec.gym_id}"
        text = f"{spec.gym_id}|{','.join(spec.variables)}|{text}"
    return f"{version}:" + hashlib.sha256(text.encode("ascii")).hexdigest()[:32]


def canonical_key(tree: Any, *, n_vars: int = 4, division: str = "signed", env: Any = None) -> str:
    """Canonical key of a GP tree of the primitive set ``division`` for ``env`` (None:
    CartPole; see the module docstring).

    Raises:
        ValueError: the tree uses a primitive that set does not offer (a ``div`` tree keyed as
            the thesis's set, or the reverse), or ``division`` is unknown.
    """
    from symreward.expr import evaluate_numpy
    from symreward.expr.pset import ANY_DIVISION, primitive_names
    from symreward.expr.tree import node_kind

    # the division's own set, plus the extended language (search.primitives), never the other
    # division's operator: keys of the two divisions never mix
    allowed = set(primitive_names(division)) | (
        set(primitive_names(ANY_DIVISION)) - {"div", "adiv"})
    for node in tree:
        kind, name = node_kind(node)
        if kind == "op" and name not in allowed:
            raise ValueError(f"tree uses {name!r}, which the {division!r} primitive set does not offer")
    name = _env_of(env)
    if name == "CartPole":
        return key_from_values(evaluate_numpy(tree, probe_states(n_vars)), division=division)
    from symreward.envs.spec import env_spec
    from symreward.expr.pset import gp_pset

    values = evaluate_numpy(tree, probe_states(env=name), pset=gp_pset("signed", env_spec(name)))
    return key_from_values(values, division=division, env=name)


def evaluation_fingerprint(cfg: RunConfig, *, env_variant: str) -> str:
    """Hash of everything a stored evaluation's result depends on besides the shaping function:
    algo, env variant, training hyperparameters and phases, the schedule's horizon, the shaping
    mode and clip, the fitness definition and key version, and the primitive set
    (``search.division`` and ``search.primitives``; the signed division and the thesis's
    operators leave the hash as it was). ``training.max_batch`` is
    excluded (it changes speed only).

    Settings that mean what a store made before they existed meant (schedule compressed into
    the fitness run, range enforced by a penalty, additive shaping, one seed per candidate
    scored absolutely) leave the hash as it was, so
    such a store's evaluations stay reusable under the same settings and under no others;
    ``fitness.lambda_domain`` counts only where it weighs (``fitness.domain = penalty``).
    Outside CartPole the environment's spec record (gym id, variables, ranges, actions,
    measure, threshold) is part of the hash, so stores never mix environments."""
    training = to_dict(cfg)["training"]
    training.pop("max_batch", None)
    algo = training["algo"]
    if training["dqn"].get("max_grad_norm") is None:  # unclipped: what DQN did before the key
        training["dqn"].pop("max_grad_norm", None)
    from symreward.hyperparams import UNSTORED_DEFAULTS  # keys newer than the stores

    for name, value in UNSTORED_DEFAULTS.items():
        for section in (training["ppo"], training["dqn"]):
            if name in section and section[name] == value:
                del section[name]
    fitness = to_dict(cfg)["fitness"]
    schedule, domain = fitness.pop("schedule"), fitness.pop("domain")
    for key, before in (("seeds", 1), ("relative", False)):  # one seed, absolute: as before
        if fitness.get(key) == before and type(fitness.get(key)) is type(before):
            fitness.pop(key)
    relevant = {
        "key": KEY_VERSION,
        "env": env_variant,
        "algo": algo,
        "phases": training["phases"],
        "phase_steps": cfg.training.phase_steps,
        "shaping_clip": training["shaping_clip"],
        "device": training["device"],
        algo: training[algo],
        "fitness": fitness,
    }
    if cfg.search.racing:  # a raced record's score is over the seeds its rung reached
        relevant["racing"] = [list(cfg.search.racing), cfg.search.racing_keep]
    if schedule == "final" and cfg.training.final_steps > cfg.training.total_timesteps:
        relevant["schedule_horizon"] = cfg.training.final_steps
    if domain != "penalty":
        fitness.pop("lambda_domain")
        relevant["domain"] = domain
    if training["shaping_mode"] != "additive":
        relevant["shaping_mode"] = training["shaping_mode"]
    division = cfg.search.division
    if division != "signed":
        relevant["key"] = key_version(division)
        relevant["division"] = division
    from symreward.expr.pset import is_default_primitives

    if not is_default_primitives(cfg.search.primitives):  # the thesis's set: the hash as it was
        relevant["primitives"] = sorted(cfg.search.primitives)
    spec_name = _env_of(env_variant)
    if spec_name != "CartPole":  # CartPole's hash is what it was before environments were data
        from symreward.envs.spec import env_spec

        spec = env_spec(spec_name)
        relevant["key"] = f"{relevant['key']}@{spec.gym_id}"
        relevant["env_spec"] = spec.record()
    blob = json.dumps(relevant, sort_keys=True)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:32]
