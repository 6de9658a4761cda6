"""The generic gymnasium adapter (symreward.envs.adapter, issue 13 section 3): a custom
environment registered here through ``evolve`` / ``train``, gymnasium's own Acrobot-v1 through
the adapter against the fast BatchedAcrobot, and the one-line errors."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from gymnasium import spaces
from gymnasium.utils import seeding

from cli import main
from symreward.envs.acrobot import BatchedAcrobot
from symreward.envs.adapter import NO_THRESHOLD, BatchedGymEnv, GymEnvParams, episode_seeds, gym_spec
from symreward.envs.spec import env_spec

TOY_ID = "SymrewardToyTrack-v0"


class ToyTrack(gymnasium.Env):
    """A point on a line: actions push left / nothing / right; +1 and the end at x >= 1, -0.01
    per step otherwise. Observation (x, v): x bounded, v unbounded (the quantile fallback)."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(np.array([-2.0, -np.inf], dtype=np.float32),
                                            np.array([2.0, np.inf], dtype=np.float32))
        self.action_space = spaces.Discrete(3)
        self.state = np.zeros(2)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.state = np.array([self.np_random.uniform(-0.5, 0.5), 0.0])
        return self.state.astype(np.float32), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        x, v = self.state
        v = 0.9 * v + 0.05 * (int(action) - 1) + 0.01 * self.np_random.standard_normal()
        x = float(np.clip(x + v, -2.0, 2.0))
        self.state = np.array([x, v])
        done = x >= 1.0
        return self.state.astype(np.float32), 1.0 if done else -0.01, done, False, {}


class ImageObs(ToyTrack):
    def __init__(self) -> None:
        super().__init__()
        self.observation_space = spaces.Box(0, 255, (8, 8, 3), dtype=np.uint8)


class DictObs(ToyTrack):
    def __init__(self) -> None:
        super().__init__()
        self.observation_space = spaces.Dict({"x": spaces.Box(-1.0, 1.0, (1,))})


for _id, _cls, _limit in ((TOY_ID, ToyTrack, 40), ("SymrewardImage-v0", ImageObs, 10),
                          ("SymrewardDict-v0", DictObs, 10)):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_cls, max_episode_steps=_limit)


def invoke(*args: str) -> Any:
    return CliRunner().invoke(main, list(args))


#: The smallest ``evolve --quick`` on an adapted env: 4-agent PPO phases of 16 steps.
TINY_EVOLVE: tuple[str, ...] = (
    "--set", "search.population=4", "--set", "training.phases=2", "--set", "training.ppo.num_envs=4",
    "--set", "training.ppo.num_steps=16", "--set", "training.ppo.num_minibatches=2",
    "--backend", "inprocess")


def evolve_tiny(env_id: str, db: Path, *extra: str, generations: int = 2) -> Any:
    """``symreward evolve --quick`` on ``env_id`` into ``db`` at :data:`TINY_EVOLVE`'s size
    (``extra``: more options, e.g. ``--set`` items)."""
    return invoke("evolve", "--quick", "--env", env_id, "--db", str(db), *TINY_EVOLVE,
                  "--set", f"search.generations={generations}", *extra)


def test_spec_from_the_environment() -> None:
    spec = env_spec(TOY_ID)
    assert spec is env_spec(f"gym:{TOY_ID}") is gym_spec(TOY_ID)
    assert spec.name == f"gym:{TOY_ID}" and spec.variables == ("o0", "o1")
    assert spec.num_actions == 3 and spec.episode_limit == 40 and spec.measure == "return"
    assert spec.obs_low[0] == -2.0 and spec.obs_high[0] == 2.0  # the space's finite bounds
    assert -1.0 < spec.obs_low[1] < 0.0 < spec.obs_high[1] < 1.0  # rollout quantiles
    assert spec.threshold == NO_THRESHOLD and spec.env_rewards
    record = spec.record()
    assert record["id"] == TOY_ID and record["gymnasium"] == gymnasium.__version__
    # the built-in ids keep their fast envs; gym: forces the adapter
    assert env_spec("Acrobot-v1").name == "Acrobot-v1"
    assert env_spec("gym:Acrobot-v1").env_class == "symreward.envs.adapter:BatchedGymEnv"


def test_evolve_quick_on_a_custom_environment(tmp_path: Path) -> None:
    db = tmp_path / "toy.db"
    res = evolve_tiny(TOY_ID, db)
    assert res.exit_code == 0, res.output
    conn = sqlite3.connect(db)
    (env, config_json), = conn.execute("SELECT env, config_json FROM runs").fetchall()
    config = json.loads(config_json)
    assert config["env_spec"]["id"] == TOY_ID and config["env_spec"]["variables"] == ["o0", "o1"]
    assert config["env_spec"]["gymnasium"] == gymnasium.__version__
    rows = conn.execute("SELECT canonical_key, curve_json FROM evaluations WHERE trained = 1"
                        ).fetchall()
    assert rows and all(k.startswith(f"sem1@{TOY_ID}:") for k, _ in rows)
    returns = [r for _, c in rows for r in json.loads(c)["mean_return"]]
    assert returns and all(np.isfinite(returns))


def test_the_environments_own_rewards_are_the_stored_returns(tmp_path: Path) -> None:
    """Every stored episode's return is ToyTrack's own (unshaped) reward rule: -0.01 per step
    and +1 at the goal, so 1 - 0.01 (L - 1) for an episode that reached it in L steps and
    -0.01 L for one cut at the 40-step limit; the shaping term (o1, the velocity) is not in it."""
    db = tmp_path / "toy.db"
    res = invoke("train", "--env", TOY_ID, "--shaping", "o1", "--seeds", "0-1", "--algo", "ppo",
                 "--steps", "2048", "--eval-every", "0", "--db", str(db))
    assert res.exit_code == 0, res.output
    rows = sqlite3.connect(db).execute(
        "SELECT episode_lengths_json, episode_returns_json FROM trainings").fetchall()
    episodes = [(n, r) for lengths, rets in rows
                for n, r in zip(json.loads(lengths), json.loads(rets))]
    assert len(episodes) > 20
    reached = [(n, r) for n, r in episodes if n < 40]
    assert reached, "no episode reached the goal: the rule's +1 branch is untested"
    for n, r in episodes:  # at n = 40 the goal may be reached on the last allowed step
        goal, cut = 1 - 0.01 * (n - 1), -0.01 * n
        assert r == pytest.approx(goal if n < 40 or r > 0 else cut, abs=1e-5), (n, r)


def test_train_on_a_custom_environment_is_a_function_of_the_seed(tmp_path: Path) -> None:
    args = ("train", "--env", TOY_ID, "--shaping", "o1", "--seeds", "0-1", "--algo", "dqn",
            "--steps", "400", "--eval-every", "0", "--json")
    first, second = invoke(*args), invoke(*args)
    assert first.exit_code == 0, first.output

    def summary(res: Any) -> dict:
        (line,) = [ln for ln in res.output.splitlines() if ln.startswith("{")]
        return {k: v for k, v in json.loads(line).items() if "time" not in k and "per_s" not in k}

    a, b = summary(first), summary(second)
    assert a["env"] == f"gym:{TOY_ID}" and a == b


def _fast_noise(seeds: list[int]) -> torch.Tensor:
    """The uniforms BatchedAcrobot takes for gymnasium's reset(seed=s) (its np_random's first
    four draws: uniform(low, high) is low + (high - low) * random())."""
    return torch.tensor(np.stack([seeding.np_random(s)[0].random(4) for s in seeds]))


def test_gymnasium_acrobot_through_the_adapter_equals_the_fast_acrobot() -> None:
    B, steps = 8, 1400
    gen = torch.Generator().manual_seed(3)
    adapter = BatchedGymEnv([GymEnvParams("Acrobot-v1")] * B)
    fast = BatchedAcrobot(B)
    u = torch.rand((B, 1), generator=gen, dtype=torch.float64)
    obs_a = adapter.reset_states(u)
    obs_f = fast.reset_states(_fast_noise(episode_seeds(u)))
    torch.testing.assert_close(obs_a, obs_f, rtol=0, atol=0)
    pump = torch.arange(B) % 2 == 0  # half swing up (torque with omega2), half act at random
    ends = terminations = 0
    for _ in range(steps):
        rand = torch.randint(0, 3, (B,), generator=gen)
        act = torch.where(pump, torch.where(obs_a[:, 5] > 0, 2, 0), rand)
        u = torch.rand((B, 1), generator=gen, dtype=torch.float64)
        ra = adapter.step(act, reset_noise=u)
        rf = fast.step(act, reset_noise=_fast_noise(episode_seeds(u)))
        for name in ("obs", "final_obs", "reward", "terminated", "truncated", "episode_length"):
            torch.testing.assert_close(getattr(ra, name), getattr(rf, name), rtol=0, atol=0,
                                       msg=name)
        ends += int((ra.terminated | ra.truncated).sum())
        terminations += int(ra.terminated.sum())
        obs_a = ra.obs
    assert terminations > 0 and ends > terminations  # both kinds of episode end were compared


def test_not_installed_environment_is_one_line() -> None:
    try:
        import Box2D  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("Box2D is installed here")
    with pytest.raises(ValueError, match=r"^environment 'LunarLander-v3' needs a package that is "
                                         r"not installed: Box2D is not installed[^\n]*$"):
        env_spec("LunarLander-v3")
    res = invoke("evolve", "--quick", "--env", "LunarLander-v3", "--db", "unused.db")
    assert res.exit_code != 0 and "needs a package that is not installed" in res.output


@pytest.mark.parametrize(("name", "message"), [
    ("Pendulum-v1", r"^Pendulum-v1: continuous actions .* not supported; supported: a 1-D Box "
                    r"observation and a Discrete action space$"),
    ("SymrewardImage-v0", r"^SymrewardImage-v0: image observations \(Box of shape \(8, 8, 3\)\) "
                          r"are not supported; supported: "),
    ("SymrewardDict-v0", r"^SymrewardDict-v0: Dict observations are not supported; supported: "),
    ("FrozenLake-v1", r"^FrozenLake-v1: Discrete observations are not supported"),
])
def test_unsupported_spaces(name: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        env_spec(name)


def test_unregistered_id_names_the_closest_gymnasium_id() -> None:
    with pytest.raises(ValueError, match=r"unknown environment 'Pendulam-v1' \(did you mean "
                                         r"'Pendulum-v1'\?\)"):
        env_spec("Pendulam-v1")
    with pytest.raises(ValueError, match=r"did you mean 'Acrobot-v1'"):
        env_spec("gym:Acrobat-v1")


def test_random_search_dqn_and_train_ppo_with_evaluation(tmp_path: Path) -> None:
    db = tmp_path / "rs.db"
    res = invoke("random-search", "--quick", "--env", TOY_ID, "--algo", "dqn", "--db", str(db),
                 "--set", "search.population=4", "--set", "search.generations=1",
                 "--set", "training.phases=2", "--set", "training.dqn.learning_starts=0",
                 "--backend", "inprocess")
    assert res.exit_code == 0, res.output
    assert sqlite3.connect(db).execute("SELECT COUNT(*) FROM evaluations").fetchone()[0] == 4
    res = invoke("train", "--env", TOY_ID, "--shaping", "none", "--seeds", "0", "--steps",
                 "1024", "--eval-every", "512", "--eval-episodes", "2", "--json")
    assert res.exit_code == 0, res.output
    (line,) = [ln for ln in res.output.splitlines() if ln.startswith("{")]
    assert json.loads(line)["eval"] is not None


def test_refusals_on_the_command_line(tmp_path: Path) -> None:
    res = invoke("train", "--env", TOY_ID, "--shaping", "manual", "--seeds", "0")
    assert res.exit_code != 0 and "has no manual shaping baseline" in res.output
    res = invoke("evolve", "--quick", "--env", TOY_ID, "--db", str(tmp_path / "p.db"),
                 "--backend", "processes")
    assert res.exit_code != 0 and "inprocess backend only" in res.output
    res = invoke("train", "--env", "Pendulum-v1", "--shaping", "none", "--seeds", "0")
    assert res.exit_code != 0 and "continuous actions" in res.output


def test_module_prefix_registers_a_custom_environment(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "symreward_h10_envs.py").write_text(
        "import gymnasium\n"
        "if 'SymrewardModAcrobot-v0' not in gymnasium.registry:\n"
        "    gymnasium.register(id='SymrewardModAcrobot-v0', max_episode_steps=20,\n"
        "        entry_point='gymnasium.envs.classic_control.acrobot:AcrobotEnv')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "symreward_h10_envs:SymrewardModAcrobot-v0"
    res = invoke("train", "--env", name, "--shaping", "o0", "--seeds", "0", "--algo", "dqn",
                 "--steps", "100", "--eval-every", "0", "--json")
    assert res.exit_code == 0, res.output
    assert env_spec(name).episode_limit == 20 and env_spec(name).obs_dim == 6
    with pytest.raises(ValueError, match=r"^environment 'no_such_module_h10:X-v0': cannot "
                                         r"import module 'no_such_module_h10'"):
        env_spec("no_such_module_h10:X-v0")
