"""Every result number the docs quote is one that ``artifacts/results_table.py`` prints from the
committed summaries, so neither the README nor the results page can drift from the exported
results.

Checked, wherever the results now live:

* ``docs/results.md``: the whole page (its prose, every table cell, experiment D);
* ``README.md``: the headline table's section (``## Results`` up to the next ``## `` heading).

Left out: heading lines, the first column of every table (it quotes the thesis's claims), code
spans (commands such as ``--scale 0.02``, file names, expressions as the user types them; the
expressions a result names are checked where they appear outside backticks) and the link
targets of Markdown links. Numbers are compared as values (``47,500`` = ``47500``, ``0.50`` =
``0.5``, ``265k`` = ``265000``).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results.md"
SECTION = "## Results"
#: A number not glued to a word, a dot or a dash before it (so ``A12``, ``trailing-100``,
#: ``42-61``'s second half and ``v0`` are not numbers), with optional thousands commas,
#: decimals, exponent and a k/M suffix.
NUMBER = re.compile(r"(?<![\w.\-/])-?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?(?:[kM](?![a-zA-Z]))?")
#: What the pages may say that is not a result: the CI level and the metric names' sizes.
NOT_RESULTS = {95.0}


def _section(text: str) -> str:
    start = text.index(SECTION)
    end = text.find("\n## ", start + len(SECTION))
    return text[start:] if end < 0 else text[start:end]


def numbers(text: str) -> set[float]:
    """The numeric values in ``text`` (see :data:`NUMBER`)."""
    out = set()
    for token in NUMBER.findall(text):
        scale = {"k": 1e3, "M": 1e6}.get(token[-1], 1.0)
        body = token.rstrip("kM").replace(",", "")
        out.add(round(float(body) * scale, 9))
    return out


def _quoted_text(page: str) -> str:
    """``page`` without its headings, code spans, link targets and each table's first column."""
    page = re.sub(r"`[^`]*`", " ", page)
    page = re.sub(r"\]\([^)]*\)", "] ", page)
    kept = []
    for line in page.splitlines():
        if line.startswith("#"):
            continue
        if line.startswith("|"):
            cells = line.strip().strip("|").split("|")
            kept.append(" | ".join(cells[1:]))
        else:
            kept.append(line)
    return "\n".join(kept)


@pytest.fixture(scope="module")
def printed() -> set[float]:
    out = subprocess.run([sys.executable, str(ROOT / "artifacts" / "results_table.py")],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return numbers(out)


def _pages() -> dict[str, str]:
    return {"docs/results.md": RESULTS.read_text(encoding="utf-8"),
            "README.md Results": _section(README.read_text(encoding="utf-8"))}


def test_numbers_helper_reads_values() -> None:
    assert numbers("47,500 steps, p = 0.50, 265k, 1.4e-05, A12 0.90, trailing-100") == {
        47500.0, 0.5, 265000.0, 1.4e-05, 0.9}


def test_quoted_text_leaves_out_only_what_is_not_a_result() -> None:
    page = ("# Heading 2026\n| claim 20x | ours 0.918x | verdict |\n"
            "see `--scale 0.02` and [the log](log.md#run-7), 1.09x\n")
    assert numbers(_quoted_text(page)) == {0.918, 1.09}


@pytest.mark.parametrize("name", list(_pages()))
def test_every_results_number_is_printed_by_results_table(name: str,
                                                          printed: set[float]) -> None:
    quoted = numbers(_quoted_text(_pages()[name])) - NOT_RESULTS
    assert len(quoted) >= (200 if name.startswith("docs") else 40), f"{name} lost its numbers"
    missing = sorted(quoted - printed)
    assert not missing, f"{name} quotes numbers results_table.py does not print: {missing}"


def test_the_check_fails_on_a_number_nobody_printed(printed: set[float]) -> None:
    """The check can fail: a figure results_table.py never prints is caught in either place."""
    for text in _pages().values():
        planted = text.replace("0.918x", "0.917x", 1) if "0.918x" in text else text + "\n 0.917x"
        assert 0.917 in numbers(_quoted_text(planted)) - printed


def test_results_are_from_todays_trainers() -> None:
    for name, text in _pages().items():
        assert "fp32 torch implementation" not in text, name
        assert "predate" not in text.lower(), name


def test_the_readme_headline_table_is_the_results_verdicts() -> None:
    """The README's headline table has the claim, our figure and a verdict per row, and each
    of its verdicts is one the results page gives."""
    rows = [ln for ln in _section(README.read_text(encoding="utf-8")).splitlines()
            if ln.startswith("|")]
    assert rows[0].strip("|").split("|")[0].strip() == "thesis claim"
    body = rows[2:]
    assert len(body) >= 8
    results = RESULTS.read_text(encoding="utf-8")
    for row in body:
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        assert len(cells) == 3, row
        for verdict in re.findall(r"\*\*([^*]+)\*\*", cells[2]):
            assert f"**{verdict}**" in results, f"verdict {verdict!r} is not the results page's"


def test_readme_quotes_the_zoo_table_as_exported() -> None:
    """The README's RL Zoo reproduction is artifacts/zoo/table.md, as artifacts/zoo_table.py
    wrote it from the stored runs (artifacts/reproduce.sh zoo)."""
    table = (ROOT / "artifacts" / "zoo" / "table.md").read_text()
    summary = json.loads((ROOT / "artifacts" / "zoo" / "summary.json").read_text())
    assert table in README.read_text()
    assert len(summary["rows"]) == 4 and table.count("\n") == 2 + len(summary["rows"])
    # ours beside Stable-Baselines3's own DQN at the same settings (artifacts/zoo_sb3.py)
    sb3 = (ROOT / "artifacts" / "zoo" / "sb3.md").read_text()
    assert sb3 in README.read_text()
    # per SB3 cell three rows: ours, ours with SB3's loss and clipping, SB3's
    assert summary["sb3_rows"] and len(summary["sb3_like_rows"]) == len(summary["sb3_rows"])
    assert sb3.count("\n") == 2 + 3 * len(summary["sb3_rows"])
