"""Groups are named by the setting that differs (analysis.settings), whatever its key's name."""

from __future__ import annotations

from types import SimpleNamespace

import pandas as pd

from symreward.analysis.settings import parameter_labels


def _store(configs: dict[str, dict]) -> SimpleNamespace:
    rows = [{"group_label": g, "config": c} for g, c in configs.items()]
    return SimpleNamespace(runs=pd.DataFrame(rows))


def test_tournament_is_a_setting_although_it_contains_name() -> None:
    # "tournament" contains "name", which a substring filter of non-settings dropped (A4 unlabelled)
    store = _store({f"A4-{i}": {"group": f"A4-{i}", "seed_base": 132 + 10 * i,
                                "search": {"tournament": k, "mutation": 0.3}}
                    for i, k in enumerate((2, 5, 7))})
    assert parameter_labels(store, ["A4-0", "A4-1", "A4-2"]) == {
        "A4-0": "tournament = 2", "A4-1": "tournament = 5", "A4-2": "tournament = 7"}


def test_seeds_groups_and_backends_are_not_settings() -> None:
    store = _store({"A2-0": {"group": "A2-0", "seed_base": 72, "training": {"backend": "inprocess"},
                             "search": {"mutation": 0.2}},
                    "A2-1": {"group": "A2-1", "seed_base": 82, "training": {"backend": "processes"},
                             "search": {"mutation": 0.3}}})
    assert parameter_labels(store, ["A2-0", "A2-1"]) == {"A2-0": "mutation = 0.2",
                                                        "A2-1": "mutation = 0.3"}


def test_execution_keys_are_not_settings() -> None:
    store = _store({"A3-0": {"training": {"workers_force": False}, "search": {"crossover": 0.3}},
                    "A3-1": {"training": {"workers_force": True}, "search": {"crossover": 0.5}}})
    assert parameter_labels(store, ["A3-0", "A3-1"]) == {"A3-0": "crossover = 0.3",
                                                        "A3-1": "crossover = 0.5"}
