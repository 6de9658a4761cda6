"""Issues 25 and 26: every exported table is declared once (analysis.tables), the terminal and
the LaTeX render from that declaration, and the unshaped baseline, the no-shaping tree's rank
and the size / fitness Pareto fronts have LaTeX exports too (``baseline.tex``,
``no_shaping_rank.tex``, ``pareto_front.tex``), checked here against rows computed by hand."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

import pytest

import analysis_fixtures as F
from symreward.analysis.exports import CAPTIONS, publication_tables, write_latex
from symreward.analysis.load import open_store
from symreward.analysis.report import build_report, tables
from symreward.analysis.tables import LATEX_ORDER, TABLES


#: Where a multi-line header breaks (analysis.latex._header).
BREAK = r"\\\relax "


def _header_cells(tex: str) -> list[str]:
    """The header row's cells, each multi-line header as its lines joined by a space (a line
    ending in a hyphen: joined as one word)."""
    (row,) = re.findall(r"\\toprule\n(.*?)\n\\midrule", tex, flags=re.S)[:1]
    row = re.sub(r"\\begin\{tabular\}\[b\]\{@\{\}c@\{\}\}(.*?)\\end\{tabular\}",
                 lambda m: m.group(1).replace("-" + BREAK, "").replace(BREAK, " "), row)
    return [c.strip() for c in row.rstrip("\\ ").split(" & ")]


def _body_rows(tex: str) -> list[list[str]]:
    body = tex.split(r"\midrule")[-1].split(r"\bottomrule")[0]
    if r"\endlastfoot" in tex:
        body = tex.split(r"\endlastfoot")[1].split(r"\end{longtable}")[0]
    return [[c.strip() for c in line.rstrip("\\ ").split(" & ")]
            for line in body.strip().splitlines()
            if "&" in line and not line.startswith(("\\multicolumn", "\\addlinespace"))]


def _caption(tex: str) -> str:
    return re.search(r"\\caption\{(.*?)\}", tex).group(1)


# --------------------------------------------------------------------- one declaration
def test_every_table_renders_for_the_terminal_and_for_latex() -> None:
    assert sorted(LATEX_ORDER) == sorted(TABLES)
    assert set(CAPTIONS) == set(TABLES)
    for name, spec in TABLES.items():
        assert spec.name == name
        assert any(c.terminal for c in spec.columns), name
        assert any(c.latex for c in spec.columns), name
        terminal = [c.key for c in spec.columns if c.terminal]
        assert len(terminal) == len(set(terminal)), name  # one frame column per key


def test_the_new_tables_are_written_beside_the_others(tmp_path: Path) -> None:
    report = build_report(open_store(_paired_store(tmp_path / "p.db")), simplify=False,
                          semantic=False)
    names = [p.name for p in write_latex(report, tmp_path / "tex")]
    assert {"baseline.tex", "pareto_front.tex", "no_shaping_rank.tex", "runs.tex",
            "best_expressions.tex"} <= set(names)
    assert names.index("best_expressions.tex") < names.index("baseline.tex") < names.index(
        "pareto_front.tex") < names.index("no_shaping_rank.tex") < names.index(
        "clusters_behaviour.tex")
    # the terminal shows the same tables, from the same declarations
    assert {"baseline", "pareto_front", "no_shaping_rank"} <= set(tables(report))


# ------------------------------------------------------------------------- the baseline
def _paired_store(path: Path) -> Path:
    """Two paired searches (fitness.relative): run 1's best tree scores absolute 120, relative
    20 (SE 5) on 3 seeds, run 2's absolute 90, relative -10 (SE 4); run 1 also evaluates the
    constant 0 and smaller trees (its Pareto front and the no-shaping tree's rank)."""
    conn = F.create_store(path)
    r1 = F.add_run(conn, group="P/a")
    r2 = F.add_run(conn, group="P/b", seed=1)

    def paired(absolute: float, relative: float, se: float) -> dict:
        return {"performance": absolute, "absolute": absolute, "relative": relative,
                "relative_se": se, "seeds": 3.0}

    for idx, (expr, fitness, comps) in enumerate([
            ("x", 10.0, paired(110.0, 10.0, 2.0)),
            ("neg(x)", 8.0, paired(108.0, 8.0, 2.0)),
            ("add(x, theta)", 12.0, paired(112.0, 12.0, 2.0)),
            ("mul(theta, theta)", 11.0, paired(111.0, 11.0, 2.0)),
            ("0", 9.0, paired(109.0, 9.0, 2.0)),
            ("sub(1, abs(theta))", 20.0, paired(120.0, 20.0, 5.0))]):
        F.add_evaluation(conn, r1, generation=0 if idx < 4 else 1, idx=idx, expr=expr,
                         fitness=fitness, components=comps)
    F.add_evaluation(conn, r2, generation=0, idx=0, expr="mul(theta, theta)", fitness=-10.0,
                     components=paired(90.0, -10.0, 4.0))
    conn.commit()
    conn.close()
    return path


@pytest.fixture(scope="module")
def paired_tex(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    db = _paired_store(tmp_path_factory.mktemp("paired") / "p.db")
    return publication_tables(build_report(open_store(db), simplify=False, semantic=False))


def test_baseline_table_by_hand(paired_tex: dict[str, str]) -> None:
    tex = paired_tex["baseline"]
    assert _header_cells(tex) == ["run", "group", "best fitness", "no shaping (same seeds)",
                                  "gain", "gain SE", "best vs no shaping", "best tree"]
    # run 1: baseline = absolute - relative = 120 - 20 = 100, gain 20 > 2 SE (10): beats it
    # run 2: 90 - (-10) = 100, gain -10: does not; both on 3 seeds (shared: in the caption)
    assert _body_rows(tex) == [
        ["1", "P/a", "20.0", "100", "20.0", "5.00", "beats it", r"$1 - |\theta|$"],
        ["2", "P/b", "$-$10.0", "100", "$-$10.0", "4.00", "does not beat it",
         r"$\theta \cdot \theta$"]]
    assert _caption(tex).endswith("All rows: seeds 3.")
    assert r"\label{tab:baseline}" in tex


def test_no_shaping_rank_table_by_hand(paired_tex: dict[str, str]) -> None:
    tex = paired_tex["no_shaping_rank"]
    assert _header_cells(tex) == ["rank", "distinct trees", "fitness", "tree", "group", "run",
                                  "gen.", "evaluations"]
    # the tree 0 (fitness 9) among the 6 distinct trees (run 2's is one of run 1's): 20, 12,
    # 11 and 10 score higher -> rank 5, in generation 1 of run 1, evaluated once
    assert _body_rows(tex) == [["5", "6", "9.00", "$0$", "P/a", "1", "1", "1"]]


def test_pareto_front_table_by_hand(paired_tex: dict[str, str]) -> None:
    tex = paired_tex["pareto_front"]
    assert _header_cells(tex) == ["run", "group", "size", "fitness", "expression", "gen."]
    # run 1: x (size 1, 10); neg(x) (2, 8) and the 0 tree (1, 9) buy nothing; x + theta
    # (3, 12) beats mul(theta, theta) (3, 11); 1 - |theta| (4, 20). Run 2: its one tree.
    assert _body_rows(tex) == [
        ["1", "P/a", "1", "10.0", "$x$", "0"],
        ["1", "P/a", "3", "12.0", r"$x + \theta$", "0"],
        ["1", "P/a", "4", "20.0", r"$1 - |\theta|$", "1"],
        ["2", "P/b", "3", "$-$10.0", r"$\theta \cdot \theta$", "0"]]


def test_one_group_moves_into_the_pareto_caption(tmp_path: Path) -> None:
    db = F.evolution_store(tmp_path / "one.db", generations=2, pop=4)
    tex = publication_tables(build_report(open_store(db), simplify=False,
                                          semantic=False))["pareto_front"]
    assert "group" not in _header_cells(tex)
    assert _caption(tex).endswith("All rows: group default.")


def test_the_terminal_keeps_its_baseline_columns(tmp_path: Path) -> None:
    report = build_report(open_store(_paired_store(tmp_path / "p.db")), simplify=False,
                          semantic=False)
    shown = tables(report)
    assert list(shown["baseline"].columns) == [
        "run", "group", "best fitness", "no shaping (same seeds)", "gain", "gain SE", "seeds",
        "best vs no shaping", "expr"]
    assert list(shown["no_shaping_rank"].columns) == [
        "rank", "distinct trees", "fitness", "expr", "group", "run", "generation", "evaluations"]
    assert list(shown["pareto_front"].columns) == [
        "run", "group", "size", "fitness", "expression", "generation"]
    assert list(shown["pareto_front"]["expression"])[:2] == ["x", "x + theta"]


def test_the_baseline_math_reads_each_tree_with_its_runs_environment(tmp_path: Path) -> None:
    db = tmp_path / "mc.db"
    conn = F.create_store(db)
    run = F.add_run(conn, group="M/a", env="MountainCar-v0")
    conn.execute("UPDATE runs SET config_json = ? WHERE run_id = ?",
                 ('{"seed": 0, "env_spec": {"id": "MountainCar-v0"}}', run))
    F.add_evaluation(conn, run, generation=0, idx=0, expr="neg(velocity)", fitness=3.0,
                     components={"performance": 5.0, "absolute": 5.0, "relative": 3.0,
                                 "relative_se": 1.0, "seeds": 2.0})
    conn.commit()
    conn.close()
    tex = publication_tables(build_report(open_store(db), simplify=False, semantic=False))
    (row,) = _body_rows(tex["baseline"])
    assert row[-1] == r"$-\mathrm{velocity}$"  # not "--": read with MountainCar's variables
