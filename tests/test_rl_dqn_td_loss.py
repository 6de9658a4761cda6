"""DQN's TD loss (``training.dqn.td_loss``, issue 24): the squared error (the thesis's and
CleanRL's, the default) or torch's smooth L1 at beta 1, the loss Stable-Baselines3's DQN
minimises (``F.smooth_l1_loss`` in ``DQN.train``).

The kernels' smooth L1 against autograd is in tests/test_native_sizes.py and
tests/test_rl_fused.py; here: both implementations train alike with it, it reaches the
training (a different run from the squared error's), and the default leaves the stored config
and the fingerprint as they were before the key.
"""

from __future__ import annotations

import numpy as np
import pytest

from symreward.canonical import evaluation_fingerprint
from symreward.config import ConfigError, load_config
from symreward.hyperparams import DQNConfig, config_to_dict
from symreward.native import kernels
from symreward.rl import AgentSpec
from symreward.rl.dqn import train_dqn
from symreward.rl.dqn_impl import dqn_train_grads

needs_kernels = pytest.mark.skipif(kernels() is None, reason="fused kernels not built here")


def _cfg(**kw) -> DQNConfig:
    base = dict(total_timesteps=1200, learning_starts=200, precision="fp32",
                target_network_frequency=7, train_frequency=4)
    base.update(kw)
    return DQNConfig(**base)


@needs_kernels
def test_fused_and_torch_train_alike_with_smooth_l1() -> None:
    agents = [AgentSpec(seed=s) for s in (1, 2, 3)]
    cfg = _cfg(td_loss="smooth_l1")
    fused, ref = (train_dqn(agents, cfg, keep_params=True, implementation=how)
                  for how in ("auto", "torch"))
    for a, b in zip(fused, ref):
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        np.testing.assert_allclose(a.update_metrics["td_loss"], b.update_metrics["td_loss"],
                                   rtol=1e-4, atol=1e-5)
        for key in a.params:
            np.testing.assert_allclose(a.params[key], b.params[key], rtol=0, atol=1e-5)


@pytest.mark.parametrize("implementation", ["torch", "auto"])
def test_the_loss_reaches_the_training(implementation: str) -> None:
    agent = [AgentSpec(seed=4)]
    mse, l1 = (train_dqn(agent, _cfg(td_loss=loss), keep_params=True,
                         implementation=implementation)[0] for loss in ("mse", "smooth_l1"))
    assert any(not np.array_equal(mse.params[k], l1.params[k]) for k in mse.params)
    # the first train sees the same minibatch and weights: smooth L1 <= half the squared error,
    # equal where every |err| < 1 (CartPole's first errors sit near -1, the reward)
    first_l1, first_mse = l1.update_metrics["td_loss"][0], mse.update_metrics["td_loss"][0]
    assert 0.4 * first_mse < first_l1 <= 0.5 * first_mse * (1 + 1e-6)


def test_smooth_l1_by_hand() -> None:
    """One agent, two rows: errors 0.5 and -3 give losses 0.125 and 2.5 (mean 1.3125) and
    output gradients 0.5 / 2 and -1 / 2."""
    import torch

    from symreward.rl.network import StackedMLP

    net = StackedMLP(1, (1, 1, 1, 2), activation="relu")
    target = StackedMLP(1, (1, 1, 1, 2), activation="relu")
    with torch.no_grad():
        net.flat.zero_()
        target.flat.zero_()
        net.params[5][0, 0, 0] = 1.0  # Q(., 0) = 1, Q(., 1) = 0 whatever the input
        # rows: obs, next_obs, action, reward, terminated
        batch = torch.tensor([[[0.0, 0.0, 0.0, 0.5, 1.0], [0.0, 0.0, 1.0, 3.0, 1.0]]])
        loss, q = dqn_train_grads(net, target, batch, 0.99, td_loss="smooth_l1")
    assert loss.item() == pytest.approx(1.3125)
    assert q.item() == pytest.approx(0.5)
    # d loss / d b3 = mean over rows of d loss / d Q(row, action)
    assert net.grads[5].flatten().tolist() == pytest.approx([0.25, -0.5])


def test_the_default_is_the_squared_error_and_stores_as_before() -> None:
    assert DQNConfig().td_loss == "mse"
    assert "td_loss" not in config_to_dict(DQNConfig())
    assert config_to_dict(DQNConfig(td_loss="smooth_l1"))["td_loss"] == "smooth_l1"
    before = load_config(overrides=["training.algo=dqn"])
    same = load_config(overrides=["training.algo=dqn", "training.dqn.td_loss=mse"])
    other = load_config(overrides=["training.algo=dqn", "training.dqn.td_loss=smooth_l1"])
    fp = [evaluation_fingerprint(c, env_variant="CartPole") for c in (before, same, other)]
    assert fp[0] == fp[1] != fp[2]


def test_an_unknown_loss_is_refused() -> None:
    with pytest.raises(ConfigError, match="training.dqn.td_loss.*mse.*smooth_l1"):
        load_config(overrides=["training.algo=dqn", "training.dqn.td_loss=huber"])
