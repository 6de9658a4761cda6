"""Trained agents you can keep: save each seed of a training, load one, act with it.

A saved agent is a folder (``train --save DIR`` writes ``DIR/seed<N>/``) of two files, neither
a pickle:

* ``weights.safetensors``: the final network weights as float32 tensors ``<net>.W<i>``
  (in, out) and ``<net>.b<i>`` (out,): net ``actor`` and ``critic`` for PPO, ``q`` for DQN
  (the online network).
* ``agent.json``: what acting needs (algorithm, environment, observation variables, number of
  actions, hidden activation, observation normalisation statistics where the training used
  them, DQN's final exploration rate) and what reproduces it (the shaping, its mode and clip,
  the seed, the resolved training config, package versions).

:func:`load_agent` checks both files (sizes, format, shapes) before it returns an
:class:`Agent`; :meth:`Agent.predict` maps observations to actions with numpy only, as the
trained policy does: PPO's actor logits (argmax, or a draw from their softmax), DQN's Q-values
(argmax, or epsilon-greedy at the final exploration rate, as Stable-Baselines3's ``predict``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Agent", "AgentError", "save_agents", "load_agent", "AGENT_FILE", "WEIGHTS_FILE"]

AGENT_FILE = "agent.json"
WEIGHTS_FILE = "weights.safetensors"
FORMAT = "symreward-agent"
FORMAT_VERSION = 1
#: The largest files :func:`load_agent` reads: far above any preset's networks (a 256-256 DQN
#: is about 0.3 MB), far below what would exhaust memory.
MAX_WEIGHTS_BYTES = 512 * 2**20
MAX_AGENT_JSON_BYTES = 16 * 2**20
_NETS = {"ppo": ("actor", "critic"), "dqn": ("q",)}
_ACTIVATIONS = {"ppo": "tanh", "dqn": "relu"}


class AgentError(ValueError):
    """A saved agent that cannot be written or read; the message names the file and why."""


@dataclass(frozen=True)
class Agent:
    """One trained agent, ready to act (see the module docstring).

    layers: the acting network's ``(W (in, out), b (out,))`` float32 pairs, input first.
    obs_mean, obs_var: (obs_dim,) float64 observation statistics (None: not normalised).
    info: the rest of ``agent.json`` (shaping, seed, config, versions, ...).
    """

    algo: str
    env: str
    variables: tuple[str, ...]
    num_actions: int
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    activation: str
    obs_mean: np.ndarray | None = None
    obs_var: np.ndarray | None = None
    clip_obs: float = 10.0
    norm_epsilon: float = 1e-8
    exploration_rate: float = 0.0
    seed: int = 0
    info: dict[str, Any] = field(default_factory=dict, repr=False)
    _rng: np.random.Generator = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_rng", np.random.default_rng(self.seed))

    @property
    def obs_dim(self) -> int:
        return len(self.variables)

    def action_values(self, obs: Any) -> np.ndarray:
        """(n, obs_dim) or (obs_dim,) observations -> (n, num_actions) or (num_actions,) float32:
        PPO's actor logits, DQN's Q-values."""
        x = self._observations(obs)
        h = self._normalized(x)
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            h = h @ w + b
            if i < last:
                h = np.tanh(h) if self.activation == "tanh" else np.maximum(h, 0, out=h)
        return h[0] if np.ndim(obs) == 1 else h

    def predict(self, obs: Any, deterministic: bool = True,
                rng: np.random.Generator | None = None) -> Any:
        """The action for one observation (obs_dim,) -> int, or for a batch (n, obs_dim) ->
        (n,) int64. ``deterministic``: the greedy action; otherwise PPO draws from its policy
        and DQN explores with probability ``exploration_rate``, from ``rng`` (None: the agent's
        own generator, seeded with its training seed). Unlike Stable-Baselines3's
        ``predict``, no recurrent state is returned: the action alone."""
        values = np.atleast_2d(self.action_values(obs)).astype(np.float64)
        greedy = values.argmax(axis=1)
        if deterministic:
            actions = greedy
        else:
            gen = self._rng if rng is None else rng
            if self.algo == "ppo":
                p = np.exp(values - values.max(axis=1, keepdims=True))
                p /= p.sum(axis=1, keepdims=True)
                u = gen.random((values.shape[0], 1))
                actions = np.minimum((p.cumsum(axis=1) < u).sum(axis=1), self.num_actions - 1)
            else:
                explore = gen.random(values.shape[0]) < self.exploration_rate
                actions = np.where(explore, gen.integers(0, self.num_actions, values.shape[0]),
                                   greedy)
        actions = actions.astype(np.int64)
        return int(actions[0]) if np.ndim(obs) == 1 else actions

    def _observations(self, obs: Any) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        if x.ndim not in (1, 2) or x.shape[-1] != self.obs_dim:
            raise ValueError(f"obs: expected shape ({self.obs_dim},) or (n, {self.obs_dim}) "
                             f"({', '.join(self.variables)}), got {x.shape}")
        return np.atleast_2d(x)

    def _normalized(self, x: np.ndarray) -> np.ndarray:
        """(n, D) float64 -> (n, D) float32, as VecNormalize's ``normalize_obs``."""
        if self.obs_mean is None:
            return x.astype(np.float32)
        out = (x - self.obs_mean) / np.sqrt(self.obs_var + self.norm_epsilon)
        return np.clip(out, -self.clip_obs, self.clip_obs).astype(np.float32)


def save_agents(run: Any, folder: str | Path) -> list[Path]:
    """Write every seed of ``run`` (a :class:`symreward.training.TrainRun` trained with
    ``keep_params=True``) into ``folder/seed<N>/``; returns those folders, in seed order.

    Raises:
        AgentError: a result without weights, or a folder that cannot be written.
    """
    from safetensors.numpy import save_file

    root = Path(folder)
    written = []
    for result in run.results:
        if result.params is None:
            raise AgentError(f"seed {result.seed} has no weights to save: train with "
                             "keep_params=True (train --save does)")
        target = root / f"seed{result.seed}"
        try:
            target.mkdir(parents=True, exist_ok=True)
            tensors = {k: np.ascontiguousarray(v, dtype=np.float32)
                       for k, v in result.params.items()}
            save_file(tensors, str(target / WEIGHTS_FILE), metadata={"format": FORMAT})
            (target / AGENT_FILE).write_text(json.dumps(_description(run, result), indent=2)
                                             + "\n", encoding="utf-8")
        except OSError as exc:
            raise AgentError(f"cannot write the agent of seed {result.seed} into {target}: "
                             f"{exc.strerror or exc}") from None
        written.append(target)
    return written


def _description(run: Any, result: Any) -> dict[str, Any]:
    """``agent.json`` of one seed (see the module docstring)."""
    spec = run.spec
    norm = result.normalization or {}
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "algo": run.algo,
            "env": run.env, "env_params": run.env_params, "env_spec": run.env_spec,
            "variables": list(spec.variables), "num_actions": int(spec.num_actions),
            "activation": _ACTIVATIONS[run.algo], "nets": list(_NETS[run.algo]),
            "observation_normalization": norm.get("obs") and {
                **norm["obs"], "clip_obs": norm["clip_obs"], "epsilon": norm["epsilon"]},
            "normalization": result.normalization,
            "exploration_rate": float(run.config.get("end_e", 0.0)) if run.algo == "dqn" else 0.0,
            "seed": int(result.seed), "total_steps": int(result.total_steps),
            "shaping": run.shaping, "shaping_mode": run.shaping_mode,
            "shaping_clip": list(run.shaping_clip) if run.shaping_clip else None,
            "preset": run.preset, "config": run.config, "versions": run.versions}


def load_agent(path: str | Path) -> Agent:
    """The agent saved in folder ``path`` (``DIR/seed<N>`` of ``train --save DIR``).

    Raises:
        AgentError: a missing, oversized or malformed ``agent.json`` or ``weights.safetensors``,
            or weights whose shapes do not fit the description (the message names the file).
    """
    folder = Path(path)
    if not folder.is_dir():
        raise AgentError(f"{folder}: not a saved agent folder (train --save DIR writes "
                         f"DIR/seed<N>/ with {AGENT_FILE} and {WEIGHTS_FILE})")
    meta = _read_description(folder / AGENT_FILE)
    tensors = _read_weights(folder / WEIGHTS_FILE)
    return _agent_of(meta, tensors, folder)


def _read_bounded(file: Path, limit: int) -> bytes:
    if not file.is_file():
        raise AgentError(f"{file}: missing")
    size = file.stat().st_size
    if size > limit:
        raise AgentError(f"{file}: {size} bytes, more than a saved agent's {limit}")
    return file.read_bytes()


def _read_description(file: Path) -> dict[str, Any]:
    try:
        meta = json.loads(_read_bounded(file, MAX_AGENT_JSON_BYTES).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AgentError(f"{file}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise AgentError(f"{file}: not a symreward agent description (no \"format\": {FORMAT!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise AgentError(f"{file}: format_version {meta.get('format_version')!r}; this symreward "
                         f"reads version {FORMAT_VERSION}")
    if meta.get("algo") not in _NETS:
        raise AgentError(f"{file}: algo {meta.get('algo')!r} (known: {', '.join(_NETS)})")
    variables, actions = meta.get("variables"), meta.get("num_actions")
    if (not isinstance(variables, list) or not variables
            or not all(isinstance(v, str) for v in variables)):
        raise AgentError(f"{file}: \"variables\" must be a non-empty list of names")
    if not isinstance(actions, int) or isinstance(actions, bool) or actions < 1:
        raise AgentError(f"{file}: \"num_actions\" must be a positive integer")
    return meta


def _read_weights(file: Path) -> dict[str, np.ndarray]:
    from safetensors import SafetensorError
    from safetensors.numpy import load

    data = _read_bounded(file, MAX_WEIGHTS_BYTES)
    try:
        tensors = load(data)
    except (SafetensorError, ValueError, TypeError) as exc:
        raise AgentError(f"{file}: not a readable safetensors file ({exc})") from None
    for name, value in tensors.items():
        if value.dtype != np.float32 or not np.isfinite(value).all():
            raise AgentError(f"{file}: tensor {name!r} must be finite float32")
    return tensors


def _agent_of(meta: dict[str, Any], tensors: dict[str, np.ndarray], folder: Path) -> Agent:
    """The :class:`Agent` of a checked description and its weights."""
    algo = meta["algo"]
    net = _NETS[algo][0]
    layers = []
    width = len(meta["variables"])
    while f"{net}.W{len(layers)}" in tensors:
        i = len(layers)
        w, b = tensors[f"{net}.W{i}"], tensors.get(f"{net}.b{i}")
        if w.ndim != 2 or w.shape[0] != width or b is None or b.shape != (w.shape[1],):
            raise AgentError(f"{folder / WEIGHTS_FILE}: {net}.W{i} / {net}.b{i} do not chain "
                             f"from width {width} (got {w.shape} and "
                             f"{None if b is None else b.shape})")
        layers.append((w, b))
        width = w.shape[1]
    if not layers or width != meta["num_actions"]:
        raise AgentError(f"{folder / WEIGHTS_FILE}: network {net!r} must end in "
                         f"{meta['num_actions']} outputs (one per action)")
    norm = meta.get("observation_normalization")
    mean = var = None
    if norm:
        mean, var = (np.asarray(norm.get(k), dtype=np.float64) for k in ("mean", "var"))
        if mean.shape != (len(meta["variables"]),) or var.shape != mean.shape or (var < 0).any():
            raise AgentError(f"{folder / AGENT_FILE}: observation statistics must be one mean "
                             "and one variance >= 0 per variable")
    activation = meta.get("activation", _ACTIVATIONS[algo])
    if activation not in ("tanh", "relu"):
        raise AgentError(f"{folder / AGENT_FILE}: activation {activation!r} (tanh or relu)")
    return Agent(algo=algo, env=str(meta.get("env", "")), variables=tuple(meta["variables"]),
                 num_actions=int(meta["num_actions"]), layers=tuple(layers),
                 activation=activation, obs_mean=mean, obs_var=var,
                 clip_obs=float(norm["clip_obs"]) if norm else 10.0,
                 norm_epsilon=float(norm["epsilon"]) if norm else 1e-8,
                 exploration_rate=float(meta.get("exploration_rate", 0.0)),
                 seed=int(meta.get("seed", 0)), info=meta)
