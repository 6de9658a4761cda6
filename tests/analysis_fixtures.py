"""Small symreward stores for the analysis tests, written row by row against the store schema.

The schema is the one symreward.store writes; these helpers do not import the store writer, so
the analysis tests pin the contract the analysis reads (analysis.load.COLUMN_KINDS).
"""

from __future__ import annotations

import json
import re
import sqlite3
from pathlib import Path
from collections.abc import Mapping, Sequence

import numpy as np

SCHEMA_SQL = """
CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE runs(run_id INTEGER PRIMARY KEY, kind TEXT NOT NULL,
     group_label TEXT NOT NULL, algo TEXT NOT NULL, env TEXT NOT NULL, seed INTEGER NOT NULL,
     config_json TEXT NOT NULL, versions_json TEXT NOT NULL, git_sha TEXT,
     status TEXT NOT NULL, created_at TEXT NOT NULL, finished_at TEXT);
CREATE TABLE evaluations(eval_id INTEGER PRIMARY KEY,
     run_id INTEGER NOT NULL REFERENCES runs(run_id),
     generation INTEGER NOT NULL, idx INTEGER NOT NULL, parent_ids TEXT NOT NULL,
     operator TEXT NOT NULL, expr TEXT NOT NULL, canonical_key TEXT NOT NULL,
     size INTEGER NOT NULL, depth INTEGER NOT NULL, train_seed INTEGER NOT NULL,
     curve_json TEXT NOT NULL, components_json TEXT NOT NULL, fitness REAL NOT NULL,
     wall_time_s REAL NOT NULL, trained INTEGER NOT NULL, reused_from INTEGER,
     UNIQUE(run_id, generation, idx));
CREATE TABLE generations(run_id INTEGER NOT NULL, generation INTEGER NOT NULL,
     members_json TEXT NOT NULL, stats_json TEXT NOT NULL, PRIMARY KEY(run_id, generation));
CREATE TABLE checkpoints(run_id INTEGER PRIMARY KEY, generation INTEGER NOT NULL,
     state_json TEXT NOT NULL);
CREATE TABLE trainings(training_id INTEGER PRIMARY KEY,
     run_id INTEGER NOT NULL REFERENCES runs(run_id),
     algo TEXT NOT NULL, env TEXT NOT NULL, shaping TEXT NOT NULL,
     seed INTEGER NOT NULL, total_steps INTEGER NOT NULL,
     episode_end_steps_json TEXT NOT NULL, episode_lengths_json TEXT NOT NULL,
     episode_returns_json TEXT NOT NULL, metrics_json TEXT NOT NULL,
     steps_to_threshold INTEGER, final_mean_length REAL NOT NULL);
"""

#: Valid prefix expressions over the CartPole variables. Index 0 and 1 are the same function
#: (commuted), so they share a canonical key.
POOL = (
    "add(x, theta)",
    "add(theta, x)",
    "mul(theta, theta)",
    "sub(1, abs(theta))",
    "neg(abs(omega))",
    "sub(1, div(add(abs(div(theta, 0.2095)), abs(div(x, 2.4))), 2))",
    "add(mul(x, 0.5), neg(v))",
    "div(theta, 0.2095)",
    "sub(x, x)",
    "abs(add(theta, mul(omega, 0.1)))",
)
CANONICAL = {POOL[1]: POOL[0]}
COMPONENT_NAMES = ("performance", "domain", "const", "forgetting", "volatility")


def expr_size(expr: str) -> int:
    """Node count of a prefix expression: its names and numbers."""
    return len(re.findall(r"[A-Za-z_][A-Za-z_0-9]*|-?\d+(?:\.\d+)?", expr))


def expr_depth(expr: str) -> int:
    """DEAP height (a terminal has depth 0): the deepest parenthesis nesting."""
    depth = best = 0
    for ch in expr:
        if ch == "(":
            depth += 1
            best = max(best, depth)
        elif ch == ")":
            depth -= 1
    return best


def create_store(path: Path, *, wal: bool = True) -> sqlite3.Connection:
    """A new empty store at ``path`` with the meta rows; the caller closes the connection."""
    conn = sqlite3.connect(path)
    if wal:
        conn.execute("PRAGMA journal_mode=WAL")
    conn.executescript(SCHEMA_SQL)
    conn.executemany(
        "INSERT INTO meta(key, value) VALUES (?, ?)",
        [("app", "symreward"), ("schema_version", "1")],
    )
    conn.commit()
    return conn


def add_run(
    conn: sqlite3.Connection, *, kind: str = "evolve", group: str = "default", algo: str = "ppo",
    env: str = "CartPole", seed: int = 0, status: str = "finished",
) -> int:
    cur = conn.execute(
        "INSERT INTO runs(kind, group_label, algo, env, seed, config_json, versions_json, git_sha,"
        " status, created_at, finished_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (kind, group, algo, env, seed, json.dumps({"seed": seed}),
         json.dumps({"symreward": "0.1.0"}), None, status, "2026-01-01T00:00:00",
         None if status == "running" else "2026-01-01T01:00:00"),
    )
    return int(cur.lastrowid)


def add_evaluation(
    conn: sqlite3.Connection, run_id: int, *, generation: int, idx: int, expr: str, fitness: float,
    parents: Sequence[int] = (), operator: str = "init",
    components: Mapping[str, float] | None = None,
    canonical_key: str | None = None, trained: int = 1, reused_from: int | None = None,
) -> int:
    if components is None:
        components = {"performance": fitness + 0.1, "domain": 0.0, "const": 0.1,
                      "forgetting": 0.0, "volatility": 0.0}
    curve = {"steps": [1000, 2000], "mean_length": [20.0, 20.0 + fitness]}
    cur = conn.execute(
        "INSERT INTO evaluations(run_id, generation, idx, parent_ids, operator, expr,"
        " canonical_key, size, depth, train_seed, curve_json, components_json, fitness,"
        " wall_time_s, trained, reused_from)"
        " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (run_id, generation, idx, json.dumps(list(parents)), operator, expr,
         canonical_key or CANONICAL.get(expr, expr), expr_size(expr), expr_depth(expr), 7,
         json.dumps(curve), json.dumps(dict(components)), float(fitness), 0.5, trained,
         reused_from),
    )
    return int(cur.lastrowid)


def add_generation(
    conn: sqlite3.Connection, run_id: int, generation: int, members: Sequence[int]
) -> None:
    conn.execute(
        "INSERT INTO generations(run_id, generation, members_json, stats_json) VALUES (?, ?, ?, ?)",
        (run_id, generation, json.dumps(list(members)), json.dumps({"best": 0.0})),
    )


def add_training(
    conn: sqlite3.Connection, run_id: int, *, seed: int, total_steps: int, shaping: str = "none",
    algo: str = "ppo", env: str = "CartPole", steps_to_threshold: int | None = None,
    end_steps: Sequence[int] | None = None, lengths: Sequence[int] | None = None,
) -> int:
    """A training row; without ``lengths`` the curve rises linearly to 500 by the threshold step."""
    if lengths is None:
        reach = steps_to_threshold or 2 * total_steps
        end_steps, lengths, step = [], [], 0
        while True:
            length = int(min(500, 10 + 490 * step / reach))
            if step + length > total_steps:
                break
            step += length
            end_steps.append(step)
            lengths.append(length)
    final = float(np.mean(lengths[-100:]))
    cur = conn.execute(
        "INSERT INTO trainings(run_id, algo, env, shaping, seed, total_steps,"
        " episode_end_steps_json, episode_lengths_json, episode_returns_json, metrics_json,"
        " steps_to_threshold, final_mean_length) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (run_id, algo, env, shaping, seed, total_steps, json.dumps(list(end_steps)),
         json.dumps(list(lengths)), json.dumps([float(v) for v in lengths]), json.dumps({}),
         steps_to_threshold, final),
    )
    return int(cur.lastrowid)


def evolution_store(
    path: Path, *, groups: Mapping[str, int] | None = None, generations: int = 3, pop: int = 4,
    seed: int = 0, offsets: Mapping[str, float] | None = None, last_running: bool = False,
) -> Path:
    """An evolution study: ``groups`` maps group label -> number of runs.

    Fitness grows with the generation; ``offsets`` shifts a group's fitness (to make groups differ).
    Each generation's population is recorded in ``generations``.
    """
    rng = np.random.default_rng(seed)
    conn = create_store(path)
    for label, n_runs in (groups or {"default": 1}).items():
        for r in range(n_runs):
            status = "running" if (last_running and r == n_runs - 1) else "finished"
            run_id = add_run(conn, kind="evolve", group=label, seed=r, status=status)
            previous: list[int] = []
            for g in range(generations):
                members = []
                for i in range(pop):
                    expr = POOL[int(rng.integers(len(POOL)))]
                    shift = (offsets or {}).get(label, 0.0)
                    fitness = 100.0 + 20.0 * g + shift + float(rng.normal(0, 5))
                    parents = [] if g == 0 else [int(p) for p in rng.choice(previous, 2)]
                    op = "init" if g == 0 else ("crossover" if i % 2 else "mutation")
                    members.append(add_evaluation(
                        conn, run_id, generation=g, idx=i, expr=expr, fitness=round(fitness, 3),
                        parents=parents, operator=op,
                    ))
                add_generation(conn, run_id, g, members)
                previous = members
    conn.commit()
    conn.close()
    return path


def training_store(
    path: Path, *, groups: Mapping[str, Sequence[int | None]], total_steps: int = 20_000,
    env: str = "CartPole",
) -> Path:
    """A training study: ``groups`` maps group label -> steps_to_threshold per seed
    (None: never reached)."""
    conn = create_store(path)
    for label, reach in groups.items():
        run_id = add_run(conn, kind="train", group=label, env=env)
        shaping = "none" if label.endswith("none") else POOL[5]
        for seed, steps in enumerate(reach):
            add_training(conn, run_id, seed=seed, total_steps=total_steps, shaping=shaping,
                         env=env, steps_to_threshold=steps)
    conn.commit()
    conn.close()
    return path
