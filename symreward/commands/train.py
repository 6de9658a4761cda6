"""``symreward train``: train several seeds of one agent as one population batch.

A thin command over :mod:`symreward.training`: it parses the options, resolves the config
layers (defaults, the env's RL Zoo layer, ``--preset``, ``--config``, the options, ``--set``;
:func:`symreward.training.train_config`), runs :func:`~symreward.training.run_training` and
writes what was asked for (``--out``, ``--save``, ``--db``, ``--tensorboard``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from symreward.arguments import MAX_SEEDS, MAX_TRAIN_SEED, parse_seeds
from symreward.hyperparams import MAX_EVAL_EPISODES, MAX_STEPS
from symreward.training import (TrainRun, check_train_memory, min_train_steps, preset_hyperparams,
                                resolve_shaping, run_training, store_run, write_run_dir)

__all__ = ["train", "parse_seeds", "resolve_shaping", "run_training", "TrainRun", "write_run_dir",
           "store_run", "preset_hyperparams", "min_train_steps", "check_train_memory",
           "MAX_SEEDS", "MAX_TRAIN_SEED"]

#: The config key each option sets, and the option: a config error about a value given as an
#: option names the option.
_SHORTCUTS: dict[str, str] = {
    "env": "--env", "training.algo": "--algo", "training.device": "--device", "training.eval_every": "--eval-every",
    "training.eval_episodes": "--eval-episodes", "training.shaping_mode": "--shaping-mode",
    "training.shaping_clip": "--shaping-clip", "group": "--group",
    "tracking.tensorboard": "--tensorboard",
}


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
@click.option("--algo", type=click.Choice(["ppo", "dqn"]), default=None,
              help="Training algorithm (training.algo; default ppo).")
@click.option("--env", "env_name", default=None,
              help="CartPole or a variant (ShortPole, HighGravity, CartPole-HeavyCart-v1, ...), "
                   "MountainCar-v0 or Acrobot-v1 (with the RL Zoo's tuned settings), or any "
                   "gymnasium id with discrete actions as gym:ID (e.g. gym:Acrobot-v1 or a "
                   "third-party id, through gymnasium's vector API; slower). Config key env; "
                   "default CartPole-v1.")
@click.option("--shaping", "shaping_text", default="none", show_default=True,
              help="'none', 'manual' (the environment's hand-made function: the thesis's for "
                   "CartPole) or an expression (prefix or infix) in the environment's variables.")
@click.option("--shaping-clip", "clip_text", default=None, metavar="LOW,HIGH",
              help="Clip the shaping function to [LOW, HIGH] (training.shaping_clip).")
@click.option("--shaping-mode", type=click.Choice(["additive", "potential"]), default=None,
              help="additive: reward + f(s'); potential: reward + gamma*f(s') - f(s), f(terminal) = 0 "
                   "(Ng et al. 1999). A constant --shaping (e.g. -0.8) is the reward-scale control. "
                   "training.shaping_mode; default additive.")
@click.option("--steps", type=click.IntRange(min=1, max=MAX_STEPS), default=None,
              help="Env steps per seed (training.final_steps; default 500000). PPO trains whole "
                   "rollouts, so --steps is rounded down to a multiple of 512 for CartPole (4 "
                   "envs x 128), of the env's own rollout elsewhere (with a note).")
@click.option("--seeds", "seeds_text", default="0-19", show_default=True,
              help=f"e.g. 0-19 or 0,3,7-9 (0 .. 2**63 - 1, at most {MAX_SEEDS} seeds).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="TOML file with config keys, as evolve's (train reads env, "
                                 "group, training.* and tracking.*).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override one config key, e.g. --set training.ppo.learning_rate=1e-3 "
                   "(repeatable; applied last).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Directory for curves (npz, CSV), summary and resolved config (JSON).")
@click.option("--save", "save_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Save every seed's trained agent into DIR/seed<N>/ (agent.json and "
                   "weights.safetensors; symreward evaluate and symreward.load_agent read it).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
@click.option("--device", default=None,
              help="torch device: cpu, cuda or cuda:N (training.device; default cpu).")
@click.option("--eval-every", type=click.IntRange(min=0, max=MAX_STEPS), default=None,
              help="Greedy evaluation of every seed's policy every N env steps, 0 = off "
                   "(training.eval_every; default 5120).")
@click.option("--eval-episodes", type=click.IntRange(min=1, max=MAX_EVAL_EPISODES), default=None,
              help="Episodes per greedy evaluation, own seeded envs, unshaped "
                   "(training.eval_episodes; default 5).")
@click.option("--db", "db_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="SQLite study store to add this run to (created if missing).")
@click.option("--group", "group_label", default=None,
              help="Group label of the run in --db, e.g. 'B/none' or 'C/HighGravity/shaped' "
                   "(group; default 'default').")
@click.option("--preset", default=None, metavar="NAME",
              help="Train with a config preset's training.<algo> values, e.g. thesis (the "
                   "thesis's ARENA trainers; see symreward.presets).")
@click.option("--tensorboard", "tensorboard_dir", default=None, metavar="DIR",
              type=click.Path(file_okay=False, path_type=Path),
              help="Write TensorBoard event files into DIR/seed<N>: each seed's learning "
                   "curve, evaluation curve and update metrics (tracking.tensorboard; needs pip "
                   "install 'symreward[tensorboard]').")
def train(algo: str | None, env_name: str | None, shaping_text: str, clip_text: str | None,
          shaping_mode: str | None, steps: int | None, seeds_text: str, config_path: Path | None,
          overrides: tuple[str, ...], out_dir: Path | None, save_dir: Path | None,
          as_json: bool, device: str | None, eval_every: int | None, eval_episodes: int | None,
          db_path: Path | None, group_label: str | None, preset: str | None,
          tensorboard_dir: Path | None = None) -> None:
    """Train agents for several seeds at once (one population batch) and report per seed."""
    try:
        seeds = parse_seeds(seeds_text)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--seeds") from None
    _check_preset_and_env(preset, env_name)
    clip = _parse_clip(clip_text)
    options = {"env": env_name, "training.algo": algo, "training.device": device, "training.eval_every": eval_every,
               "training.eval_episodes": eval_episodes, "training.shaping_mode": shaping_mode,
               "training.shaping_clip": None if clip is None else list(clip),
               "group": group_label,
               "tracking.tensorboard": None if tensorboard_dir is None else str(tensorboard_dir)}
    cfg = _resolve(config_path, overrides, options, preset)
    request = _Request.of(cfg, shaping_text, seeds, keep_params=save_dir is not None)
    if steps is not None:  # an option of its own: the search's rules on final_steps are not train's
        request.steps = steps
    _check_outputs(request, db_path, save_dir)
    run = _train(request)
    summary = _write_outputs(run, request, out_dir=out_dir, save_dir=save_dir, db_path=db_path)
    if as_json:
        click.echo(json.dumps(summary))
        return
    _echo_report(run, request, summary, out_dir=out_dir, save_dir=save_dir, db_path=db_path)


def _check_preset_and_env(preset: str | None, env_name: str | None) -> None:
    """The --preset and --env refusals, each naming its option."""
    from symreward.config import ConfigError

    try:
        preset_hyperparams("ppo", preset)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="--preset") from None
    if env_name is not None:
        from symreward.envs import resolve_env

        try:
            resolve_env(env_name)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--env") from None


def _resolve(config_path: Path | None, overrides: tuple[str, ...], options: dict[str, Any],
             preset: str | None) -> Any:
    """The training's :class:`symreward.config.RunConfig`; a config error as one line."""
    from symreward.config import ConfigError, named_by_option
    from symreward.training import train_config

    try:
        return train_config(path=config_path, overrides=overrides, options=options, preset=preset)
    except ConfigError as exc:
        raise click.UsageError(named_by_option(exc, options, overrides, _SHORTCUTS)) from None


class _Request:
    """What one ``train`` invocation trains, read off its resolved config."""

    def __init__(self, cfg: Any, label: str, tree: Any, seeds: list[int], *,
                 keep_params: bool) -> None:
        t = cfg.training
        self.cfg, self.label, self.tree, self.seeds = cfg, label, tree, seeds
        self.keep_params = keep_params
        self.algo, self.env, self.steps, self.device = t.algo, cfg.env, t.final_steps, t.device
        self.hyper = t.hyperparams
        self.clip = tuple(t.shaping_clip) if t.shaping_clip else None
        self.mode, self.group = t.shaping_mode, cfg.group
        self.preset = cfg.preset or None
        self.tensorboard = Path(cfg.tracking.tensorboard) if cfg.tracking.tensorboard else None
        self.evaluation = _eval_config(t.eval_every, t.eval_episodes)

    @classmethod
    def of(cls, cfg: Any, shaping_text: str, seeds: list[int], *, keep_params: bool) -> _Request:
        """Parse the shaping in the config's env (one --shaping error line)."""
        from symreward.expr import ExprError

        try:
            label, tree = resolve_shaping(shaping_text, cfg.env)
        except ExprError as exc:
            raise click.BadParameter(str(exc), param_hint="--shaping") from None
        return cls(cfg, label, tree, seeds, keep_params=keep_params)


def _check_outputs(request: _Request, db_path: Path | None, save_dir: Path | None) -> None:
    """Every refusal that can come before training: the store, the folders, the device, the
    number of steps, the memory."""
    if db_path is not None:
        _check_db(db_path)
    if save_dir is not None:
        _check_folder(save_dir, "--save")
    if request.tensorboard is not None:
        from symreward.tracking import TrackingError, check_folder

        try:
            check_folder(request.tensorboard, "--tensorboard")
        except TrackingError as exc:
            raise click.UsageError(str(exc)) from None
    from symreward.backends.resources import check_device

    try:
        check_device(request.device)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--device") from None
    least = min_train_steps(request.algo, hyperparams=request.hyper)
    if request.steps < least:
        raise click.BadParameter(f"PPO needs at least {least} steps (one rollout)",
                                 param_hint="--steps")
    try:
        check_train_memory(algo=request.algo, env=request.env, seeds=len(request.seeds),
                           steps=request.steps, eval_config=request.evaluation,
                           hyperparams=request.hyper, knobs="--seeds, --steps"
                           + (", --eval-episodes" if request.evaluation else ""))
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    if request.algo == "ppo" and request.steps % least:
        click.echo(_rounding_note(request.steps, least), err=True)


def _check_folder(folder: Path, option: str) -> None:
    """Refuse a folder that is a file or cannot be created (before training)."""
    from symreward.folders import make_folder

    try:
        make_folder(folder, option)
    except ValueError as exc:
        raise click.BadParameter(str(exc).removeprefix(f"{option} "), param_hint=option) from None


def _train(request: _Request) -> TrainRun:
    """Train with a progress bar on a terminal."""
    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)
    bar = tqdm(total=request.steps, unit="step", desc=f"{request.algo} x{len(request.seeds)}",
               disable=not sys.stdout.isatty(), leave=False)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        return run_training(algo=request.algo, env=request.env, shaping_tree=request.tree,
                            shaping_label=request.label, seeds=request.seeds, steps=request.steps,
                            device=request.device, shaping_clip=request.clip, progress=progress,
                            shaping_mode=request.mode, eval_config=request.evaluation,
                            preset=request.preset, hyperparams=request.hyper,
                            keep_params=request.keep_params)
    finally:
        bar.close()


def _write_outputs(run: TrainRun, request: _Request, *, out_dir: Path | None,
                   save_dir: Path | None, db_path: Path | None) -> dict[str, Any]:
    """Write --out, --save, --db and --tensorboard; the summary names what was written."""
    summary = run.summary()
    if out_dir is not None:
        write_run_dir(run, out_dir)
        summary["out"] = str(out_dir)
    if save_dir is not None:
        from symreward.training import AgentError, save_agents

        try:
            summary["saved"] = [str(p) for p in save_agents(run, save_dir)]
        except AgentError as exc:
            raise click.BadParameter(str(exc), param_hint="--save") from None
    if db_path is not None:
        summary["db"], summary["db_run_id"] = str(db_path), _store_or_refuse(run, db_path,
                                                                             request.group)
    if request.tensorboard is not None:
        from symreward.tracking import write_training

        write_training(request.tensorboard, run.results,
                       description=f"{run.algo} on {run.env}, shaping {request.label} "
                                   f"({request.mode}), {summary['total_steps']} steps per seed")
        summary["tensorboard"] = str(request.tensorboard)
    return summary


def _echo_report(run: TrainRun, request: _Request, summary: dict[str, Any], *,
                 out_dir: Path | None, save_dir: Path | None, db_path: Path | None) -> None:
    mode = (f" ({request.mode})" if request.tree is not None and request.mode != "additive"
            else "")
    click.echo(f"{run.algo} on {run.env}, shaping {request.label}{mode}, "
               f"{summary['total_steps']} steps per seed, "
               f"{_count(len(request.seeds), 'seed')} in {run.wall_time_s:.1f} s")
    _echo_seed_table(summary, shaped=request.tree is not None)
    spec = run.spec
    what = "" if spec.measure == "length" else f" {spec.measure}"
    click.echo(f"solved (100-episode mean{what} >= {spec.threshold:g}): "
               f"{summary['solved']}/{len(request.seeds)}")
    floors = ", ".join(f"{m} {f}" for m, f in summary["floors"].items() if f is not None)
    click.echo(f"steps to {spec.threshold:g} by metric ({', '.join(summary['floors'])}); floors "
               f"(the earliest step each can register): {floors}")
    if out_dir is not None:
        click.echo(f"wrote {out_dir}")
    if save_dir is not None:
        click.echo(f"saved {_count(len(request.seeds), 'agent')} into {save_dir} "
                   f"(symreward evaluate {summary['saved'][0]})")
    if request.tensorboard is not None:
        click.echo(f"wrote TensorBoard events for {_count(len(request.seeds), 'seed')} into "
                   f"{request.tensorboard} (tensorboard --logdir {request.tensorboard})")
    if db_path is not None:
        click.echo(f"stored as run {summary['db_run_id']} (group {request.group!r}) in {db_path}")
