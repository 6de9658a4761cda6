"""The documentation: the MkDocs site builds with no warning, the generated reference pages are
what the code says today, and the README stays a short front door whose links all lead
somewhere.

Regenerate the reference pages with ``python docs/gen_reference.py``.
"""

from __future__ import annotations

import difflib
import importlib.util
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
#: The README is the front door; the rest lives in docs/.
README_MAX_LINES = 200


def _generator():
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_mkdocs_builds_strict_without_warnings(tmp_path: Path) -> None:
    pytest.importorskip("mkdocs", reason="mkdocs is in the test extra: pip install -e '.[test]'")
    site = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    assert "WARNING" not in log, log[-4000:]
    for page in ("index.html", "results/index.html", "reference/commands/index.html",
                 "reference/config/index.html", "design/index.html", "log/index.html"):
        assert (site / page).is_file(), page


def test_reference_pages_are_what_the_code_generates() -> None:
    gen = _generator()
    for path, render in gen.PAGES.items():
        want = render()
        have = path.read_text(encoding="utf-8") if path.is_file() else ""
        if have != want:
            diff = "".join(list(difflib.unified_diff(
                have.splitlines(True), want.splitlines(True), str(path.relative_to(ROOT)),
                "generated"))[:40])
            pytest.fail(f"{path.relative_to(ROOT)} is stale: run {gen.REGENERATE}\n{diff}")


def test_reference_covers_every_command_and_config_key() -> None:
    """The generator leaves nothing out: every visible command has a section with its usage
    line, every config key a row."""
    import click

    from symreward.cli import main
    from symreward.config import flatten, load_config, to_dict

    commands = (DOCS / "reference" / "commands.md").read_text(encoding="utf-8")

    def paths(cmd: click.Command, prefix: str) -> list[str]:
        out = [prefix]
        if isinstance(cmd, click.Group):
            for name, sub in cmd.commands.items():
                if not sub.hidden:
                    out += paths(sub, f"{prefix} {name}")
        return out

    for path in paths(main, "symreward"):
        assert f"# `{path}`\n" in commands, f"no section for {path}"
        assert f"Usage: {path} " in commands, f"no usage line for {path}"
    config = (DOCS / "reference" / "config.md").read_text(encoding="utf-8")
    keys = [k for k in flatten(to_dict(load_config())) if not k.startswith("env_spec.")]
    assert len(keys) > 80
    for key in keys:
        assert f"| `{key}` |" in config, f"config key {key} has no row"


def test_markdown_from_docstrings() -> None:
    gen = _generator()
    text = gen._markdown("A ``key`` and :func:`f`; a\n> 0 weight.\n\nIn TOML::\n\n    runs = 3\n")
    assert text == "A `key` and `f`; a > 0 weight.\n\nIn TOML:\n\n```toml\nruns = 3\n```"


def test_readme_is_short() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README has {len(lines)} lines"


def _slug(heading: str) -> str:
    """Python-Markdown's toc slug of a heading."""
    text = re.sub(r"[^\w\s-]", "", heading.replace("`", "")).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def test_readme_links_lead_somewhere() -> None:
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    local = [link for link in links if "://" not in link]
    assert len(local) >= 10
    for link in local:
        path, _, anchor = link.partition("#")
        target = ROOT / path
        assert target.is_file(), f"README links to {path}, which does not exist"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", target.read_text(encoding="utf-8"), re.M)
            assert anchor in {_slug(h) for h in headings}, f"{path} has no heading #{anchor}"


def test_every_docs_page_is_in_the_nav() -> None:
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    for page in pages:
        assert f": {page}\n" in nav, f"{page} is not in mkdocs.yml's nav"


def _setup_commands() -> list[str]:
    block = re.search(r"## Set-up: two commands.*?```bash\n(.*?)```",
                      README.read_text(encoding="utf-8"), re.S)
    assert block is not None
    return [ln for ln in block.group(1).splitlines() if ln.startswith("python3 -m venv")]


def test_the_two_setup_commands_use_their_own_venvs() -> None:
    main_job, tests = _setup_commands()
    assert main_job.startswith("python3 -m venv .venv && . .venv/bin/activate && ")
    assert tests.startswith("python3 -m venv .venv-test && . .venv-test/bin/activate && ")
    assert ".venv/" not in tests and " .venv " not in tests
    ignored = (ROOT / ".gitignore").read_text(encoding="utf-8").splitlines()
    assert ".venv/" in ignored and ".venv-test/" in ignored
    assert (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1] == tests


def test_mkdocs_is_in_the_test_extra() -> None:
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]["test"]
    assert any(re.match(r"mkdocs\b", req) for req in extra), extra


def test_the_design_rooms_exist() -> None:
    """Every file or folder the design's picture names exists, so the picture cannot outlive
    a move."""
    text = (DOCS / "design.md").read_text(encoding="utf-8")
    picture = text.split("```text", 1)[1].split("```", 1)[0]
    named = set(re.findall(r"(?:symreward|analysis)/[\w/.]*", picture))
    named |= {f"symreward/{name}" for name in re.findall(r"\b(\w+\.py)\b", picture)}
    assert len(named) >= 14
    for path in named:
        assert (ROOT / path.rstrip("/")).exists(), f"docs/design.md names {path}, which is gone"


def test_the_reference_does_not_depend_on_which_command_ran_first() -> None:
    """click caches a command's help option on first use: a command invoked on its own first
    (as tests do) must still be documented with the group's -h, --help."""
    from click.testing import CliRunner

    from symreward.analysis.commands import analyze

    CliRunner().invoke(analyze, ["--help"])
    gen = _generator()
    commands = [render for path, render in gen.PAGES.items() if path.name == "commands.md"]
    assert commands and "  --help                          Show" not in commands[0]()
