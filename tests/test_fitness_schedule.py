"""fitness.schedule: a fitness run is the beginning of the final training (issue 16, part 2)."""

from __future__ import annotations

import numpy as np
import pytest

from symreward.canonical import evaluation_fingerprint
from symreward.config import ConfigError, load_config, to_dict
from symreward.expr import parse_expr
from symreward.rl import DQNConfig, PPOConfig, train_population
from symreward.rl.config import config_to_dict
from symreward.search.evaluation import TrainingEvaluator, TrainJob, rl_config_of
from symreward.search.loop import check_study
from symreward.store import Store, StoreError

SHAPING = "sub(1, div(add(abs(div(theta, 0.2095)), abs(div(x, 2.4))), 2))"


def _fitness_run(overrides: list[str], seeds: list[int]) -> list:
    cfg = load_config(overrides=overrides)
    evaluator = TrainingEvaluator.from_config(cfg)
    return evaluator.train([TrainJob(parse_expr(SHAPING), s) for s in seeds])


def _final_run(algo: str, steps: int, overrides: list[str], seeds: list[int]) -> list:
    """The final training as experiments run it: the search's hyperparameters, its own length."""
    from symreward.rl import AgentSpec, Shaping

    cfg = load_config(overrides=overrides)
    section = to_dict(cfg)["training"][algo]
    rl_cls = PPOConfig if algo == "ppo" else DQNConfig
    rl = rl_cls(total_timesteps=steps, **{k: tuple(v) if isinstance(v, list) else v
                                          for k, v in section.items()})
    agents = [AgentSpec(seed=s, shaping=Shaping(tree=parse_expr(SHAPING))) for s in seeds]
    return train_population(algo, agents, config=rl)


def _prefix(res, n_steps: int) -> dict[str, np.ndarray]:
    keep = res.episode_end_steps <= n_steps
    out = {"ends": res.episode_end_steps[keep], "lengths": res.episode_lengths[keep],
           "returns": res.episode_returns[keep]}
    step = res.update_metrics["step"]
    for name, values in res.update_metrics.items():
        out[f"metric_{name}"] = np.asarray(values)[step <= n_steps]
    return out


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def _differs(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return any(a[k].shape != b[k].shape or not np.array_equal(a[k], b[k]) for k in a)


def test_ppo_fitness_run_is_the_first_phases_of_the_final_training() -> None:
    phases, final = 6, 20 * 512
    sets = [f"training.phases={phases}", f"training.final_steps={final}"]
    seeds = [3, 11]
    fitness = _fitness_run(sets, seeds)
    reference = _final_run("ppo", final, sets, seeds)
    compressed = _fitness_run(sets + ["fitness.schedule=compressed"], seeds)
    n = phases * 512
    for fit, ref, comp in zip(fitness, reference, compressed):
        assert fit.total_steps == n and ref.total_steps == final
        _assert_same(_prefix(fit, n), _prefix(ref, n))
        # the learning rate anneals over 6 updates instead of 20: the runs part after update 1
        assert _differs(_prefix(comp, n), _prefix(ref, n))
        # the shaping term seen so far is the final run's too
        assert fit.shaping_mean is not None and 0.0 < fit.shaping_mean <= 1.0


def test_dqn_fitness_run_keeps_the_final_trainings_epsilon_and_learning_start() -> None:
    phases, final = 8, 12_000
    sets = ["training.algo=dqn", f"training.phases={phases}", f"training.final_steps={final}",
            "training.dqn.learning_starts=1000", "training.dqn.buffer_size=1000"]
    seeds = [5]
    n = phases * 512
    fitness = _fitness_run(sets, seeds)[0]
    reference = _final_run("dqn", final, sets, seeds)[0]
    compressed = _fitness_run(sets + ["fitness.schedule=compressed"], seeds)[0]
    _assert_same(_prefix(fitness, n), _prefix(reference, n))
    assert len(fitness.update_metrics["td_loss"]) > 100  # learning started inside the prefix
    # epsilon decays over 20% of 4096 steps instead of 20% of 12,000: other actions
    assert _differs(_prefix(compressed, n), _prefix(reference, n))


def test_rl_config_of_sets_the_schedule_horizon() -> None:
    final = rl_config_of(load_config(overrides=["training.phases=10"]))
    assert (final.total_timesteps, final.schedule_timesteps) == (5120, 500_000)
    assert final.schedule_updates == 500_000 // 512
    compressed = rl_config_of(load_config(overrides=["fitness.schedule=compressed"]))
    assert compressed.schedule_timesteps is None and compressed.schedule_updates == 50
    dqn = rl_config_of(load_config(overrides=["training.algo=dqn"]))
    assert dqn.schedule_horizon == 500_000
    # stored final-training configs (schedule_timesteps None) read as before
    assert "schedule_timesteps" not in config_to_dict(PPOConfig())
    with pytest.raises(ValueError, match="schedule_timesteps"):
        PPOConfig(total_timesteps=1024, schedule_timesteps=512)


def test_final_schedule_needs_a_final_training_at_least_as_long() -> None:
    with pytest.raises(ConfigError, match="training.final_steps.*25600"):
        load_config(overrides=["training.final_steps=10000"])
    load_config(overrides=["training.final_steps=10000", "fitness.schedule=compressed"])


def test_schedule_and_its_horizon_are_in_the_fingerprint() -> None:
    def fp(*sets: str) -> str:
        return evaluation_fingerprint(load_config(overrides=list(sets)), env_variant="CartPole")

    final = fp()
    assert fp("fitness.schedule=compressed") != final
    assert fp("training.final_steps=100000") != final
    # under the compressed schedule the final training's length changes nothing
    assert fp("fitness.schedule=compressed", "training.final_steps=100000") == fp(
        "fitness.schedule=compressed")


def test_legacy_settings_keep_the_fingerprint_older_stores_hold() -> None:
    """The value is what the code before fitness.schedule / domain / shaping_mode computed for
    the default config with lambda_domain = 100 (its default then): stores keep it per run."""
    legacy = load_config(overrides=["fitness.schedule=compressed", "fitness.lambda_domain=100.0"])
    assert evaluation_fingerprint(legacy, env_variant="CartPole") == "8cf5d4988443fcb841f8d1d7d6c6c079"


def _old_store(tmp_path) -> str:
    """A store with an evolve run whose config was written before the new keys existed."""
    config = to_dict(load_config())
    del config["fitness"]["schedule"], config["fitness"]["domain"]
    del config["training"]["shaping_mode"], config["training"]["final_steps"]
    config["fitness"]["lambda_domain"] = 100.0
    db = tmp_path / "old.db"
    with Store.open(db, create=True) as store:
        store.create_run(kind="evolve", group_label="default", algo="ppo", env="CartPole", seed=42,
                         config=config, eval_fingerprint="8cf5d4988443fcb841f8d1d7d6c6c079")
    return str(db)


def test_resuming_an_old_run_names_what_changed_and_how_to_keep_it(tmp_path) -> None:
    db = _old_store(tmp_path)
    with pytest.raises(StoreError) as info:
        check_study(db, load_config(), kind="evolve", resume=True)
    message = str(info.value)
    assert "\n" not in message
    assert "fitness.schedule: stored 'compressed', given 'final'" in message
    assert "fitness.lambda_domain: stored 100.0, given 25000.0" in message
    assert "--set fitness.schedule=compressed" in message
    assert "--set fitness.lambda_domain=100.0" in message
    # passing the stored values resumes it
    old = load_config(overrides=["fitness.schedule=compressed", "fitness.lambda_domain=100.0"])
    check_study(db, old, kind="evolve", resume=True)


def test_an_old_experiment_search_resumes_whatever_its_final_length(tmp_path) -> None:
    """Under the compressed schedule the final training's length changes nothing, so an old run
    (no training.final_steps stored) resumes with the experiment's scaled final length."""
    db = _old_store(tmp_path)
    old = load_config(overrides=["fitness.schedule=compressed", "fitness.lambda_domain=100.0",
                                 "training.final_steps=50176"])
    check_study(db, old, kind="evolve", resume=True)
    with pytest.raises(StoreError) as info:
        check_study(db, load_config(overrides=["fitness.lambda_domain=100.0"]), kind="evolve",
                    resume=True)
    assert "final_steps" not in str(info.value)  # the schedule differs; its length is noise
