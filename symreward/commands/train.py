"""``symreward train``: train several seeds of one agent as one population batch.

The command parses options (:func:`parse_seeds`, :func:`resolve_shaping`), runs
:func:`run_training` and writes/prints the results. Storage back-ends (e.g. a study database)
plug in after :func:`run_training`, which returns everything a run needs to be recorded.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click

from symreward.arguments import MAX_SEEDS, MAX_TRAIN_SEED, parse_seeds
from symreward.hyperparams import FINAL_STEPS, MAX_EVAL_EPISODES, MAX_STEPS, EvalConfig

__all__ = ["train", "parse_seeds", "resolve_shaping", "run_training", "TrainRun", "write_run_dir",
           "store_run", "preset_hyperparams", "min_train_steps", "check_train_memory",
           "MAX_SEEDS", "MAX_TRAIN_SEED"]


def resolve_shaping(text: str, env: str | None = None) -> tuple[str, Any]:
    """'none' | 'manual' | expression -> (label, tree or None); prefix form as the label.
    ``env`` (None: CartPole) gives the variables and the manual baseline
    (:mod:`symreward.envs.spec`).

    Raises:
        symreward.expr.ExprError: the expression does not parse (the message names the
            environment's variables).
    """
    from symreward.expr import parse_expr, to_prefix
    from symreward.expr.pset import env_name, manual_shaping

    key = text.strip()
    if key.lower() == "none":
        return "none", None
    name = env_name(env)
    spec_env = None if name == "CartPole" else name  # CartPole reads as it always did
    tree = parse_expr(manual_shaping(name) if key.lower() == "manual" else key, env=spec_env)
    return to_prefix(tree), tree


@dataclass
class TrainRun:
    """Everything one ``symreward train`` produced: inputs (resolved) and per-seed results."""

    algo: str
    env: str
    env_params: dict[str, float]
    shaping: str
    shaping_clip: tuple[float, float] | None
    seeds: list[int]
    device: str
    config: dict[str, Any]
    results: list[Any]  # list[symreward.rl.TrainingResult]
    wall_time_s: float
    versions: dict[str, str] = field(default_factory=dict)
    implementation: dict[str, str] = field(default_factory=dict)
    shaping_mode: str = "additive"
    preset: str | None = None
    env_spec: dict[str, Any] | None = None

    def described(self) -> dict[str, Any]:
        """``{"preset": name}`` where a preset was applied and ``{"env_spec": record}`` outside
        CartPole (:meth:`symreward.envs.spec.EnvSpec.record`), else empty (so the stored config
        of a CartPole run without a preset is what it was before presets and specs existed)."""
        out: dict[str, Any] = {} if self.preset is None else {"preset": self.preset}
        if self.env_spec is not None:
            out["env_spec"] = self.env_spec
        return out

    @property
    def spec(self) -> Any:
        """The environment's :class:`symreward.envs.spec.EnvSpec`."""
        from symreward.envs.spec import env_spec

        return env_spec(self.env)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: run description plus per-seed figures."""
        seeds = [{"seed": r.seed, "steps_to_threshold": r.steps_to_threshold,
                  "final_mean_length": r.final_mean_length, "episodes": int(r.episode_lengths.size),
                  "shaping_mean": getattr(r, "shaping_mean", None),
                  "shaping_std": getattr(r, "shaping_std", None), **_convergence_of(r)}
                 for r in self.results]
        solved = sum(r.steps_to_threshold is not None for r in self.results)
        return {"algo": self.algo, "env": self.env, "shaping": self.shaping,
                "shaping_clip": list(self.shaping_clip) if self.shaping_clip else None,
                "shaping_mode": self.shaping_mode,
                "device": self.device, "total_steps": self.results[0].total_steps if self.results else 0,
                "num_seeds": len(self.results), "solved": solved,
                "wall_time_s": round(self.wall_time_s, 3), "implementation": self.implementation,
                "env_steps_per_s": (sum(r.total_steps for r in self.results) / self.wall_time_s
                                    if self.wall_time_s > 0 else None),
                "eval": self.config.get("eval"), "floors": self.floors(),
                "solved_by_metric": {m: sum(s[_METRIC_KEYS[m]] is not None for s in seeds)
                                     for m in self.floors()},
                "seeds": seeds}

    def floors(self) -> dict[str, int | None]:
        """Each convergence metric's floor, the smallest step it can register (eval: the first
        evaluation step; absent without evaluation). See :mod:`symreward.convergence`."""
        from symreward.convergence import SHORT_WINDOW, WINDOW, window_floor, window_metric

        envs = int(self.config.get("num_envs", 1))
        spec = self.spec
        if spec.measure == "length":
            out = {window_metric(w): window_floor(w, num_envs=envs, threshold=spec.threshold,
                                                  max_length=spec.episode_limit)
                   for w in (WINDOW, SHORT_WINDOW)}
        else:  # a return threshold bounds no length from below: every episode lasts >= 1 step
            out = {window_metric(w): window_floor(w, num_envs=envs, threshold=1.0,
                                                  max_length=spec.episode_limit)
                   for w in (WINDOW, SHORT_WINDOW)}
        curves = [r.eval_curve for r in self.results if getattr(r, "eval_curve", None) is not None]
        if curves:
            firsts = [int(c.steps[0]) for c in curves if c.steps.size]
            out["eval"] = min(firsts) if firsts else None
        return out


#: Per-seed summary key of each convergence metric's steps to threshold.
_METRIC_KEYS = {"trailing-100": "steps_to_threshold", "trailing-10": "steps_to_threshold_short",
                "eval": "eval_steps_to_threshold"}


def _convergence_of(result: Any) -> dict[str, Any]:
    """A result's short-window and evaluation metrics and its last evaluation's mean length
    (None where there was no evaluation)."""
    curve = getattr(result, "eval_curve", None)
    last = (float(curve.mean_lengths[-1]) if curve is not None and curve.steps.size else None)
    return {"steps_to_threshold_short": result.steps_to_threshold_short,
            "eval_steps_to_threshold": result.eval_steps_to_threshold,
            "final_eval_mean_length": last}


def run_training(*, algo: str, env: str, shaping_tree: Any, shaping_label: str, seeds: list[int],
                 steps: int, device: str = "cpu", shaping_clip: tuple[float, float] | None = None,
                 progress: Any = None, shaping_mode: str = "additive",
                 eval_config: Any = None, preset: str | None = None) -> TrainRun:
    """Train ``seeds`` as one population (library call behind the command). ``shaping_mode``:
    ``additive`` or ``potential`` (see :class:`symreward.rl.Shaping`). ``eval_config``: the
    periodic greedy evaluation (:class:`symreward.rl.EvalConfig`; None: none). ``preset``: a
    :mod:`symreward.presets` name whose ``training.<algo>`` values the trainer takes.

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    from symreward.envs import resolve_env
    from symreward.provenance import package_versions
    from symreward.hyperparams import build_rl_config
    from symreward.rl import AgentSpec, Shaping, config_to_dict, train_population
    from symreward.rl.fused import describe_implementation

    canonical, params = resolve_env(env)
    from symreward.envs.spec import env_spec

    spec = env_spec(env)
    config = build_rl_config(algo, train_hyperparams(algo, preset, env), total_timesteps=steps,
                             eval=eval_config)
    shaping = Shaping(tree=shaping_tree, clip=shaping_clip, mode=shaping_mode)
    agents = [AgentSpec(seed=s, shaping=shaping, env=params) for s in seeds]
    start = time.perf_counter()
    results = train_population(algo, agents, config=config, device=device, progress=progress)
    wall = time.perf_counter() - start
    return TrainRun(algo=algo, env=canonical, env_params=params.as_dict(), shaping=shaping_label,
                    shaping_clip=shaping_clip, seeds=list(seeds), device=device,
                    config=config_to_dict(config), results=results, wall_time_s=wall,
                    versions=package_versions(),
                    implementation=describe_implementation(
                        device, config.precision, env=None if spec.is_cartpole else spec.name),
                    shaping_mode=shaping_mode, preset=preset,
                    env_spec=None if spec.is_cartpole else spec.record())


def train_hyperparams(algo: str, preset: str | None, env: str | None = None) -> Any:
    """The ``training.<algo>`` hyperparameters of ``env``'s training layer (RL Baselines3 Zoo
    settings for MountainCar / Acrobot, see :mod:`symreward.envs.spec`) under ``preset``
    (None: none); None where both are CartPole's defaults.

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    from symreward.envs.spec import env_spec

    if env is None or env_spec(env).is_cartpole:
        return preset_hyperparams(algo, preset)
    from symreward.config import load_config

    return getattr(load_config(preset=preset, options={"env": env}).training, algo)


def min_train_steps(algo: str, preset: str | None = None, env: str | None = None) -> int:
    """The fewest env steps per agent a training of ``algo`` on ``env`` (None: CartPole) can
    run: PPO's one rollout (512 for CartPole; the env's own ``num_envs x num_steps`` under its
    RL Zoo settings elsewhere), 1 for DQN. ``train --steps`` and ``symreward.train`` share it.

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    if algo != "ppo":
        return 1
    from symreward.envs.spec import env_spec

    if env is None or env_spec(env).is_cartpole:
        return 512
    hyper = train_hyperparams(algo, preset, env)
    return hyper.num_envs * hyper.num_steps


def check_train_memory(*, algo: str, env: str, seeds: int, steps: int, eval_config: Any = None,
                       preset: str | None = None, knobs: str = "seeds, steps") -> None:
    """Refuse, before anything is trained or written, a training of ``seeds`` agents at once
    whose estimated memory does not fit this machine
    (:func:`symreward.backends.resources.check_training_memory`). ``knobs``: what the message
    tells the caller to lower.

    Raises:
        ValueError: one line with the estimate and the memory available.
    """
    from symreward.backends.resources import check_training_memory
    from symreward.hyperparams import DQNHyperparams, PPOHyperparams

    hyper = train_hyperparams(algo, preset, env)
    if hyper is None:
        hyper = PPOHyperparams() if algo == "ppo" else DQNHyperparams()
    check_training_memory(algo, hyper, agents=seeds, steps=steps, env=env,
                          evaluation=eval_config, knobs=knobs)


def preset_hyperparams(algo: str, preset: str | None) -> Any:
    """The ``training.<algo>`` hyperparameters of preset ``preset`` (None: None, the defaults).

    Raises:
        symreward.config.ConfigError: an unknown preset."""
    if preset is None:
        return None
    from symreward.config import load_config

    return getattr(load_config(preset=preset).training, algo)


def write_run_dir(run: TrainRun, out: Path) -> list[Path]:
    """Write a self-describing run directory (JSON, CSV, npz; never pickle). Returns the files."""
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    files = []
    meta = {"command": "train", "algo": run.algo, "env": run.env, "env_params": run.env_params,
            "shaping": run.shaping, "shaping_clip": list(run.shaping_clip) if run.shaping_clip else None,
            "shaping_mode": run.shaping_mode, "seeds": run.seeds, "device": run.device, "config": run.config, "versions": run.versions,
            "implementation": run.implementation, "wall_time_s": run.wall_time_s,
            "argv": sys.argv[1:], **run.described()}
    p = out / "config.json"
    p.write_text(json.dumps(meta, indent=2) + "\n")
    files.append(p)
    p = out / "summary.json"
    p.write_text(json.dumps(run.summary(), indent=2) + "\n")
    files.append(p)
    arrays: dict[str, Any] = {}
    for r in run.results:
        arrays[f"seed{r.seed}_episode_end_steps"] = r.episode_end_steps
        arrays[f"seed{r.seed}_episode_lengths"] = r.episode_lengths
        arrays[f"seed{r.seed}_episode_returns"] = r.episode_returns
        for name, values in r.update_metrics.items():
            arrays[f"seed{r.seed}_metric_{name}"] = np.asarray(values)
        if getattr(r, "eval_curve", None) is not None:
            arrays[f"seed{r.seed}_eval_steps"] = r.eval_curve.steps
            arrays[f"seed{r.seed}_eval_lengths"] = r.eval_curve.lengths
            arrays[f"seed{r.seed}_eval_returns"] = r.eval_curve.returns
    p = out / "curves.npz"
    np.savez_compressed(p, **arrays)
    files.append(p)
    p = out / "episodes.csv"
    with p.open("w") as fh:
        fh.write("seed,episode,end_step,length,return\n")
        for r in run.results:
            for i, (s, n, g) in enumerate(zip(r.episode_end_steps, r.episode_lengths, r.episode_returns)):
                fh.write(f"{r.seed},{i},{int(s)},{int(n)},{float(g):.6g}\n")
    files.append(p)
    if any(getattr(r, "eval_curve", None) is not None for r in run.results):
        p = out / "eval.csv"
        with p.open("w") as fh:
            fh.write("seed,step,episode,length,return\n")
            for r in run.results:
                c = r.eval_curve
                for i, step in enumerate(c.steps):
                    for j in range(c.lengths.shape[1]):
                        fh.write(f"{r.seed},{int(step)},{j},{int(c.lengths[i, j])},"
                                 f"{float(c.returns[i, j]):.6g}\n")
        files.append(p)
    p = out / "updates.csv"
    with p.open("w") as fh:
        names = [k for k in (run.results[0].update_metrics if run.results else {}) if k != "step"]
        fh.write(",".join(["seed", "update", "step", *names]) + "\n")
        for r in run.results:
            m = r.update_metrics
            for i, step in enumerate(m.get("step", [])):
                fh.write(",".join([str(r.seed), str(i), str(int(step)),
                                   *(f"{float(m[n][i]):.6g}" for n in names)]) + "\n")
    files.append(p)
    return files


def _check_db(path: Path) -> None:
    """Refuse, before training, a --db that is not a symreward store, cannot be written (read-only,
    corrupt) or cannot be created: it is opened as the write after training opens it."""
    from symreward.store import Store, StoreError

    try:
        if path.exists():
            Store.open(path).close()
        else:
            Store.check_can_create(path)
    except StoreError as exc:
        raise click.BadParameter(str(exc), param_hint="--db") from None


def _store_or_refuse(run: TrainRun, path: Path, group_label: str) -> int:
    """:func:`store_run`, a store fault reported as one ``--db`` error line (nothing is reported
    as stored unless its transaction committed)."""
    from symreward.store import StoreError

    try:
        return store_run(run, path, group_label)
    except StoreError as exc:
        raise click.BadParameter(f"{exc}; this training was not stored", param_hint="--db") from None


def store_run(run: TrainRun, path: Path, group_label: str) -> int:
    """Add ``run`` to the study store at ``path`` as a ``train`` run; returns its run_id."""
    from symreward.store import Store

    config = {"command": "train", "algo": run.algo, "env": run.env, "env_params": run.env_params,
              "shaping": run.shaping,
              "shaping_clip": list(run.shaping_clip) if run.shaping_clip else None,
              "shaping_mode": run.shaping_mode,
              "seeds": run.seeds, "device": run.device, "rl": run.config, **run.described()}
    with Store.open(path, create=True) as store:
        return store.record_trainings(group_label=group_label, algo=run.algo, env=run.env,
                                      config=config, shaping=run.shaping, results=run.results,
                                      seed=run.seeds[0] if run.seeds else 0)


def _eval_config(every: int, episodes: int) -> Any:
    """``--eval-every`` / ``--eval-episodes`` as an EvalConfig (None: ``--eval-every 0``)."""
    from symreward.arguments import eval_config

    return eval_config(every, episodes, names=("--eval-every", "--eval-episodes"))


def _echo_seed_table(summary: dict[str, Any], *, shaped: bool) -> None:
    """One line per seed: steps to 475 under each convergence metric, final mean lengths and,
    with shaping, the shaping term's mean and std."""
    with_eval = "eval" in summary["floors"]
    head = f"{'seed':>6}  {'trailing-100':>12}  {'trailing-10':>11}"
    head += f"  {'eval':>8}" if with_eval else ""
    head += f"  {'final_mean_length':>17}" + (f"  {'final_eval':>10}" if with_eval else "")
    head += f"  {'shaping mean':>12}  {'shaping std':>11}" if shaped else ""
    click.echo(head)

    def step(value: int | None, width: int) -> str:
        return f"{'-' if value is None else value:>{width}}"

    for s in summary["seeds"]:
        line = (f"{s['seed']:>6}  {step(s['steps_to_threshold'], 12)}  "
                f"{step(s['steps_to_threshold_short'], 11)}")
        line += f"  {step(s['eval_steps_to_threshold'], 8)}" if with_eval else ""
        line += f"  {s['final_mean_length']:>17.1f}"
        if with_eval:
            last = s["final_eval_mean_length"]
            line += f"  {'-' if last is None else f'{last:.1f}':>10}"
        line += f"  {s['shaping_mean']:>12.4g}  {s['shaping_std']:>11.4g}" if shaped else ""
        click.echo(line)


def _count(n: int, noun: str) -> str:
    """``"1 seed"``, ``"3 seeds"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _rounding_note(steps: int, rollout: int) -> str:
    """The note printed when ``--steps`` is not a whole number of PPO rollouts."""
    lower = steps // rollout * rollout
    return (f"note: --steps {steps} is not a multiple of PPO's {rollout}-step rollout; training "
            f"{lower} steps per seed (nearest valid values: {lower} and {lower + rollout})")


def _parse_clip(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    from symreward.arguments import check_clip

    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise click.BadParameter(f"{text!r}: use LOW,HIGH, e.g. -1,1", param_hint="--shaping-clip") from None
    try:
        return check_clip((lo, hi))
    except ValueError:
        raise click.BadParameter(f"{text!r}: LOW must be <= HIGH", param_hint="--shaping-clip") from None


@click.command("train")
@click.option("--algo", type=click.Choice(["ppo", "dqn"]), default="ppo", show_default=True)
@click.option("--env", "env_name", default="CartPole-v1", show_default=True,
              help="CartPole or a variant (ShortPole, HighGravity, CartPole-HeavyCart-v1, ...), "
                   "MountainCar-v0 or Acrobot-v1 (with the RL Zoo's tuned settings), or any "
                   "gymnasium id with discrete actions as gym:ID (e.g. gym:Acrobot-v1 or a "
                   "third-party id, through gymnasium's vector API; slower).")
@click.option("--shaping", "shaping_text", default="none", show_default=True,
              help="'none', 'manual' (the environment's hand-made function: the thesis's for "
                   "CartPole) or an expression (prefix or infix) in the environment's variables.")
@click.option("--shaping-clip", "clip_text", default=None, metavar="LOW,HIGH",
              help="Clip the shaping function to [LOW, HIGH].")
@click.option("--shaping-mode", type=click.Choice(["additive", "potential"]), default="additive",
              show_default=True,
              help="additive: reward + f(s'); potential: reward + gamma*f(s') - f(s), f(terminal) = 0 "
                   "(Ng et al. 1999). A constant --shaping (e.g. -0.8) is the reward-scale control.")
@click.option("--steps", type=click.IntRange(min=1, max=MAX_STEPS), default=FINAL_STEPS,
              show_default=True,
              help="Env steps per seed. PPO trains whole rollouts of 512 env steps (4 envs x 128), "
                   "so --steps is rounded down to a multiple of 512 (with a note).")
@click.option("--seeds", "seeds_text", default="0-19", show_default=True,
              help=f"e.g. 0-19 or 0,3,7-9 (0 .. 2**63 - 1, at most {MAX_SEEDS} seeds).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Directory for curves (npz, CSV), summary and resolved config (JSON).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
@click.option("--device", default="cpu", show_default=True, help="torch device: cpu, cuda or cuda:N.")
@click.option("--eval-every", type=click.IntRange(min=0, max=MAX_STEPS), default=EvalConfig.every,
              show_default=True,
              help="Greedy evaluation of every seed's policy every N env steps (0 = off).")
@click.option("--eval-episodes", type=click.IntRange(min=1, max=MAX_EVAL_EPISODES),
              default=EvalConfig.episodes,
              show_default=True,
              help="Episodes per greedy evaluation (own seeded envs, unshaped).")
@click.option("--db", "db_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="SQLite study store to add this run to (created if missing).")
@click.option("--group", "group_label", default="default", show_default=True,
              help="Group label of the run in --db, e.g. 'B/none' or 'C/HighGravity/shaped'.")
@click.option("--preset", default=None, metavar="NAME",
              help="Train with a config preset's training.<algo> values, e.g. thesis (the "
                   "thesis's ARENA trainers; see symreward.presets).")
@click.option("--tensorboard", "tensorboard_dir", default=None, metavar="DIR",
              type=click.Path(file_okay=False, path_type=Path),
              help="Write TensorBoard event files into DIR/seed<N>: each seed's learning "
                   "curve, evaluation curve and update metrics (needs pip install "
                   "'symreward[tensorboard]').")
def train(algo: str, env_name: str, shaping_text: str, clip_text: str | None, shaping_mode: str,
          steps: int, seeds_text: str, out_dir: Path | None, as_json: bool, device: str,
          eval_every: int, eval_episodes: int, db_path: Path | None, group_label: str,
          preset: str | None, tensorboard_dir: Path | None = None) -> None:
    """Train agents for several seeds at once (one population batch) and report per seed."""
    try:
        seeds = parse_seeds(seeds_text)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--seeds") from None
    from symreward.config import ConfigError

    try:
        preset_hyperparams(algo, preset)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="--preset") from None
    from symreward.envs import resolve_env
    from symreward.expr import ExprError

    try:
        resolve_env(env_name)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--env") from None
    try:
        label, tree = resolve_shaping(shaping_text, env_name)
    except ExprError as exc:
        raise click.BadParameter(str(exc), param_hint="--shaping") from None
    clip = _parse_clip(clip_text)
    if db_path is not None:
        _check_db(db_path)
    if tensorboard_dir is not None:
        from symreward.tracking import TrackingError, check_folder

        try:
            check_folder(tensorboard_dir, "--tensorboard")
        except TrackingError as exc:
            raise click.UsageError(str(exc)) from None
    from symreward.backends.resources import check_device

    try:
        check_device(device)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--device") from None
    import torch

    torch.set_num_threads(1)
    min_steps = min_train_steps(algo, preset, env_name)
    if steps < min_steps:
        raise click.BadParameter(f"PPO needs at least {min_steps} steps (one rollout)", param_hint="--steps")
    evaluation = _eval_config(eval_every, eval_episodes)
    try:
        check_train_memory(algo=algo, env=env_name, seeds=len(seeds), steps=steps,
                           eval_config=evaluation, preset=preset,
                           knobs="--seeds, --steps" + (", --eval-episodes" if evaluation else ""))
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    if algo == "ppo" and steps % min_steps:
        click.echo(_rounding_note(steps, min_steps), err=True)

    from tqdm import tqdm

    bar = tqdm(total=steps, unit="step", desc=f"{algo} x{len(seeds)}", disable=not sys.stdout.isatty(),
               leave=False)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        run = run_training(algo=algo, env=env_name, shaping_tree=tree, shaping_label=label, seeds=seeds,
                           steps=steps, device=device, shaping_clip=clip, progress=progress,
                           shaping_mode=shaping_mode, eval_config=evaluation, preset=preset)
    finally:
        bar.close()
    summary = run.summary()
    if out_dir is not None:
        write_run_dir(run, out_dir)
        summary["out"] = str(out_dir)
    if db_path is not None:
        summary["db"], summary["db_run_id"] = str(db_path), _store_or_refuse(run, db_path, group_label)
    if tensorboard_dir is not None:
        from symreward.tracking import write_training

        write_training(tensorboard_dir, run.results,
                       description=f"{algo} on {run.env}, shaping {label} ({shaping_mode}), "
                                   f"{summary['total_steps']} steps per seed")
        summary["tensorboard"] = str(tensorboard_dir)
    if as_json:
        click.echo(json.dumps(summary))
        return
    mode = f" ({shaping_mode})" if tree is not None and shaping_mode != "additive" else ""
    click.echo(f"{algo} on {run.env}, shaping {label}{mode}, {summary['total_steps']} steps per seed, "
               f"{_count(len(seeds), 'seed')} in {run.wall_time_s:.1f} s")
    shaped = tree is not None
    _echo_seed_table(summary, shaped=shaped)
    spec = run.spec
    what = "" if spec.measure == "length" else f" {spec.measure}"
    click.echo(f"solved (100-episode mean{what} >= {spec.threshold:g}): "
               f"{summary['solved']}/{len(seeds)}")
    floors = ", ".join(f"{m} {f}" for m, f in summary["floors"].items() if f is not None)
    click.echo(f"steps to {spec.threshold:g} by metric ({', '.join(summary['floors'])}); floors "
               f"(the earliest step each can register): {floors}")
    if out_dir is not None:
        click.echo(f"wrote {out_dir}")
    if tensorboard_dir is not None:
        click.echo(f"wrote TensorBoard events for {_count(len(seeds), 'seed')} into "
                   f"{tensorboard_dir} (tensorboard --logdir {tensorboard_dir})")
    if db_path is not None:
        click.echo(f"stored as run {summary['db_run_id']} (group {group_label!r}) in {db_path}")
