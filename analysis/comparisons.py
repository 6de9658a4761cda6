"""How the report's comparisons are tested and corrected: pairing by seed and Holm families.

- **Which test.** Two groups whose runs (or trainings) share their seeds by design are compared
  pair by pair (:func:`analysis.stats.pairing`): the Wilcoxon signed-rank test over the shared
  seeds for fitness and final performance, the paired sign test for censored times to
  threshold (:func:`analysis.stats.paired_sign_test`); otherwise Mann-Whitney U (and the
  log-rank test for times). A design says so in its stored run configs
  (``paired_by_seed``, :func:`declared_pairing`); where it says nothing, groups are paired
  when their seed sets are equal and at least :data:`analysis.stats.MIN_PAIRS` large.
- **Which Holm family** (``symreward analyze --holm-family``), always within one measure (or
  convergence metric), since each answers its own question:

  * ``experiment`` (default): every comparison of one experiment together, the experiment
    being the label's first ``/``- or ``-``-separated part (A2's three comparisons; C's
    comparisons on all eight environments);
  * ``family``: each family of groups on its own (``C/HighGravity``; the correction before
    families were an option);
  * ``all``: every comparison of the store;
  * ``none``: no correction (the adjusted p is the raw p, family size 1).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .load import Store

# stats (scipy) and load (pandas) are imported where used: the analyze command reads these two
# constants when ``symreward --help`` builds its options.
HOLM_FAMILIES = ("experiment", "family", "all", "none")
DEFAULT_HOLM_FAMILY = "experiment"

#: The stored run-config key naming a group's pairing block: groups of one block share their
#: seeds by design (:mod:`symreward.experiments.runner`, "Pairing convention").
PAIRED_KEY = "paired_by_seed"


def experiment_of(label: str) -> str:
    """The experiment of a group label or family: its first ``/``- or ``-``-separated part
    (``C/HighGravity/none`` -> ``C``, ``A2-1`` -> ``A2``); a family of groups that share their
    seeds (:data:`SEED_FAMILY`) is its own experiment."""
    if label.startswith(SEED_FAMILY):
        return label
    return re.split(r"[/-]", label, maxsplit=1)[0] or label


#: The name prefix of a family formed by shared seeds rather than by labels
#: (:func:`seed_families`): ``"same seeds: none, abs_theta, mine"``.
SEED_FAMILY = "same seeds: "


def seed_families(
    families: Mapping[str, Sequence[str]], seeds: Mapping[str, Sequence[int]],
    env_of: Mapping[str, str] | None = None,
) -> tuple[dict[str, list[str]], dict[str, set[frozenset[str]]], list[str]]:
    """Label families (``families``: name -> groups, already split by environment) plus one
    family per set of groups that share exactly their seeds, whatever their labels, where at
    least one of them is alone in its label family (``none``, ``abs_theta`` and ``mine``
    trained on the same seeds are compared as ``cmp/none``, ``cmp/abs_theta`` and
    ``cmp/mine`` are). Groups of different environments (``env_of``) never share a family.

    Returns:
        The families; per seed family, the pairs (frozensets of two labels) it holds that
        their label family compares already (skip them there); and the groups alone in their label family
        that no other group shares the seeds of (compared with nothing: say why).
    """
    out = {name: list(members) for name, members in families.items()}
    members = [g for group_list in families.values() for g in group_list]
    alone = {group_list[0] for group_list in families.values() if len(group_list) == 1}

    def key(g: str) -> tuple[str | None, frozenset[int]]:
        return ((env_of or {}).get(g), frozenset(int(x) for x in seeds.get(g, ())))

    buckets: dict[tuple[str | None, frozenset[int]], list[str]] = {}
    for g in members:
        if key(g)[1]:
            buckets.setdefault(key(g), []).append(g)
    skip: dict[str, set[frozenset[str]]] = {}
    unmatched = []
    for bucket in buckets.values():
        if not alone.intersection(bucket):
            continue
        if len(bucket) < 2:
            unmatched.append(bucket[0])
            continue
        name = SEED_FAMILY + ", ".join(bucket)
        out[name] = list(bucket)
        skip[name] = {frozenset((a, b)) for i, a in enumerate(bucket) for b in bucket[i + 1:]
                      if a not in alone and b not in alone}
    unmatched += [g for g in members if g in alone and not key(g)[1]]
    return out, skip, [g for g in members if g in unmatched]


def unmatched_note(section: str, unmatched: Sequence[str], seeds: Mapping[str, Sequence[int]],
                   ) -> str | None:
    """The warning for groups compared with no other (:func:`seed_families`), saying why and
    how to get a comparison; None where there are none."""
    if not unmatched:
        return None
    names = ", ".join(repr(g) for g in unmatched)
    return (f"{section}: {'group' if len(unmatched) == 1 else 'groups'} {names} "
            f"{'is' if len(unmatched) == 1 else 'are'} compared with no other group: groups are "
            "compared within a family (labels that agree up to the last '/' or '-', e.g. "
            "'cmp/none' and 'cmp/mine') or, alone in theirs, with the groups trained on exactly "
            "the same seeds, and none shares "
            f"{'its' if len(unmatched) == 1 else 'their'} family or seeds; label them "
            "F/<name> or train them on the same seeds to compare them")


def holm_family_name(scope: str, family: str) -> str | None:
    """The name of the Holm family a comparison of group family ``family`` belongs to under
    ``scope`` (see the module docstring); None under ``none``."""
    if scope not in HOLM_FAMILIES:
        raise ValueError(f"Holm family {scope!r} is not one of {HOLM_FAMILIES}")
    if scope == "none":
        return None
    return {"experiment": experiment_of(family), "family": family, "all": "all"}[scope]


def apply_holm(
    rows: list[dict[str, Any]], *, scope: str, alpha: float, measure: str, p_key: str = "p",
    prefix: str = "",
) -> None:
    """Holm-correct ``rows`` in place over the families of ``scope``, per value of the row key
    ``measure``: writes ``<prefix>p_holm`` and ``<prefix>reject`` (and, without a prefix,
    ``holm_scope``, ``holm_family`` and ``holm_family_size``) from each row's ``p_key``."""
    from . import stats

    names = [holm_family_name(scope, str(r["family"])) for r in rows]
    keys = [(r[measure], n if n is not None else i) for i, (r, n) in enumerate(zip(rows, names))]
    adjusted, reject, sizes = stats.holm_by_family([r[p_key] for r in rows], keys, alpha=alpha)
    for r, name, p_adj, rej, size in zip(rows, names, adjusted, reject, sizes, strict=True):
        r[f"{prefix}p_holm"], r[f"{prefix}reject"] = float(p_adj), bool(rej)
        if not prefix:
            r.update(holm_scope=scope, holm_family=name, holm_family_size=int(size))


def holm_text(row: Mapping[str, Any]) -> str:
    """'experiment C (24 tests)', 'family A1 (3 tests)', 'all (40 tests)' or 'none'."""
    name, size = row.get("holm_family"), row.get("holm_family_size")
    if name is None:
        return "none"
    scope = row.get("holm_scope")
    head = name if scope == "all" else f"{scope} {name}"
    return f"{head} ({size} test{'s' if size != 1 else ''})"


def describe_test(row: Mapping[str, Any]) -> str:
    """'Wilcoxon signed-rank (paired by seed: 20 shared seeds)'."""
    return f"{row.get('test')} ({row.get('test_reason')})"


def _block(config: Any) -> str | None:
    """A run config's pairing block (``paired_by_seed``, a string); None where it has none."""
    value = config.get(PAIRED_KEY) if isinstance(config, Mapping) else None
    return value if isinstance(value, str) else None


def declared_pairing(store: Store) -> Callable[[str, str], bool | None]:
    """(group a, group b) -> what the design declares about pairing the two, from the runs'
    stored configs (the convention of :mod:`symreward.experiments.runner`): a ``train``
    group's config names its pairing block in ``paired_by_seed`` (``"B/ppo"``, ``"C"``), and
    groups of one block trained on the same seeds by design.

    True where every run of both groups names the same block; False where both name blocks
    but not one same block (independent by design); None where a group names none (search
    groups, V's, stores written before the key existed): the analysis then pairs only groups
    whose seed sets are equal and large enough (:func:`analysis.stats.pairing`).
    """
    blocks: dict[str, set[str | None]] = {}
    if "config" in store.runs.columns:
        for label, config in zip(store.runs["group_label"], store.runs["config"], strict=True):
            blocks.setdefault(str(label), set()).add(_block(config))

    def declared(a: str, b: str) -> bool | None:
        ba, bb = blocks.get(a, {None}), blocks.get(b, {None})
        if None in ba or None in bb:
            return None
        return len(ba) == 1 and ba == bb

    return declared


def run_seeds(store: Store) -> dict[int, int]:
    """run_id -> the run's seed."""
    return {int(r): int(s) for r, s in zip(store.runs["run_id"], store.runs["seed"], strict=True)}


def paired_note(rows: Sequence[Mapping[str, Any]], section: str, *,
                logrank_beside: bool = False) -> str | None:
    """A warning naming how many comparisons of ``section`` were paired, and what that means
    (``logrank_beside``: the rows also show the log-rank test); None where none was."""
    from . import stats

    tests = sorted({str(r["test"]) for r in rows if r.get("paired")})
    if not tests:
        return None
    n = sum(1 for r in rows if r.get("paired"))
    text = (f"{section}: {n} of {len(rows)} comparisons are paired by seed (their groups share "
            f"their seeds): {', '.join(tests)}")
    if stats.SIGN in tests:
        text += ("; for steps to threshold the paired sign test counts, per shared seed, which "
                 "arm reached the threshold first (the log-rank test stratified by seed; a "
                 "pair where both runs never reached it, or one stopped before the other's "
                 "time, says nothing)")
        if logrank_beside:
            text += "; the log-rank p shown beside it assumes independent groups"
    return text

