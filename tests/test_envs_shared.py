"""The batched CartPole, MountainCar and Acrobot share one bookkeeping implementation
(:class:`symreward.envs.classic.BatchedClassicEnv`), and CartPole's torch and C steps still agree
bit for bit through it (resets, truncation, masks, bool actions, the env's own generator)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from symreward.envs import VARIANTS
from symreward.envs.acrobot import BatchedAcrobot
from symreward.envs.cartpole import BatchedCartPole
from symreward.envs.classic import BatchedClassicEnv, StepResult
from symreward.envs.mountaincar import BatchedMountainCar

SHARED = ("reset_states", "step", "observations", "native_rollout_views", "_check_noise",
          "_noise", "_native_kernels", "state", "elapsed", "__repr__")


@pytest.mark.parametrize("cls", [BatchedCartPole, BatchedMountainCar, BatchedAcrobot])
def test_bookkeeping_is_the_base_class_code(cls: type) -> None:
    assert issubclass(cls, BatchedClassicEnv)
    for name in SHARED:
        assert getattr(cls, name) is getattr(BatchedClassicEnv, name), name


def test_cartpole_step_result_is_the_shared_type() -> None:
    from symreward.envs import StepResult as exported
    from symreward.envs.cartpole import StepResult as from_cartpole

    assert exported is from_cartpole is StepResult


def _trajectory(native: bool, action_dtype: torch.dtype) -> list[torch.Tensor]:
    env = BatchedCartPole(list(VARIANTS.values()), seed=5, max_episode_steps=40)
    if not native:
        env._native = False
    elif not env._native_kernels():
        pytest.skip("native kernels unavailable")
    rng = np.random.default_rng(2)
    out = [env.reset_states(torch.from_numpy(rng.random((env.num_envs, 4))))]
    for t in range(120):
        actions = torch.from_numpy(rng.integers(0, 2, env.num_envs)).to(action_dtype)
        if t % 50 == 7:
            mask = torch.from_numpy(rng.random(env.num_envs) < 0.5)
            out.append(env.reset_states(torch.from_numpy(rng.random((env.num_envs, 4))), mask=mask))
        noise = torch.from_numpy(rng.random((env.num_envs, 4))) if t % 3 else None
        result = env.step(actions, noise)
        assert isinstance(result, StepResult)
        out.extend(result)
    out.extend((env.state, env.elapsed))
    return out


@pytest.mark.parametrize("action_dtype", [torch.int64, torch.bool])
def test_cartpole_torch_and_c_steps_agree_bit_for_bit(action_dtype: torch.dtype) -> None:
    torch_path, c_path = _trajectory(False, action_dtype), _trajectory(True, action_dtype)
    assert len(torch_path) == len(c_path)
    for a, b in zip(torch_path, c_path):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert torch.equal(a, b)


def test_cartpole_keeps_its_own_action_rules() -> None:
    """CartPole: any integer other than 1 pushes left (no range check), floats are refused."""
    env = BatchedCartPole([VARIANTS["CartPole"]] * 2, seed=0)
    env.reset_states(torch.zeros(2, 4))
    env.step(torch.tensor([2, -1]))
    with pytest.raises(TypeError, match="integer or bool"):
        env.step(torch.tensor([0.0, 1.0]))
    with pytest.raises(TypeError, match="must be CartPoleParams"):
        BatchedCartPole([object()])  # type: ignore[list-item]
