"""Every number the README's Results section quotes is one that ``artifacts/results_table.py``
prints from the committed summaries, so the README cannot drift from the exported results.

Checked: the prose and every table cell of the Results section (up to the next ``## ``
heading), except the first column of its tables, which quotes the thesis's claims, and code
spans (commands such as ``--scale 0.02``, file names, expressions as the user types them; the
expressions a result names are checked where they appear outside backticks). Numbers are
compared as values (``47,500`` = ``47500``, ``0.50`` = ``0.5``, ``265k`` = ``265000``).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Results"
#: A number not glued to a word, a dot or a dash before it (so ``A12``, ``trailing-100``,
#: ``42-61``'s second half and ``v0`` are not numbers), with optional thousands commas,
#: decimals, exponent and a k/M suffix.
NUMBER = re.compile(r"(?<![\w.\-/])-?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?(?:[kM](?![a-zA-Z]))?")
#: What the section may say that is not a result: the CI level and the metric names' sizes.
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


def _quoted_text(section: str) -> str:
    """The section without its heading line, its code spans and each table's first column."""
    section = re.sub(r"`[^`]*`", " ", section)
    kept = []
    for line in section.splitlines()[1:]:
        if line.startswith("|"):
            cells = line.strip().strip("|").split("|")
            kept.append(" | ".join(cells[1:]))
        else:
            kept.append(line)
    return "\n".join(kept)


def test_numbers_helper_reads_values() -> None:
    assert numbers("47,500 steps, p = 0.50, 265k, 1.4e-05, A12 0.90, trailing-100") == {
        47500.0, 0.5, 265000.0, 1.4e-05, 0.9}


def test_every_results_number_is_printed_by_results_table() -> None:
    readme = (ROOT / "README.md").read_text()
    quoted = numbers(_quoted_text(_section(readme))) - NOT_RESULTS
    printed = subprocess.run([sys.executable, str(ROOT / "artifacts" / "results_table.py")],
                             capture_output=True, text=True, check=True, cwd=ROOT).stdout
    missing = sorted(quoted - numbers(printed))
    assert not missing, f"README Results numbers not printed by results_table.py: {missing}"


def test_results_section_is_from_todays_trainers() -> None:
    section = _section((ROOT / "README.md").read_text())
    assert "fp32 torch implementation" not in section
    assert "predate" not in section.lower()
