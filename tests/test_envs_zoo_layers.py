"""The built-in environments' training layers are the RL Baselines3 Zoo's settings (issue 24,
section 3): each layer is derived here from the Zoo's own hyperparameter entries, copied below
as data with their source, so a change on either side shows as a difference.

Not carried by the layers (what D's configs set otherwise, or what has no key here): the Zoo's
``n_timesteps`` (the run's length is the experiment's) and ``policy`` (always an MLP). SB3
behaviours outside the Zoo files that the trainers do not follow: DQN's Huber loss and
``max_grad_norm = 10`` (here MSE, unclipped by default), DQN's target update counted in env
steps (here in trains: ``ceil(target_update_interval / train_freq)``), PPO's
``clip_range_vf = None`` (here ``clip_vloss`` on, CleanRL's) and PPO's bootstrap of truncated
episodes (here truncation ends the return, CleanRL's).
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from symreward.envs.builtin import ENV_SPECS

#: DLR-RM/rl-baselines3-zoo at commit 22e3ff2450fd92033f7f032915e1f64894a09584 (2026-04-23,
#: rl_zoo3/version.txt 2.9.0a2; both files last changed in commit
#: eec15dc22e1ec7167064aae0c1218eefccaf0ff4), hyperparams/ppo.yml and hyperparams/dqn.yml, the
#: entries as written there.
ZOO_SOURCE = ("DLR-RM/rl-baselines3-zoo", "22e3ff2450fd92033f7f032915e1f64894a09584", "2.9.0a2")
ZOO: dict[tuple[str, str], dict[str, Any]] = {
    ("ppo", "MountainCar-v0"): {  # hyperparams/ppo.yml
        "normalize": True, "n_envs": 16, "n_timesteps": 1e6, "policy": "MlpPolicy",
        "n_steps": 16, "gae_lambda": 0.98, "gamma": 0.99, "n_epochs": 4, "ent_coef": 0.0,
    },
    ("ppo", "Acrobot-v1"): {  # hyperparams/ppo.yml
        "normalize": True, "n_envs": 16, "n_timesteps": 1e6, "policy": "MlpPolicy",
        "n_steps": 256, "gae_lambda": 0.94, "gamma": 0.99, "n_epochs": 4, "ent_coef": 0.0,
    },
    ("dqn", "MountainCar-v0"): {  # hyperparams/dqn.yml
        "n_timesteps": 1.2e5, "policy": "MlpPolicy", "learning_rate": 4e-3, "batch_size": 128,
        "buffer_size": 10000, "learning_starts": 1000, "gamma": 0.98,
        "target_update_interval": 600, "train_freq": 16, "gradient_steps": 8,
        "exploration_fraction": 0.2, "exploration_final_eps": 0.07,
        "policy_kwargs": "dict(net_arch=[256, 256])",
    },
    ("dqn", "Acrobot-v1"): {  # hyperparams/dqn.yml
        "n_timesteps": 1e5, "policy": "MlpPolicy", "learning_rate": 6.3e-4, "batch_size": 128,
        "buffer_size": 50000, "learning_starts": 0, "gamma": 0.99,
        "target_update_interval": 250, "train_freq": 4, "gradient_steps": -1,
        "exploration_fraction": 0.12, "exploration_final_eps": 0.1,
        "policy_kwargs": "dict(net_arch=[256, 256])",
    },
}

#: SB3's defaults the Zoo entries leave to it (DLR-RM/stable-baselines3 at commit
#: e05d2dbe6eda0acd0ef2e316e3e4065677add3eb, version 2.9.0a4: stable_baselines3/ppo/ppo.py
#: ``PPO.__init__``, dqn/dqn.py ``DQN.__init__``, common/vec_env/vec_normalize.py).
SB3_SOURCE = ("DLR-RM/stable-baselines3", "e05d2dbe6eda0acd0ef2e316e3e4065677add3eb", "2.9.0a4")
SB3_DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"learning_rate": 3e-4, "batch_size": 64, "clip_range": 0.2, "vf_coef": 0.5,
            "max_grad_norm": 0.5, "n_envs": 1, "normalize": False},
    "dqn": {"n_envs": 1, "gradient_steps": 1},
}
NOT_CARRIED = {"n_timesteps", "policy"}


def _ppo_layer(entry: dict[str, Any]) -> dict[str, Any]:
    z = {**SB3_DEFAULTS["ppo"], **entry}
    batch = z["n_envs"] * z["n_steps"]
    assert batch % z["batch_size"] == 0
    return {
        "training.ppo.num_envs": z["n_envs"], "training.ppo.num_steps": z["n_steps"],
        "training.ppo.num_minibatches": batch // z["batch_size"],
        "training.ppo.update_epochs": z["n_epochs"], "training.ppo.gamma": z["gamma"],
        "training.ppo.gae_lambda": z["gae_lambda"], "training.ppo.ent_coef": z["ent_coef"],
        "training.ppo.learning_rate": z["learning_rate"], "training.ppo.anneal_lr": False,
        "training.ppo.clip_coef": z["clip_range"], "training.ppo.vf_coef": z["vf_coef"],
        "training.ppo.max_grad_norm": z["max_grad_norm"],
        # normalize: true = VecNormalize(norm_obs=True, norm_reward=True, gamma=the algo's)
        "training.ppo.normalize_obs": bool(z["normalize"]),
        "training.ppo.normalize_reward": bool(z["normalize"]),
    }


def _dqn_layer(entry: dict[str, Any]) -> dict[str, Any]:
    z = {**SB3_DEFAULTS["dqn"], **entry}
    kwargs = z["policy_kwargs"]
    assert kwargs.startswith("dict(net_arch=[") and kwargs.endswith("])")
    hidden = [int(v) for v in kwargs[len("dict(net_arch=["):-2].split(",")]
    steps = z["gradient_steps"]
    return {
        "training.dqn.learning_rate": z["learning_rate"],
        "training.dqn.batch_size": z["batch_size"],
        "training.dqn.buffer_size": z["buffer_size"],
        "training.dqn.learning_starts": z["learning_starts"], "training.dqn.gamma": z["gamma"],
        # env steps -> trains (ours count trains), rounded up
        "training.dqn.target_network_frequency": math.ceil(z["target_update_interval"]
                                                           / z["train_freq"]),
        "training.dqn.train_frequency": z["train_freq"],
        # -1: as many gradient steps as the rollout's env steps (train_freq x n_envs)
        "training.dqn.gradient_steps": steps if steps > 0 else z["train_freq"] * z["n_envs"],
        "training.dqn.exploration_fraction": z["exploration_fraction"],
        "training.dqn.end_e": z["exploration_final_eps"], "training.dqn.hidden": hidden,
    }


_KNOWN = {"ppo": {"normalize", "n_envs", "n_steps", "gae_lambda", "gamma", "n_epochs",
                  "ent_coef", "learning_rate", "batch_size", "clip_range", "vf_coef",
                  "max_grad_norm"},
          "dqn": {"learning_rate", "batch_size", "buffer_size", "learning_starts", "gamma",
                  "target_update_interval", "train_freq", "gradient_steps",
                  "exploration_fraction", "exploration_final_eps", "policy_kwargs", "n_envs"}}


@pytest.mark.parametrize("name", ["MountainCar-v0", "Acrobot-v1"])
def test_each_builtin_layer_is_the_zoos_entries(name: str) -> None:
    layer = dict(ENV_SPECS[name].training_layer)
    want: dict[str, Any] = {}
    for algo, derive in (("ppo", _ppo_layer), ("dqn", _dqn_layer)):
        entry = ZOO[(algo, name)]
        unknown = set(entry) - _KNOWN[algo] - NOT_CARRIED
        assert not unknown, f"Zoo keys with no mapping here: {sorted(unknown)}"
        want.update(derive(entry))
    assert layer == want
    assert "Zoo" in ENV_SPECS[name].training_source


def test_the_layers_pin_what_issue_24_needs() -> None:
    mc, ac = ENV_SPECS["MountainCar-v0"].training_layer, ENV_SPECS["Acrobot-v1"].training_layer
    assert mc["training.ppo.normalize_obs"] and mc["training.ppo.normalize_reward"]
    assert mc["training.dqn.gradient_steps"] == 8 and ac["training.dqn.gradient_steps"] == 4
    assert not ENV_SPECS["CartPole"].training_layer  # CartPole: the defaults, unchanged


def test_every_layer_key_is_a_config_key() -> None:
    from symreward.config import load_config

    for name in ("MountainCar-v0", "Acrobot-v1"):
        cfg = load_config(options={"env": name})
        for key, value in ENV_SPECS[name].training_layer.items():
            _, algo, field = key.split(".")
            got = getattr(getattr(cfg.training, algo), field)
            assert (list(got) if isinstance(got, tuple) else got) == value, key
