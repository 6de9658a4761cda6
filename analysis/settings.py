"""Groups named by what differs: the settings in which their runs' stored configs differ.

One helper for the figures (:mod:`analysis.exports`) and the tables and statistics
(:mod:`analysis.report`), so both name a group alike (``mutation = 0.2``, not ``A2-0``);
:func:`name_groups` writes the names into the report's records.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from symreward.config import EXECUTION_KEYS

from .grouping import families

if TYPE_CHECKING:
    from .load import Store


def _flat(config: Any, prefix: str = "") -> dict[str, Any]:
    """A nested config as dotted keys -> leaf values."""
    if not isinstance(config, Mapping):
        return {prefix: config} if prefix else {}
    out: dict[str, Any] = {}
    for key, value in config.items():
        out.update(_flat(value, f"{prefix}{key}.") if isinstance(value, Mapping)
                   else {f"{prefix}{key}": value})
    return out


#: Last parts of config keys that differ between groups without being the setting compared
#: (matched whole: ``name`` must not hide ``tournament``); the keys that change only how a run
#: executes (``symreward.config.EXECUTION_KEYS``: workers, batch sizes, ...) are left out too.
_NOT_SETTINGS = frozenset({"group", "seed", "seed_base", "runs", "label", "name", "ray_address",
                           "backend", "workers"})


def parameter_labels(store: Store, labels: list[str]) -> dict[str, str]:
    """Group label -> the settings in which its runs' stored config differs from its family's
    other groups (``mutation = 0.2``, one line each, the last key part where it is unique);
    the group label where the configs do not say (no config, nothing or more than three
    settings differ)."""
    if "config" not in store.runs.columns or len(labels) < 2:
        return {g: g for g in labels}
    configs = {}
    for g in labels:
        rows = store.runs[store.runs["group_label"] == g]
        configs[g] = _flat(rows["config"].iloc[0]) if len(rows) else {}
    keys = sorted({k for c in configs.values() for k in c})
    differing = [k for k in keys
                 if k.split(".")[-1] not in _NOT_SETTINGS and k not in EXECUTION_KEYS
                 and len({repr(c.get(k)) for c in configs.values()}) > 1]
    if not differing or len(differing) > 3:
        return {g: g for g in labels}
    names = _short_keys(differing)
    return {g: "\n".join(f"{names[k]} = {_setting_value(configs[g].get(k))}" for k in differing)
            for g in labels}


def _short_keys(keys: list[str]) -> dict[str, str]:
    """Dotted key -> its last part where that is unique among ``keys``, else the full key."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (tail if last.count(tail) == 1 else k) for k, tail in zip(keys, last, strict=True)}


def _setting_value(value: Any) -> str:
    return "--" if value is None else f"{value:g}" if isinstance(value, float) else str(value)


#: A label's last part that is only an index (``A2-0``): it says nothing about the group.
_INDEX = re.compile(r"[0-9]+")


def setting_names(store: Store, families: Mapping[str, list[str]]) -> dict[str, str | None]:
    """Group label -> the settings that tell it apart from its family's other groups, on one
    line (``mutation = 0.2; crossover = 0.5``), or None where the label stays its name.

    Only groups whose label ends in a bare index (``A2-0``, ``A2-1``) are named by their
    settings: a label that names its arm (``B/ppo/evolved``) already says what differs, where
    the differing config value would be a whole expression. None also where the configs do not
    say (:func:`parameter_labels`) or two groups of the family would get the same name.

    Args:
        families: family -> its group labels (:func:`analysis.grouping.families`).
    """
    out: dict[str, str | None] = {}
    for family, labels in families.items():
        indexed = all(_INDEX.fullmatch(re.split(r"[/-]", g)[-1]) for g in labels)
        names = parameter_labels(store, labels) if indexed else {g: g for g in labels}
        named = {g: names[g].replace("\n", "; ") for g in labels if names[g] != g}
        unique = len(set(named.values())) == len(named) == len(labels)
        out.update({g: named.get(g) if unique else None for g in labels})
    return out



def name_groups(report: dict[str, Any], store: Store) -> None:
    """Add to every record of ``report`` that names a group the setting that tells it apart
    (``setting``, ``a_setting`` / ``b_setting``, ``base_setting`` / ``new_setting``; None where
    the label is its name): :func:`setting_names` of the families of ``report["groups"]``."""
    names = setting_names(store, families([g["group"] for g in report["groups"]]))
    tr, evo = report["training"], report["evolution"]
    for records, keys in (
            (report["groups"], ("group",)), (evo["summary"], ("group",)),
            (tr["summary"], ("group",)), (tr.get("convergence", []), ("group",)),
            (tr.get("reward_scale", []), ("group",)), (evo["comparisons"], ("a", "b")),
            (tr["comparisons"], ("a", "b")), (tr["convergence_comparisons"], ("base", "new")),
            (tr.get("convergence_power", []), ("base",)),
            (report["diversity_by_group"], ("group_label",))):
        for r in records:
            for key in keys:
                named = "setting" if key in ("group", "group_label") else f"{key}_setting"
                r[named] = names.get(r[key])
