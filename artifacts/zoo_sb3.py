"""Stable-Baselines3's own DQN at the RL Zoo's settings, on this machine: the reference our
trainers' Zoo reproduction (artifacts/zoo) is compared with, seed for seed.

Needs ``stable-baselines3`` (not a dependency of symreward: ``pip install stable-baselines3``).
Usage: python artifacts/zoo_sb3.py ENV --seeds 0-4 --out DIR; writes DIR/ENV_dqn_sb3.json with,
per seed, the mean and std of 100 deterministic evaluation episodes after training (as
artifacts/zoo_table.py reads ours), the wall time and the package versions. The
hyperparameters are rl-baselines3-zoo's hyperparams/dqn.yml entries (the same values
symreward's env layers carry, tests/test_envs_zoo_layers.py).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

#: rl-baselines3-zoo hyperparams/dqn.yml (n_timesteps and the keyword arguments of DQN).
ZOO_DQN = {
    "MountainCar-v0": (120_000, dict(learning_rate=4e-3, batch_size=128, buffer_size=10_000,
                                     learning_starts=1000, gamma=0.98, target_update_interval=600,
                                     train_freq=16, gradient_steps=8, exploration_fraction=0.2,
                                     exploration_final_eps=0.07,
                                     policy_kwargs=dict(net_arch=[256, 256]))),
    "Acrobot-v1": (100_000, dict(learning_rate=6.3e-4, batch_size=128, buffer_size=50_000,
                                 learning_starts=0, gamma=0.99, target_update_interval=250,
                                 train_freq=4, gradient_steps=-1, exploration_fraction=0.12,
                                 exploration_final_eps=0.1,
                                 policy_kwargs=dict(net_arch=[256, 256]))),
}


def run_seed(env_id: str, seed: int, episodes: int) -> dict:
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    steps, kwargs = ZOO_DQN[env_id]
    start = time.perf_counter()
    model = DQN("MlpPolicy", gym.make(env_id), seed=seed, device="cpu", **kwargs)
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - start
    env = gym.make(env_id)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=10_000 + episode)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    r = np.asarray(returns)
    return {"seed": seed, "steps": steps, "mean_return": float(r.mean()),
            "std_return": float(r.std()), "episodes": episodes, "wall_time_s": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env", choices=sorted(ZOO_DQN))
    parser.add_argument("--seeds", default="0-4", help="first-last")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    first, last = (int(v) for v in args.seeds.split("-"))
    import gymnasium
    import stable_baselines3
    import torch

    path = args.out / f"{args.env}_dqn_sb3.json"
    done = json.loads(path.read_text())["seeds"] if path.exists() else []
    for seed in range(first, last + 1):
        if any(s["seed"] == seed for s in done):
            continue
        done.append(run_seed(args.env, seed, args.episodes))
        args.out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({
            "env": args.env, "algo": "dqn", "library": "stable-baselines3",
            "versions": {"stable-baselines3": stable_baselines3.__version__,
                         "gymnasium": gymnasium.__version__, "torch": torch.__version__},
            "hyperparameters": {k: v for k, v in ZOO_DQN[args.env][1].items()},
            "seeds": done}, indent=1))
        print(json.dumps(done[-1]), flush=True)


if __name__ == "__main__":
    main()
