"""``symreward expr show`` through click's CliRunner."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner

from cli import main
from symreward.expr import MANUAL_SHAPING


def run(*args: str):
    return CliRunner().invoke(main, ["expr", "show", *args])


def test_show_text_output():
    result = run(MANUAL_SHAPING)
    assert result.exit_code == 0, result.output
    out = result.stdout
    for label in ("size:       13", "depth:      5", f"prefix:     {MANUAL_SHAPING}",
                  "infix:      1 - (abs(theta / 0.2095) + abs(x / 2.4)) / 2", "simplified: 1 - ", "latex:"):
        assert label in out
    assert out.splitlines()[0] == "sub"


def test_show_json_shape():
    result = run("1 - (abs(theta/0.2095) + abs(x/2.4))/2", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert set(data) == {"input", "prefix", "infix", "size", "depth", "simplified", "simplified_prefix",
                         "simplify_status", "latex", "tree"}
    assert data["prefix"] == MANUAL_SHAPING and data["size"] == 13 and data["depth"] == 5
    assert data["simplify_status"] == "ok" and isinstance(data["simplified"], str)
    assert data["tree"]["name"] == "sub" and data["tree"]["children"][0] == {
        "name": "1", "kind": "const", "value": 1, "children": []}


def test_leading_minus_is_an_expression_not_an_option():
    result = run("-x + 1", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["prefix"] == "add(neg(x), 1)"


def test_with_action_flag():
    assert run("add(x, action)").exit_code == 2
    assert run("--with-action", "add(x, action)").exit_code == 0


@pytest.mark.parametrize("text", ["add(x, y)", "add(x", "", "x ^ 2", "9" * 100])
def test_bad_input_exits_2_with_error_on_stderr(text):
    result = run(text)
    assert result.exit_code == 2
    assert "Error:" in result.stderr and "position" in result.stderr
    assert result.stdout == ""
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    "template",
    [
        "__import__('os').system('touch {marker}')",
        "().__class__.__base__.__subclasses__()[0]('touch {marker}')",
        "(lambda: __import__('os').system('touch {marker}'))()",
        "[__import__('os').system('touch {marker}') for _ in (1,)]",
    ],
)
def test_injection_through_cli_runs_nothing(template, tmp_path):
    marker = tmp_path / "pwned"
    result = run(template.format(marker=marker))
    assert result.exit_code == 2
    assert not marker.exists()


def test_huge_power_through_cli_is_time_boxed():
    result = run("9**9**9", "--json", "--timeout", "0.5")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["simplify_status"] == "timeout" and data["simplified"] is None
    assert data["prefix"] == "pow(9, pow(9, 9))"


def test_deep_nesting_through_cli():
    result = run("neg(" * 10_000 + "x" + ")" * 10_000)
    assert result.exit_code == 2 and "deeper than" in result.stderr


def test_importing_the_language_and_cli_does_not_import_torch_or_sympy():
    code = ("import sys, cli, symreward.expr; "
            "print(sorted(m for m in ('torch', 'sympy') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
