"""Potential-based shaping (Ng, Harada & Russell 1999) and the recorded shaping statistics."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from symreward.envs.cartpole import THETA_THRESHOLD, X_THRESHOLD
from symreward.envs.params import CartPoleParams
from symreward.expr import evaluate_numpy, parse_expr
from symreward.rl import AgentSpec, DQNConfig, PPOConfig, Shaping, train_population
from symreward.rl.dqn import train_dqn
from symreward.rl.ppo import train_ppo
from symreward.rl.shaping import PopulationShaping, potential_term

GAMMA = 0.9

# -- a hand-made MDP ---------------------------------------------------------------------------
# A 5-state chain: states 0..3 are ordinary, 4 is terminal (absorbing, no reward). Action 0
# moves left (state 0 stays), action 1 moves right with probability 0.8 (else stays). Entering
# the terminal state pays 5; staying in state 0 pays 0.3 (a loop worth 3); every step else 0.
# The optimal policy goes right everywhere.
N_STATES, TERMINAL = 5, 4


def _chain() -> tuple[np.ndarray, np.ndarray]:
    """P[s, a, s'] and R[s, a, s']."""
    P = np.zeros((N_STATES, 2, N_STATES))
    R = np.zeros((N_STATES, 2, N_STATES))
    for s in range(TERMINAL):
        P[s, 0, max(s - 1, 0)] = 1.0
        P[s, 1, s + 1] += 0.8
        P[s, 1, s] += 0.2
    P[TERMINAL, :, TERMINAL] = 1.0
    R[:TERMINAL, :, TERMINAL] = 5.0
    R[0, 0, 0] = 0.3
    return P, R


def _shaped(R: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """R + gamma Phi(s') - Phi(s) through the trainers' function, Phi(terminal) = 0; no reward
    at all once in the absorbing terminal state."""
    s = np.arange(N_STATES)[:, None, None]
    s2 = np.arange(N_STATES)[None, None, :]
    term = torch.from_numpy(np.broadcast_to(s2 == TERMINAL, R.shape).copy())
    phi_s = torch.from_numpy(np.broadcast_to(phi[s], R.shape).copy())
    phi_s2 = torch.from_numpy(np.broadcast_to(phi[s2], R.shape).copy())
    F = potential_term(phi_s, phi_s2, term, GAMMA).numpy()
    F[TERMINAL] = 0.0
    return R + F


def _q_values(P: np.ndarray, R: np.ndarray, iters: int = 2000) -> np.ndarray:
    """Optimal Q by value iteration; the terminal state's value is 0."""
    V = np.zeros(N_STATES)
    for _ in range(iters):
        Q = (P * (R + GAMMA * V[None, None, :])).sum(-1)
        V = Q.max(1)
        V[TERMINAL] = 0.0
    return Q


def _policy_value(P: np.ndarray, R: np.ndarray, policy: tuple[int, ...]) -> np.ndarray:
    """V^pi (exact linear solve) of a deterministic policy over the non-terminal states."""
    idx = np.arange(TERMINAL)
    Pp = P[idx, list(policy)][:, :TERMINAL]
    r = (P[idx, list(policy)] * R[idx, list(policy)]).sum(-1)
    return np.linalg.solve(np.eye(TERMINAL) - GAMMA * Pp, r)


def test_potential_shaping_keeps_the_optimal_policy_of_a_toy_mdp() -> None:
    P, R = _chain()
    best = _q_values(P, R)[:TERMINAL].argmax(1)
    np.testing.assert_array_equal(best, [1, 1, 1, 1])
    rng = np.random.default_rng(7)
    for _ in range(20):
        phi = np.append(rng.normal(0.0, 5.0, TERMINAL), rng.normal())  # terminal's value unused
        shaped = _q_values(P, _shaped(R, phi))[:TERMINAL]
        np.testing.assert_array_equal(shaped.argmax(1), best)
        # and the shaped Q is the unshaped one minus Phi(s), action by action
        np.testing.assert_allclose(shaped, _q_values(P, R)[:TERMINAL] - phi[:TERMINAL, None],
                                   atol=1e-9)
    # an additive term can change it: a bonus for staying left makes the loop optimal
    bonus = R.copy()
    bonus[:TERMINAL, :, :TERMINAL] += 0.5
    assert not np.array_equal(_q_values(P, bonus)[:TERMINAL].argmax(1), best)


def test_a_constant_potential_shifts_every_policys_return_by_minus_phi_s0() -> None:
    P, R = _chain()
    c = 2.5
    phi = np.full(N_STATES, c)  # Phi(terminal) is 0 by the shaping's definition, not by phi
    # every deterministic policy, the never-terminating "always left" one included
    for policy in itertools.product((0, 1), repeat=TERMINAL):
        plain = _policy_value(P, R, policy)
        shaped = _policy_value(P, _shaped(R, phi), policy)
        np.testing.assert_allclose(shaped - plain, -c, atol=1e-9)


def test_terminal_potential_must_be_zero_for_the_constant_shift() -> None:
    """Without Phi(terminal) = 0 (the bug the trainers must not have), the shift depends on the
    policy: it is -c (1 - gamma^T) for a policy that ends after T steps."""
    P, R = _chain()
    c = 2.5
    wrong = R + (GAMMA * c - c)  # gamma Phi(s') - Phi(s) with Phi(terminal) = c
    wrong[TERMINAL] = 0.0
    shifts = {round(float((_policy_value(P, wrong, p) - _policy_value(P, R, p))[0]), 6)
              for p in itertools.product((0, 1), repeat=TERMINAL)}
    assert len(shifts) > 1


# -- the trainers -----------------------------------------------------------------------------

PHI = "add(mul(theta, 10), abs(x))"


class SpyShaping(PopulationShaping):
    """Records every batch of transitions the trainer hands to :meth:`term` and its answer."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.calls: list[dict[str, np.ndarray]] = []

    def term(self, obs, next_obs, terminated, *, agent_dim, gamma):
        out = super().term(obs, next_obs, terminated, agent_dim=agent_dim, gamma=gamma)
        self.calls.append({"obs": obs.movedim(agent_dim, 0).clone().numpy(),
                           "next": next_obs.movedim(agent_dim, 0).clone().numpy(),
                           "term": terminated.movedim(agent_dim, 0).clone().numpy(),
                           "out": out.movedim(agent_dim, 0).clone().numpy(), "gamma": gamma})
        return out


def _phi(states: np.ndarray) -> np.ndarray:
    flat = states.reshape(-1, 4).astype(np.float64)
    return evaluate_numpy(parse_expr(PHI), flat).reshape(states.shape[:-1])


def _out_of_bounds(states: np.ndarray, slack: float = 0.0) -> np.ndarray:
    return ((np.abs(states[..., 0]) > X_THRESHOLD + slack)
            | (np.abs(states[..., 2]) > THETA_THRESHOLD + slack))


def _check_termination(term: np.ndarray, nxt: np.ndarray) -> None:
    """terminated exactly where s' left the bounds (float32 observations: 1e-6 slack), so a
    truncated step (s' inside the bounds) is never treated as terminal."""
    assert not (term & ~_out_of_bounds(nxt, -1e-6)).any()
    assert not (~term & _out_of_bounds(nxt, 1e-6)).any()


def _check_calls(spy: SpyShaping, gamma: float) -> int:
    """gamma Phi(s') - Phi(s) for the potential agent (0), Phi(s') zeroed exactly on termination
    (not on truncation); the additive agent (1) gets Phi(s'); the unshaped one (2) 0.
    Returns the number of terminations seen."""
    terminations = 0
    for c in spy.calls:
        assert c["gamma"] == gamma
        obs, nxt, term = c["obs"], c["next"], c["term"]
        _check_termination(term, nxt)
        want = gamma * np.where(term[0], 0.0, _phi(nxt[0])) - _phi(obs[0])
        np.testing.assert_allclose(c["out"][0], want, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(c["out"][1], _phi(nxt[1]), rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(c["out"][2], 0.0)
        terminations += int(term[0].sum())
    return terminations


def _agents(env: CartPoleParams) -> list[AgentSpec]:
    tree = parse_expr(PHI)
    return [AgentSpec(seed=1, shaping=Shaping(tree=tree, mode="potential"), env=env),
            AgentSpec(seed=1, shaping=Shaping(tree=tree), env=env),
            AgentSpec(seed=1, env=env)]


def test_ppo_potential_reward_is_gamma_phi_next_minus_phi_with_terminal_zero() -> None:
    slow = CartPoleParams(tau=0.0012)  # a small time step: episodes both end and reach 500 steps
    agents = _agents(slow)
    cfg = PPOConfig(total_timesteps=8 * 512, gamma=0.97)
    spy = SpyShaping([a.shaping for a in agents], device=torch.device("cpu"))
    results = train_ppo(agents, cfg, shaping=spy)
    terminations = _check_calls(spy, 0.97)
    assert terminations > 0
    assert (results[0].episode_lengths == 500).any()  # truncations were part of the check
    # s is the state acted on: within an episode, one step's s' is the next step's s
    obs = np.concatenate([c["obs"][0] for c in spy.calls], 0)  # (T_total, E, 4)
    nxt = np.concatenate([c["next"][0] for c in spy.calls], 0)
    terminated = np.concatenate([c["term"][0] for c in spy.calls], 0)
    same = np.all(np.isclose(nxt[:-1], obs[1:]), -1)
    assert same[~terminated[:-1]].mean() > 0.95  # all but the truncation resets
    assert not same[terminated[:-1]].any()  # a termination resets the env
    # the recorded statistics are those of the terms handed out
    terms = np.concatenate([c["out"][0].reshape(-1) for c in spy.calls]).astype(np.float64)
    assert results[0].shaping_mean == pytest.approx(terms.mean(), rel=1e-6)
    assert results[0].shaping_std == pytest.approx(terms.std(), rel=1e-6)
    assert (results[2].shaping_mean, results[2].shaping_std) == (0.0, 0.0)


def test_dqn_potential_reward_is_gamma_phi_next_minus_phi_with_terminal_zero() -> None:
    agents = _agents(CartPoleParams(tau=0.0004))
    cfg = DQNConfig(total_timesteps=3000, learning_starts=500, buffer_size=1000, gamma=0.95)
    spy = SpyShaping([a.shaping for a in agents], device=torch.device("cpu"))
    results = train_dqn(agents, cfg, shaping=spy)
    terminations = _check_calls(spy, 0.95)
    assert terminations > 0
    assert (results[0].episode_lengths == 500).any()  # a truncation among them
    terms = np.concatenate([c["out"][0].reshape(-1) for c in spy.calls]).astype(np.float64)
    assert results[0].shaping_mean == pytest.approx(terms.mean(), rel=1e-6)


def test_potential_and_additive_agents_learn_differently_but_track_unshaped_returns() -> None:
    tree = parse_expr(PHI)
    agents = [AgentSpec(seed=4, shaping=Shaping(tree=tree, mode=m)) for m in ("additive", "potential")]
    add, pot = train_population("ppo", agents, config=PPOConfig(total_timesteps=4 * 512))
    np.testing.assert_array_equal(pot.episode_returns, pot.episode_lengths.astype(float))
    assert add.shaping_mean != pytest.approx(pot.shaping_mean)
    with pytest.raises(ValueError, match="mode"):
        Shaping(tree=tree, mode="multiplicative")


def test_constant_shaping_is_recorded_as_a_pure_rescale() -> None:
    agents = [AgentSpec(seed=2, shaping=Shaping(tree=parse_expr("-0.8"))), AgentSpec(seed=2)]
    for algo, cfg in (("ppo", PPOConfig(total_timesteps=2 * 512)),
                      ("dqn", DQNConfig(total_timesteps=700, learning_starts=500, buffer_size=600))):
        const, plain = train_population(algo, agents, config=cfg)
        assert const.shaping_mean == pytest.approx(-0.8, abs=1e-6)
        assert const.shaping_std == pytest.approx(0.0, abs=1e-6)
        assert (plain.shaping_mean, plain.shaping_std) == (0.0, 0.0)


def test_shaping_statistics_keep_their_precision_for_a_large_mean() -> None:
    sh = PopulationShaping([Shaping(tree=parse_expr("x"))] * 2, device=torch.device("cpu"))
    rng = np.random.default_rng(0)
    data = 1e4 + 1e-2 * rng.standard_normal((2, 1000))
    for i in range(0, 1000, 10):
        sh.record(torch.from_numpy(data[:, i:i + 10]), agent_dim=0)
    mean, std = sh.stats()
    np.testing.assert_allclose(mean, data.mean(1), rtol=1e-12)
    np.testing.assert_allclose(std, data.std(1), rtol=1e-6)
