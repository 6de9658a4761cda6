"""BatchedCartPole against gymnasium's CartPole-v1, step by step, on every variant.

Tolerance: next float64 states agree with gymnasium's to ``STATE_TOL`` absolute and relative
(measured: max 2.2e-16, i.e. one rounding of cos/sin; most steps are bit-identical); rewards,
terminated and truncated are exactly equal; float32 observations agree to one float32 rounding.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch

from symreward.envs import VARIANTS, BatchedCartPole, CartPoleParams, StepResult
from symreward.envs.cartpole import THETA_THRESHOLD, X_THRESHOLD

STATE_TOL = 1e-12
CUSTOM = CartPoleParams(gravity=12.0, masscart=0.7, masspole=0.35, length=0.8, force_mag=6.5, tau=0.01)
ALL_PARAMS = {**VARIANTS, "Custom": CUSTOM}


def gym_cartpole(params: CartPoleParams):
    """gymnasium's own CartPoleEnv with its physics attributes overwritten."""
    env = gymnasium.make("CartPole-v1").unwrapped
    for name, value in params.as_dict().items():
        setattr(env, name, value)
    # derived in gymnasium's __init__; recompute exactly as it does
    env.total_mass = env.masspole + env.masscart
    env.polemass_length = env.masspole * env.length
    return env


def gym_steps(params_list, states: np.ndarray, actions: np.ndarray):
    """Step one gymnasium env per row from ``states`` (B, 4) with ``actions`` (B,)."""
    envs = {p: gym_cartpole(p) for p in set(params_list)}
    next_states = np.empty_like(states)
    obs = np.empty(states.shape, dtype=np.float32)
    rewards = np.empty(len(states))
    terminated = np.empty(len(states), dtype=bool)
    truncated = np.empty(len(states), dtype=bool)
    for i, p in enumerate(params_list):
        env = envs[p]
        env.state = states[i].copy()
        env.steps_beyond_terminated = None
        obs[i], rewards[i], terminated[i], truncated[i], _ = env.step(int(actions[i]))
        next_states[i] = env.state
    return next_states, obs, rewards, terminated, truncated


def batch_of_all(per_variant: int) -> list[CartPoleParams]:
    return [p for p in ALL_PARAMS.values() for _ in range(per_variant)]


def test_dynamics_match_gymnasium_on_random_states_every_variant() -> None:
    """Wide random states (both sides of both thresholds) for every variant: 9 x 400 steps."""
    params = batch_of_all(400)
    rng = np.random.default_rng(0)
    lo = np.array([-1.2 * X_THRESHOLD, -3.0, -1.5 * THETA_THRESHOLD, -3.5])
    states = rng.uniform(lo, -lo, size=(len(params), 4))
    actions = rng.integers(0, 2, size=len(params))
    env = BatchedCartPole(params)
    next_state, terminated = env.dynamics(torch.from_numpy(states), torch.from_numpy(actions))
    g_next, g_obs, _, g_term, _ = gym_steps(params, states, actions)
    np.testing.assert_allclose(next_state.numpy(), g_next, rtol=STATE_TOL, atol=STATE_TOL)
    np.testing.assert_array_equal(terminated.numpy(), g_term)
    assert 0.2 < g_term.mean() < 0.8  # both outcomes are exercised
    np.testing.assert_allclose(next_state.to(torch.float32).numpy(), g_obs, rtol=1e-7, atol=1e-9)


def test_trajectories_match_gymnasium_every_variant() -> None:
    """Batched rollouts with autoreset; gymnasium restarted from each pre-step state.

    9 parameter sets x 24 envs x 60 steps = 12,960 compared steps, covering resets and episode ends.
    """
    params = batch_of_all(24)
    rng = np.random.default_rng(1)
    env = BatchedCartPole(params)
    env.reset_states(torch.from_numpy(rng.random((len(params), 4))))
    worst = 0.0
    ended = 0
    for _ in range(60):
        before = env.state.numpy().copy()
        actions = rng.integers(0, 2, size=len(params))
        result = env.step(torch.from_numpy(actions), torch.from_numpy(rng.random((len(params), 4))))
        g_next, g_obs, g_rew, g_term, _ = gym_steps(params, before, actions)
        final = result.final_obs.numpy()
        np.testing.assert_allclose(final, g_obs, rtol=1e-7, atol=1e-9)
        np.testing.assert_array_equal(result.terminated.numpy(), g_term)
        np.testing.assert_array_equal(result.reward.numpy(), g_rew.astype(np.float32))
        assert not result.truncated.any()
        # where no episode ended, the float64 state is gymnasium's next state
        alive = ~g_term
        np.testing.assert_allclose(env.state.numpy()[alive], g_next[alive], rtol=STATE_TOL, atol=STATE_TOL)
        worst = max(worst, float(np.abs(env.state.numpy()[alive] - g_next[alive]).max(initial=0.0)))
        ended += int(g_term.sum())
    assert ended > 100  # plenty of terminations and autoresets were compared
    assert worst <= STATE_TOL


def test_free_running_base_env_matches_gymnasium_make_with_same_seed() -> None:
    """Same seed, same actions: whole episodes of gymnasium.make('CartPole-v1') are reproduced."""
    for seed in range(5):
        genv = gymnasium.make("CartPole-v1")
        g_obs, _ = genv.reset(seed=seed)
        env = BatchedCartPole([VARIANTS["CartPole"]])
        obs = env.reset_states(torch.from_numpy(np.random.default_rng(seed).random((1, 4))))
        np.testing.assert_array_equal(obs.numpy()[0], g_obs)
        np.testing.assert_array_equal(env.state.numpy()[0], genv.unwrapped.state)
        rng = np.random.default_rng(100 + seed)
        for t in range(1, 501):
            a = int(rng.integers(0, 2))
            g_obs, g_rew, g_term, g_trunc, _ = genv.step(a)
            result = env.step(torch.tensor([a]), torch.zeros(1, 4, dtype=torch.float64))
            np.testing.assert_allclose(result.final_obs.numpy()[0], g_obs, rtol=1e-6, atol=1e-7)
            assert (bool(result.terminated[0]), bool(result.truncated[0])) == (g_term, g_trunc)
            assert float(result.reward[0]) == g_rew
            if g_term or g_trunc:
                assert int(result.episode_length[0]) == t
                break


def test_truncation_at_500_steps_like_gymnasium_time_limit() -> None:
    genv = gymnasium.make("CartPole-v1")
    genv.reset(seed=0)
    env = BatchedCartPole([VARIANTS["CartPole"], VARIANTS["HighGravity"]])
    env.reset_states(torch.full((2, 4), 0.5, dtype=torch.float64))
    upright = torch.zeros(2, 4, dtype=torch.float64)
    for t in range(1, 501):
        env.state = upright  # keep the pole up so only the time limit can end the episode
        genv.unwrapped.state = np.zeros(4)
        result = env.step(torch.tensor([t % 2, 1 - t % 2]), torch.full((2, 4), 0.5))
        _, _, g_term, g_trunc, _ = genv.step(t % 2)
        assert not result.terminated.any() and not g_term
        assert bool(result.truncated[0]) == g_trunc == (t == 500)
        assert result.truncated.tolist() == [t == 500] * 2
        if t < 500:
            assert result.episode_length.tolist() == [0, 0]
            assert env.elapsed.tolist() == [t, t]
    assert result.episode_length.tolist() == [500, 500]
    assert env.elapsed.tolist() == [0, 0]
    np.testing.assert_array_equal(result.obs.numpy(), np.zeros((2, 4), dtype=np.float32))  # reset: -0.05 + 0.1 * 0.5
    assert result.reward.tolist() == [1.0, 1.0]


def test_termination_on_the_last_step_sets_both_flags_like_gymnasium() -> None:
    genv = gymnasium.make("CartPole-v1")
    env = BatchedCartPole([VARIANTS["CartPole"]])
    env.reset_states(torch.zeros(1, 4, dtype=torch.float64))
    env.elapsed = torch.tensor([499])
    falling = np.array([0.0, 0.0, THETA_THRESHOLD, 1.0])
    env.state = torch.from_numpy(falling)[None]
    # bring gymnasium's TimeLimit to step 499 by stepping, then set the falling state
    genv.reset(seed=0)
    for _ in range(499):
        genv.unwrapped.state = np.zeros(4)
        genv.step(0)
    genv.unwrapped.state = falling.copy()
    _, _, g_term, g_trunc, _ = genv.step(1)
    result = env.step(torch.tensor([1]))
    assert (g_term, g_trunc) == (True, True)
    assert (bool(result.terminated[0]), bool(result.truncated[0])) == (True, True)
    assert int(result.episode_length[0]) == 500


def test_autoreset_same_step_uses_caller_noise_only_where_done() -> None:
    env = BatchedCartPole([VARIANTS["CartPole"]] * 3)
    env.reset_states(torch.full((3, 4), 0.5, dtype=torch.float64))
    start = torch.tensor([[0.0, 0.0, 0.0, 0.0], [2.39, 5.0, 0.0, 0.0], [0.0, 0.0, -0.2, -4.0]],
                         dtype=torch.float64)
    env.state = start
    env.elapsed = torch.tensor([10, 20, 30])
    noise = torch.tensor([[0.0] * 4, [1.0 - 2**-53] * 4, [0.25, 0.5, 0.75, 0.0]], dtype=torch.float64)
    result = env.step(torch.tensor([1, 1, 0]), noise)
    assert isinstance(result, StepResult)
    expected_next, expected_term = env.dynamics(start, torch.tensor([1, 1, 0]))
    assert result.terminated.tolist() == expected_term.tolist() == [False, True, True]
    assert result.truncated.tolist() == [False, False, False]
    torch.testing.assert_close(result.final_obs, expected_next.to(torch.float32), rtol=0, atol=0)
    assert result.episode_length.tolist() == [0, 21, 31]
    assert env.elapsed.tolist() == [11, 0, 0]
    assert result.obs.dtype == torch.float32 and result.reward.dtype == torch.float32
    torch.testing.assert_close(result.obs[0], result.final_obs[0], rtol=0, atol=0)
    torch.testing.assert_close(env.state[0], expected_next[0], rtol=0, atol=0)
    reset_rows = -0.05 + 0.1 * noise[1:]
    torch.testing.assert_close(env.state[1:], reset_rows, rtol=0, atol=0)
    torch.testing.assert_close(result.obs[1:], reset_rows.to(torch.float32), rtol=0, atol=0)


def test_reset_matches_gymnasium_seeded_reset_bit_for_bit() -> None:
    for seed in [0, 1, 7, 12345]:
        genv = gymnasium.make("CartPole-v1")
        g_obs, _ = genv.reset(seed=seed)
        env = BatchedCartPole([VARIANTS["LongPole"]])
        obs = env.reset_states(torch.from_numpy(np.random.default_rng(seed).random((1, 4))))
        np.testing.assert_array_equal(env.state.numpy()[0], genv.unwrapped.state)
        np.testing.assert_array_equal(obs.numpy()[0], g_obs)


def test_reset_distribution_bounds() -> None:
    n = 20_000
    env = BatchedCartPole([VARIANTS["CartPole"]] * n)
    obs = env.reset_states(torch.rand((n, 4), dtype=torch.float64, generator=torch.Generator().manual_seed(0)))
    state = env.state
    assert obs.shape == (n, 4) and obs.dtype == torch.float32
    assert state.min() >= -0.05 and state.max() < 0.05
    assert state.min() < -0.0499 and state.max() > 0.0499  # the whole interval is covered
    assert state.mean(0).abs().max() < 0.002  # U(-0.05, 0.05): std of the mean ~ 2e-4
    assert env.elapsed.eq(0).all()
    u = np.array([0.0, 0.5, 0.999, 1 - 2**-53])
    env.reset_states(torch.from_numpy(np.tile(u, (n, 1))))
    # the same arithmetic as numpy's Generator.uniform(-0.05, 0.05): low + (high - low) * u
    np.testing.assert_array_equal(env.state.numpy()[0], -0.05 + (0.05 - -0.05) * u)
    assert env.state[0, 0] == -0.05 and env.state[0, 3] <= 0.05


def test_partial_reset_with_mask() -> None:
    env = BatchedCartPole([VARIANTS["CartPole"]] * 2)
    env.reset_states(torch.zeros(2, 4))
    env.step(torch.tensor([1, 1]))
    before = env.state.clone()
    obs = env.reset_states(torch.ones(2, 4) * 0.5, mask=torch.tensor([False, True]))
    torch.testing.assert_close(env.state[0], before[0], rtol=0, atol=0)
    assert env.state[1].abs().max() < 1e-17
    assert env.elapsed.tolist() == [1, 0]
    assert obs.shape == (2, 4)


def test_rows_do_not_depend_on_the_batch() -> None:
    """Env i of a big mixed batch equals the same env alone (bit for bit)."""
    params = batch_of_all(16)
    rng = np.random.default_rng(3)
    steps = 40
    actions = rng.integers(0, 2, size=(steps, len(params)))
    noise = rng.random((steps + 1, len(params), 4))
    big = BatchedCartPole(params)
    big.reset_states(torch.from_numpy(noise[0]))
    big_obs = []
    for t in range(steps):
        big_obs.append(big.step(torch.from_numpy(actions[t]), torch.from_numpy(noise[t + 1])).obs)
    for i in [0, 17, len(params) - 1]:
        alone = BatchedCartPole([params[i]])
        alone.reset_states(torch.from_numpy(noise[0, i : i + 1]))
        for t in range(steps):
            r = alone.step(torch.from_numpy(actions[t, i : i + 1]), torch.from_numpy(noise[t + 1, i : i + 1]))
            torch.testing.assert_close(r.obs[0], big_obs[t][i], rtol=0, atol=0)


def test_default_generator_is_seeded() -> None:
    def run(seed: int) -> torch.Tensor:
        env = BatchedCartPole([VARIANTS["CartPole"]] * 8, seed=seed)
        env.reset_states(torch.zeros(8, 4))
        return torch.stack([env.step(torch.ones(8, dtype=torch.int64)).obs for _ in range(30)])

    torch.testing.assert_close(run(3), run(3), rtol=0, atol=0)
    assert not torch.equal(run(3), run(4))


def test_input_errors() -> None:
    with pytest.raises(ValueError, match="at least one"):
        BatchedCartPole([])
    with pytest.raises(TypeError, match="CartPoleParams"):
        BatchedCartPole([{"gravity": 9.8}])  # type: ignore[list-item]
    env = BatchedCartPole([VARIANTS["CartPole"]] * 2)
    with pytest.raises(RuntimeError, match="reset_states"):
        env.step(torch.tensor([0, 1]))
    with pytest.raises(ValueError, match=r"\(2, 4\)"):
        env.reset_states(torch.zeros(3, 4))
    with pytest.raises(TypeError, match="floating"):
        env.reset_states(torch.zeros(2, 4, dtype=torch.int64))
    env.reset_states(torch.zeros(2, 4))
    with pytest.raises(ValueError, match=r"\(2,\)"):
        env.step(torch.tensor([0, 1, 1]))
    with pytest.raises(TypeError, match="integer"):
        env.step(torch.tensor([0.0, 1.0]))
    with pytest.raises(ValueError, match=r"\(2, 4\)"):
        env.step(torch.tensor([0, 1]), torch.zeros(1, 4))
    with pytest.raises(ValueError, match="shape"):
        env.state = torch.zeros(4)


def test_bool_actions_mean_push_right() -> None:
    """The RL code samples actions as bool tensors; True must be gymnasium's action 1."""
    env = BatchedCartPole([VARIANTS["HeavyPole"]] * 4)
    state = torch.from_numpy(np.random.default_rng(9).uniform(-0.1, 0.1, (4, 4)))
    as_bool, _ = env.dynamics(state, torch.tensor([True, False, True, False]))
    as_int, _ = env.dynamics(state, torch.tensor([1, 0, 1, 0]))
    torch.testing.assert_close(as_bool, as_int, rtol=0, atol=0)
    assert not torch.equal(as_int[0], env.dynamics(state, torch.tensor([0, 0, 1, 0]))[0][0])
