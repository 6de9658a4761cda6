"""The training service is the one place final trainings happen (issue 25, section 1):
``symreward train``, :func:`symreward.train` and the experiments' arms train through
:func:`symreward.training.train_shapings` and store one config shape
(:func:`symreward.training.training_record`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from symreward.experiments.definitions import load_experiment
from symreward.experiments.setup import Arm, arm_config, rl_config
from symreward.hyperparams import config_to_dict
from symreward.store import Store
from symreward.training import (ShapingJob, run_training, shaping_job, store_run,
                                train_shapings, training_record)


def test_training_record_keeps_only_what_applies() -> None:
    plain = training_record(algo="ppo", env="CartPole", shaping="none", seeds=[0, 1],
                            rl={"num_envs": 4}, shaping_mode="potential", shaping_clip=(0, 1))
    # an unshaped training has no mode or clip to record, and CartPole no spec
    assert plain == {"algo": "ppo", "env": "CartPole", "shaping": "none", "seeds": [0, 1],
                     "rl": {"num_envs": 4}}
    shaped = training_record(algo="dqn", env="Acrobot-v1", shaping="abs(o0)", seeds=(3,),
                             rl={}, shaping_mode="potential", shaping_clip=(0.0, 1.0),
                             preset="thesis", env_spec={"gym_id": "Acrobot-v1"},
                             experiment="D", control={"kind": "constant", "of": "x"})
    assert shaped == {"algo": "dqn", "env": "Acrobot-v1", "shaping": "abs(o0)", "seeds": [3],
                      "rl": {}, "env_spec": {"gym_id": "Acrobot-v1"}, "preset": "thesis",
                      "shaping_mode": "potential", "shaping_clip": [0.0, 1.0],
                      "experiment": "D", "control": {"kind": "constant", "of": "x"}}
    additive = training_record(algo="ppo", env="CartPole", shaping="abs(theta)", seeds=[0],
                               rl={})
    assert "shaping_mode" not in additive and "shaping_clip" not in additive


def _recording_trainer(calls: list[list[Any]]) -> Any:
    def train(algo: str, agents: list[Any], *, config: Any) -> list[str]:
        calls.append(agents)
        return [f"{algo}:{a.seed}:{a.shaping.tree is not None}" for a in agents]
    return train


def test_train_shapings_trains_every_job_on_the_same_seeds_in_one_batch() -> None:
    calls: list[list[Any]] = []
    jobs = [shaping_job(None, "CartPole"), shaping_job("abs(theta)", "CartPole", clip=(0, 1))]
    out = train_shapings("ppo", jobs, [42, 43, 44], config=None,
                         train=_recording_trainer(calls))
    assert len(calls) == 1 and [a.seed for a in calls[0]] == [42, 43, 44] * 2
    assert out == [["ppo:42:False", "ppo:43:False", "ppo:44:False"],
                   ["ppo:42:True", "ppo:43:True", "ppo:44:True"]]
    assert calls[0][3].shaping.clip == (0, 1) and calls[0][0].shaping.clip is None


def test_shaping_job_reads_the_envs_variables() -> None:
    job = shaping_job("abs(cos1)", "Acrobot-v1", mode="potential")
    assert isinstance(job, ShapingJob) and job.shaping.mode == "potential"
    from symreward.expr import ExprError

    with pytest.raises(ExprError):
        shaping_job("abs(theta)", "Acrobot-v1")  # CartPole's variable, not Acrobot's


def test_a_train_run_and_an_experiment_arm_store_one_shape(tmp_path: Path) -> None:
    """The same training asked of ``symreward train --db`` and of experiment D stores the same
    record, apart from what each caller adds."""
    exp = load_experiment("D")
    rl = rl_config("dqn", 300, None)
    arm = Arm("D/Acrobot-v1/dqn/manual", "Acrobot-v1", "abs(cos1)")
    stored_arm = arm_config(exp, "dqn", arm, rl)
    run = run_training(algo="dqn", env="Acrobot-v1", shaping_tree=shaping_job(
        "abs(cos1)", "Acrobot-v1").shaping.tree, shaping_label="abs(cos1)",
        seeds=stored_arm["seeds"][:1], steps=300, eval_config=rl.eval,
        hyperparams=rl_config("dqn", 300, None))
    store_run(run, tmp_path / "s.db", "mine")
    with Store.open(tmp_path / "s.db") as store:
        [stored] = [r.config for r in store.runs(kind="train")]
    shared = {"algo", "env", "shaping", "rl", "env_spec"}
    assert shared <= set(stored) and shared <= set(stored_arm)
    assert {k: stored[k] for k in shared} == {k: stored_arm[k] for k in shared}
    assert stored["rl"] == config_to_dict(rl)
    assert set(stored) - set(stored_arm) == {"command", "env_params", "device"}
    assert set(stored_arm) - set(stored) == {"experiment", "paired_by_seed"}
