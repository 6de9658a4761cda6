"""gymnasium registration, gymnasium.make / make_vec and gymnasium's env checker."""

from __future__ import annotations

import importlib
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import symreward
from symreward.envs import VARIANTS, BatchedCartPole, CartPoleParams, resolve_env, variant_env_id
from symreward.envs.gym_api import CartPoleEnv, CartPoleVectorEnv
from symreward.envs.registration import register_gymnasium_envs, registered_env_ids

IDS = [variant_env_id(v) for v in VARIANTS]


def test_every_variant_is_registered() -> None:
    assert "symreward/CartPole-v1" in IDS and "symreward/CartPole-HighGravity-v1" in IDS
    assert registered_env_ids() == tuple(IDS)
    for variant, env_id in zip(VARIANTS, IDS):
        spec = gymnasium.spec(env_id)
        assert spec.max_episode_steps == 500
        assert spec.kwargs == VARIANTS[variant].as_dict()
        assert isinstance(spec.entry_point, str) and isinstance(spec.vector_entry_point, str)


def test_registration_is_idempotent_and_silent() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        register_gymnasium_envs()
        importlib.reload(symreward)
        importlib.reload(importlib.import_module("symreward.envs.registration"))
        register_gymnasium_envs()
    assert [i for i in gymnasium.registry if i.startswith("symreward/")] == IDS


def test_importing_symreward_registers_without_importing_torch() -> None:
    code = (
        "import sys, warnings; warnings.simplefilter('error'); import symreward, importlib;"
        "importlib.reload(symreward); import gymnasium;"
        "assert 'symreward/CartPole-LowGravity-v1' in gymnasium.registry;"
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("env_id", IDS)
def test_make_single_env_passes_check_env(env_id: str) -> None:
    env = gymnasium.make(env_id)
    assert env.spec is not None and env.spec.max_episode_steps == 500
    assert isinstance(env.unwrapped, CartPoleEnv)
    assert env.unwrapped.params == resolve_env(env_id)[1]
    assert env.observation_space == gymnasium.make("CartPole-v1").observation_space
    assert env.action_space == gymnasium.spaces.Discrete(2)
    # gymnasium's own CartPole-v1 draws checker warnings (its Box has infinite bounds); ours may
    # draw those and no others
    assert checker_warnings(env.unwrapped) <= checker_warnings(gymnasium.make("CartPole-v1").unwrapped)


def checker_warnings(env: gymnasium.Env) -> set[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return {str(w.message) for w in caught}


def test_single_env_reproduces_gymnasium_cartpole_v1() -> None:
    """Same seed and actions: same observations, rewards and flags, through the 500-step limit."""
    ours = gymnasium.make("symreward/CartPole-v1")
    theirs = gymnasium.make("CartPole-v1")
    rng = np.random.default_rng(0)
    for seed in range(3):
        a_obs, _ = ours.reset(seed=seed)
        b_obs, _ = theirs.reset(seed=seed)
        np.testing.assert_array_equal(a_obs, b_obs)
        for _ in range(600):
            # a crude balancing policy keeps some episodes long enough to reach truncation
            action = int(b_obs[2] + 0.5 * b_obs[3] > 0) if seed else int(rng.integers(0, 2))
            a_obs, a_rew, a_term, a_trunc, _ = ours.step(action)
            b_obs, b_rew, b_term, b_trunc, _ = theirs.step(action)
            np.testing.assert_allclose(a_obs, b_obs, rtol=1e-6, atol=1e-6)
            assert (a_rew, a_term, a_trunc) == (b_rew, b_term, b_trunc)
            if b_term or b_trunc:
                break
    assert b_trunc  # the balancing policy's last episode ran to the 500-step limit


def test_make_accepts_custom_parameters() -> None:
    env = gymnasium.make("symreward/CartPole-v1", gravity=12.0, tau=0.01)
    assert env.unwrapped.params == CartPoleParams(gravity=12.0, tau=0.01)
    with pytest.raises(ValueError, match="masspole"):
        gymnasium.make("symreward/CartPole-v1", masspole=-1.0)


def test_single_env_errors() -> None:
    env = gymnasium.make("symreward/CartPole-v1").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="valid action"):
        env.step(2)


def make_vec(env_id: str, num_envs: int, **kwargs) -> CartPoleVectorEnv:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # make_vec warns about missing/invalid autoreset metadata
        env = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(env, CartPoleVectorEnv)
    return env


@pytest.mark.parametrize("variant", ["CartPole", "HeavyCart"])
def test_make_vec_gives_the_batched_vector_env(variant: str) -> None:
    env = make_vec(variant_env_id(variant), 5)
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert env.num_envs == 5 and env.params == VARIANTS[variant]
    assert env.single_observation_space == gymnasium.make("CartPole-v1").observation_space
    assert env.action_space == gymnasium.spaces.MultiDiscrete([2] * 5)
    obs, info = env.reset(seed=0)
    assert obs.shape == (5, 4) and obs.dtype == np.float32 and info == {}
    assert env.observation_space.contains(obs)
    obs, rew, term, trunc, info = env.step(env.action_space.sample())
    assert (obs.shape, rew.shape, term.shape, trunc.shape) == ((5, 4), (5,), (5,), (5,))
    assert rew.dtype == np.float32 and term.dtype == np.bool_ and trunc.dtype == np.bool_
    env.close()


def test_make_vec_custom_parameters_and_default_max_steps() -> None:
    env = make_vec("symreward/CartPole-v1", 2, gravity=12.0)
    assert env.params == CartPoleParams(gravity=12.0) and env.max_episode_steps == 500
    assert make_vec("symreward/CartPole-v1", 2, max_episode_steps=7).max_episode_steps == 7


def test_vector_env_same_step_autoreset_infos_and_batched_equivalence() -> None:
    """The vector env is the batched env: same noise and actions, same results; final_obs in infos."""
    n = 16
    env = make_vec("symreward/CartPole-LightPole-v1", n)
    obs, _ = env.reset(seed=123)
    noise_rng = np.random.default_rng(123)  # the vector env draws its noise from np_random
    ref = BatchedCartPole([VARIANTS["LightPole"]] * n)
    ref_obs = ref.reset_states(torch.from_numpy(noise_rng.random((n, 4))))
    np.testing.assert_array_equal(obs, ref_obs.numpy())
    rng = np.random.default_rng(5)
    ends = 0
    for _ in range(120):
        actions = rng.integers(0, 2, size=n)
        obs, rew, term, trunc, info = env.step(actions)
        r = ref.step(torch.from_numpy(actions), torch.from_numpy(noise_rng.random((n, 4))))
        np.testing.assert_array_equal(obs, r.obs.numpy())
        np.testing.assert_array_equal(term, r.terminated.numpy())
        np.testing.assert_array_equal(rew, np.ones(n, dtype=np.float32))
        done = term | trunc
        if done.any():
            ends += int(done.sum())
            np.testing.assert_array_equal(info["_final_obs"], done)
            np.testing.assert_array_equal(info["_final_info"], done)
            for i in range(n):
                if done[i]:
                    np.testing.assert_array_equal(info["final_obs"][i], r.final_obs.numpy()[i])
                    assert not np.array_equal(info["final_obs"][i], obs[i])
                else:
                    assert info["final_obs"][i] is None
        else:
            assert info == {}
    assert ends > 20


def test_vector_env_seeding_is_deterministic() -> None:
    def rollout(seed: int) -> np.ndarray:
        env = make_vec("symreward/CartPole-v1", 4)
        out = [env.reset(seed=seed)[0]]
        for t in range(50):
            out.append(env.step(np.full(4, t % 2))[0])
        return np.stack(out)

    np.testing.assert_array_equal(rollout(1), rollout(1))
    assert not np.array_equal(rollout(1), rollout(2))


def test_vector_env_reset_bounds_option_and_errors() -> None:
    env = make_vec("symreward/CartPole-v1", 64)
    obs, _ = env.reset(seed=0, options={"low": -0.01, "high": 0.01})
    assert np.abs(obs).max() <= 0.01
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="0/1"):
        env.step(np.full(64, 2))
    with pytest.raises(ValueError, match="integer"):
        env.step(np.zeros(64))
    with pytest.raises(RuntimeError, match="reset"):
        make_vec("symreward/CartPole-v1", 2).step(np.zeros(2, dtype=np.int64))
