"""Groups: random-search writes group 'random' by default (evolve: 'default'), an older store's
random runs in 'default' still resume, and analyze --stats compares groups that share their
seeds whatever their labels (or says why it does not)."""

from __future__ import annotations

import sqlite3

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.search import SyntheticEvaluator

SMALL = ["--set", "search.population=6", "--set", "search.generations=2",
         "--set", "training.phases=4"]


@pytest.fixture()
def synthetic(monkeypatch):
    def make(cfg):
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps,
                                  n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def groups(db) -> list[tuple[str, str]]:
    conn = sqlite3.connect(db)
    try:
        return conn.execute("SELECT kind, group_label FROM runs ORDER BY run_id").fetchall()
    finally:
        conn.close()


def test_evolve_and_random_search_default_to_different_groups(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    assert invoke("evolve", "--db", str(db), *SMALL).exit_code == 0
    assert invoke("random-search", "--db", str(db), *SMALL).exit_code == 0
    assert groups(db) == [("evolve", "default"), ("random", "random")]
    # a named group wins, from the option, --set or the config file
    assert invoke("random-search", "--db", str(db), *SMALL, "--group", "r2").exit_code == 0
    assert invoke("random-search", "--db", str(db), *SMALL, "--set", "group=r3").exit_code == 0
    toml = tmp_path / "c.toml"
    toml.write_text('group = "r4"\n')
    assert invoke("random-search", "--db", str(db), *SMALL, "--config", str(toml)).exit_code == 0
    assert [g for _, g in groups(db)] == ["default", "random", "r2", "r3", "r4"]


def test_resume_of_an_older_store_finds_its_random_runs_in_default(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    assert invoke("random-search", "--db", str(db), *SMALL, "--group", "default").exit_code == 0
    res = invoke("random-search", "--db", str(db), *SMALL, "--resume")
    assert res.exit_code == 0, res.output
    assert "resuming the random-search runs of group 'default'" in res.stderr
    assert groups(db) == [("random", "default")]  # resumed, no new group


def test_resume_prefers_the_random_group_where_it_exists(tmp_path, synthetic) -> None:
    db = tmp_path / "s.db"
    assert invoke("random-search", "--db", str(db), *SMALL, "--group", "default").exit_code == 0
    assert invoke("random-search", "--db", str(db), *SMALL).exit_code == 0
    res = invoke("random-search", "--db", str(db), *SMALL, "--resume")
    assert res.exit_code == 0 and "group 'default'" not in res.stderr
    assert groups(db) == [("random", "default"), ("random", "random")]


def test_api_random_search_defaults_to_the_random_group(tmp_path, monkeypatch) -> None:
    import symreward
    import symreward.backends as backends

    monkeypatch.setattr(backends, "make_evaluator", lambda cfg: SyntheticEvaluator(
        phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases))
    over = ["search.population=6", "search.generations=2", "training.phases=4",
            "training.backend=inprocess"]
    symreward.evolve(db=tmp_path / "s.db", random_search=True, overrides=over)
    symreward.evolve(db=tmp_path / "s.db", overrides=over)
    assert groups(tmp_path / "s.db") == [("random", "random"), ("evolve", "default")]


# --------------------------------------------------------------------- analyze --stats families
def _training_groups(path, labels, seeds=6):
    from analysis_fixtures import training_store

    reach = {"none": 9000, "abs_theta": 6000, "mine": 3000, "other": 5000}
    return training_store(path, groups={
        label: [reach[label.split("/")[-1]] + 500 * s for s in range(seeds)] for label in labels})


def _report(path):
    from symreward.analysis.load import open_store
    from symreward.analysis.report import build_report

    return build_report(open_store(path), with_stats=True, n_resamples=50, semantic=False,
                        simplify=False)


@pytest.mark.parametrize("prefix", ["", "cmp/"])
def test_groups_that_share_their_seeds_are_compared_whatever_their_labels(tmp_path,
                                                                          prefix) -> None:
    labels = [f"{prefix}{n}" for n in ("none", "abs_theta", "mine")]
    report = _report(_training_groups(tmp_path / "t.db", labels))
    pairs = {(r["a"], r["b"]) for r in report["training"]["comparisons"]}
    assert pairs == {(labels[0], labels[1]), (labels[0], labels[2]), (labels[1], labels[2])}
    assert all(r["paired"] for r in report["training"]["comparisons"])  # 6 shared seeds
    conv = report["training"]["convergence_comparisons"]
    assert {(r["base"], r["new"]) for r in conv} >= {(labels[0], labels[1]),
                                                     (labels[0], labels[2])}
    if not prefix:
        assert {r["family"] for r in conv} == {"same seeds: none, abs_theta, mine"}
    assert not any("compared with no other group" in w for w in report["warnings"])


def test_a_lonely_group_is_compared_with_a_family_that_shares_its_seeds(tmp_path) -> None:
    report = _report(_training_groups(tmp_path / "t.db", ["cmp/none", "cmp/abs_theta", "mine"]))
    pairs = {(r["a"], r["b"], r["family"]) for r in report["training"]["comparisons"]
             if r["measure"] == "final"}
    assert pairs == {("cmp/none", "cmp/abs_theta", "cmp"),  # once, in its label family
                     ("cmp/none", "mine", "same seeds: cmp/none, cmp/abs_theta, mine"),
                     ("cmp/abs_theta", "mine", "same seeds: cmp/none, cmp/abs_theta, mine")}


def test_groups_without_shared_seeds_or_family_say_why(tmp_path) -> None:
    from analysis_fixtures import add_run, add_training, create_store

    path = tmp_path / "t.db"
    conn = create_store(path)
    for label, first in (("none", 0), ("mine", 100)):
        run = add_run(conn, kind="train", group=label)
        for seed in range(first, first + 6):
            add_training(conn, run, seed=seed, total_steps=20_000,
                         steps_to_threshold=4000 + seed)
    conn.commit()
    conn.close()
    report = _report(path)
    assert report["training"]["comparisons"] == []
    notes = [w for w in report["warnings"] if "compared with no other group" in w]
    assert len(notes) == 1 and "'none', 'mine'" in notes[0] and "same seeds" in notes[0]


def test_evolve_and_random_search_groups_are_compared(tmp_path) -> None:
    from analysis_fixtures import evolution_store

    path = evolution_store(tmp_path / "e.db", groups={"default": 5, "random": 5},
                           offsets={"default": 30.0})
    rows = _report(path)["evolution"]["comparisons"]
    assert [(r["a"], r["b"], r["paired"]) for r in rows] == [("default", "random", True)]
