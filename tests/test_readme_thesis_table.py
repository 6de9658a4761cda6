"""The table "Where the thesis is silent or inconsistent, and what we chose" quotes the code.

The table lives in ``docs/guide/thesis-choices.md`` (it moved there from the README).

Every backticked ``key = value`` in the table's "default" and "`thesis` preset" columns is read
(TOML values) and compared with what the code holds:

* ``dotted.key = v``: the resolved :class:`symreward.config.RunConfig` (defaults, or
  ``preset="thesis"`` in the preset column);
* ``NAME: key = v``: experiment NAME's definition (a field of it, a key of its ``search`` /
  ``base`` table, or the list of that key over its grid configurations);
* ``symreward.module.NAME = v``: a module constant.

A preset cell starting with "same" means the preset keeps the default: every config key of
that row's default column must then have the same value under the preset. The few figures the
table derives from the code (learning rates, the division gap, the thesis function's penalty)
are recomputed here.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from symreward.config import flatten, load_config, parse_set, to_dict
from symreward.experiments.definitions import load_experiment
from symreward.presets import PRESETS

PAGE = Path(__file__).resolve().parents[1] / "docs" / "guide" / "thesis-choices.md"
HEADING = "# Where the thesis is silent or inconsistent, and what we chose"
COLUMNS = ("item", "the thesis", "default", "`thesis` preset", "why")
SPAN = re.compile(r"`([^`]+)`")
ASSIGNMENT = re.compile(r"^(?:(?P<exp>[A-Z][A-Z0-9]*): )?(?P<key>[A-Za-z_][\w.]*) = (?P<value>.+)$")


def _rows() -> list[dict[str, str]]:
    """The table's body rows as ``{column: cell text}``."""
    text = PAGE.read_text(encoding="utf-8")
    assert text.count(HEADING) == 1, "the page has the table's heading once"
    section = text.split(HEADING, 1)[1].split("\n## ", 1)[0]
    lines = [ln.strip() for ln in section.splitlines() if ln.strip().startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert tuple(header) == COLUMNS
    rows = []
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert len(cells) == len(COLUMNS), f"a cell holds a '|' or one is missing: {line[:60]}"
        rows.append(dict(zip(COLUMNS, cells)))
    return rows


def _assignments(cell: str) -> list[tuple[str | None, str, Any]]:
    """``(experiment or None, key, value)`` of every backticked ``key = value`` in ``cell``."""
    out = []
    for span in SPAN.findall(cell):
        m = ASSIGNMENT.match(span)
        if m:
            _key, value = parse_set(f"v={m['value']}")
            out.append((m["exp"], m["key"], value))
    return out


def _plain(value: Any) -> Any:
    """Tuples as lists, as the table (TOML) writes them."""
    return json.loads(json.dumps(value))


def _experiment_value(name: str, key: str) -> Any:
    exp = load_experiment(name)
    if key in {f.name for f in dataclasses.fields(exp)}:
        return _plain(getattr(exp, key))
    tables = {**exp.base, **exp.search}
    if key in tables:
        return _plain(tables[key])
    values = [c.settings[key] for c in exp.config_settings() if key in c.settings]
    assert values, f"experiment {name} has no {key!r}"
    return _plain(values)


def _module_value(key: str) -> Any:
    module, _, name = key.rpartition(".")
    return _plain(getattr(importlib.import_module(module), name))


def _code_value(exp: str | None, key: str, config: dict[str, Any]) -> Any:
    if exp is not None:
        return _experiment_value(exp, key)
    if key.startswith("symreward."):
        return _module_value(key)
    assert key in config, f"{key!r} is not a config key"
    return config[key]


CONFIGS = {
    "default": flatten(to_dict(load_config())),
    "`thesis` preset": flatten(to_dict(load_config(preset="thesis"))),
}


def _checks() -> list[tuple[str, str, str | None, str, Any]]:
    """``(row item, column, experiment, key, quoted value)`` of every checkable span."""
    out = []
    for row in _rows():
        for column in ("default", "`thesis` preset"):
            for exp, key, value in _assignments(row[column]):
                out.append((row["item"], column, exp, key, value))
    return out


@pytest.mark.parametrize("item,column,exp,key,quoted", _checks(),
                         ids=lambda v: v if isinstance(v, str) else None)
def test_quoted_value_is_the_code(item: str, column: str, exp: str | None, key: str,
                                  quoted: Any) -> None:
    assert _code_value(exp, key, CONFIGS[column]) == quoted, f"row {item!r}, {column}: {key}"


def test_the_table_checks_enough_values() -> None:
    checks = _checks()
    assert len(checks) >= 40
    assert {column for _i, column, *_rest in checks} == set(CONFIGS)


def test_same_means_the_preset_keeps_the_default() -> None:
    preset = CONFIGS["`thesis` preset"]
    same_rows = [r for r in _rows() if r["`thesis` preset"].startswith("same")]
    assert len(same_rows) >= 10
    for row in same_rows:
        for exp, key, value in _assignments(row["default"]):
            if exp is None and not key.startswith("symreward."):
                assert preset[key] == value, f"row {row['item']!r}: the preset changes {key}"


def test_every_preset_value_is_in_the_table() -> None:
    quoted = {key: value for _i, column, exp, key, value in _checks()
              if column == "`thesis` preset" and exp is None}
    for key, value in PRESETS["thesis"].items():
        assert quoted.get(key) == _plain(value), f"the table does not quote {key} = {value!r}"


def _row(word: str) -> dict[str, str]:
    (row,) = [r for r in _rows() if r["item"] == word]
    return row


def test_learning_rates_quoted_for_the_arena_schedule() -> None:
    from symreward.hyperparams import build_rl_config
    from symreward.rl.ppo import _learning_rate

    hyper = load_config(preset="thesis").training.ppo
    final = build_rl_config("ppo", hyper, total_timesteps=500_000)
    fitness = build_rl_config("ppo", hyper, total_timesteps=50 * 512, schedule_timesteps=500_000)
    cell = _row("learning-rate schedule")["`thesis` preset"]

    def quoted(cfg: object, first_digits: int) -> str:
        first, last = _learning_rate(cfg, 1), _learning_rate(cfg, cfg.num_updates)
        return f"{first:.{first_digits}e} -> {last:.2e}".replace("e-04", "e-4")

    assert quoted(final, 1) in cell  # 2.5e-4 -> 2.34e-4 over 500,000 steps
    assert quoted(fitness, 2) in cell  # 2.50e-4 -> 2.49e-4 over 50 phases


def test_manual_function_division_gap_is_as_quoted() -> None:
    from symreward.expr.primitives import adiv, div

    numerators = np.linspace(-3.0, 3.0, 101)
    for denominator in (0.2095, 2.4, 2.0):  # B's manual function's denominators
        a, d = adiv(numerators, denominator), div(numerators, denominator)
        rel = np.abs(a - d)[d != 0] / np.abs(d[d != 0])
        assert rel.max() < 5e-6
    assert "less than 5e-6 relative" in _row("protected division")["why"]


def test_thesis_function_penalty_is_as_quoted() -> None:
    from symreward.expr import parse_expr, reading_pset
    from symreward.expr.evaluate import evaluate_numpy
    from symreward.fitness import domain_penalty, domain_states

    f = load_config().fitness
    states = domain_states(low=f.domain_low, high=f.domain_high, n=f.domain_samples,
                           seed=f.domain_seed)
    expr = load_experiment("C").thesis_expr
    values = evaluate_numpy(parse_expr(expr), states, pset=reading_pset())
    violation = domain_penalty(values)
    why = _row("penalty weights")["why"]
    assert f"`{expr}`" in why
    assert f"by {violation:.2f} on average" in why
    assert f"about {round(violation * f.lambda_domain, -2):,.0f}" in why
