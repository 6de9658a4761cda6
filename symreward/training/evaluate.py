"""Run a saved agent on a gymnasium environment, unshaped (``symreward evaluate``).

The environment is gymnasium's own: ``symreward/CartPole-v1`` with the variant's physics for
CartPole and its variants (the batched CartPole's gymnasium front end), the gymnasium id the
built-in environment reproduces for MountainCar and Acrobot, and the id itself for ``gym:<id>``.
Episode ``i`` starts from ``env.reset(seed=seed)`` for ``i = 0`` and ``env.reset()`` after, so
a run is a pure function of (agent, environment, episodes, seed), as Stable-Baselines3's
``evaluate_policy`` runs one environment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from symreward.training.agents import Agent, AgentError

__all__ = ["AgentEvaluation", "evaluate_agent", "make_gym_env", "MAX_EVALUATION_EPISODES"]

#: The most episodes one evaluation runs (each at most the env's episode limit).
MAX_EVALUATION_EPISODES = 100_000


@dataclass(frozen=True)
class AgentEvaluation:
    """The unshaped episodes of one evaluation.

    returns: (episodes,) float64 undiscounted environment returns.
    lengths: (episodes,) int64 episode lengths.
    measure, threshold: the environment's success measure ("length" or "return") and
        threshold (:class:`symreward.envs.spec.EnvSpec`).
    """

    env: str
    seed: int
    deterministic: bool
    returns: np.ndarray
    lengths: np.ndarray
    measure: str
    threshold: float

    @property
    def measures(self) -> np.ndarray:
        """(episodes,) the success measure of every episode."""
        return self.lengths.astype(np.float64) if self.measure == "length" else self.returns

    def summary(self) -> dict[str, Any]:
        """JSON-ready: means and standard deviations (ddof=0, as SB3's ``evaluate_policy``)
        and whether the mean measure reaches the threshold."""
        return {"env": self.env, "episodes": int(self.returns.size), "seed": self.seed,
                "deterministic": self.deterministic,
                "mean_return": float(self.returns.mean()), "std_return": float(self.returns.std()),
                "mean_length": float(self.lengths.mean()), "std_length": float(self.lengths.std()),
                "measure": self.measure, "threshold": self.threshold,
                "solved": bool(self.measures.mean() >= self.threshold),
                "returns": [float(r) for r in self.returns],
                "lengths": [int(n) for n in self.lengths]}


def make_gym_env(name: str) -> Any:
    """The gymnasium environment (``gymnasium.Env``) of a symreward environment name.

    Raises:
        ValueError: an unknown environment name.
    """
    import gymnasium

    from symreward.envs import env_spec, resolve_env

    spec = env_spec(name)
    canonical, params = resolve_env(name)
    if spec.gym_api_id:  # this package's front end: the name's physical parameters (variants)
        from symreward.envs.registration import register_gymnasium_envs

        register_gymnasium_envs()
        return gymnasium.make(spec.gym_api_id, **params.as_dict())
    return gymnasium.make(spec.gym_id)


def evaluate_agent(agent: Agent, *, env: str | None = None, episodes: int = 10, seed: int = 0,
                   deterministic: bool = True) -> AgentEvaluation:
    """Run ``agent`` for ``episodes`` episodes of ``env`` (None: the one it was trained on).

    Raises:
        AgentError: the environment's observations or actions do not fit the agent.
        ValueError: an unknown environment.
    """
    from symreward.envs import env_spec, resolve_env

    name = env if env is not None else agent.env
    spec = env_spec(name)
    canonical, _ = resolve_env(name)
    gym_env = make_gym_env(name)
    try:
        _check_fits(agent, gym_env, name)
        returns = np.zeros(episodes, dtype=np.float64)
        lengths = np.zeros(episodes, dtype=np.int64)
        rng = np.random.default_rng(seed)
        for i in range(episodes):
            obs, _ = gym_env.reset(seed=seed if i == 0 else None)
            done = False
            while not done:
                action = agent.predict(obs, deterministic=deterministic, rng=rng)
                obs, reward, terminated, truncated, _ = gym_env.step(action)
                returns[i] += float(reward)
                lengths[i] += 1
                done = terminated or truncated
    finally:
        gym_env.close()
    return AgentEvaluation(env=canonical, seed=seed, deterministic=deterministic,
                           returns=returns, lengths=lengths, measure=spec.measure,
                           threshold=float(spec.threshold))


def _check_fits(agent: Agent, gym_env: Any, name: str) -> None:
    shape = getattr(gym_env.observation_space, "shape", None)
    actions = getattr(gym_env.action_space, "n", None)
    if shape != (agent.obs_dim,) or actions != agent.num_actions:
        raise AgentError(f"the agent (trained on {agent.env}: {agent.obs_dim} observations, "
                         f"{agent.num_actions} actions) does not fit {name} ({shape} "
                         f"observations, {actions} actions)")
