"""``symreward bench``: the whole-machine figure beside the one-core one, and the bf16 ceiling."""

from __future__ import annotations

import json
from typing import Any

import pytest
from click.testing import CliRunner

from cli import main
from symreward.bench.parallel import split_agents
from symreward.bench.report import text_report

TINY = ("--steps", "1024", "--repeats", "1", "--algo", "ppo", "--eval-agents", "0")


def _run(*args: str) -> Any:
    return CliRunner().invoke(main, ["bench", *args])


@pytest.fixture(scope="module")
def spread() -> dict[str, Any]:
    """``bench --json`` at K = 1 and 3 with the agents spread over 2 processes."""
    res = _run("--json", "--agents", "1,3", "--cpus", "2", *TINY)
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.mark.parametrize(("agents", "processes", "shares"), [
    (5, 2, [3, 2]), (256, 2, [128, 128]), (1, 4, [1]), (3, 8, [1, 1, 1]), (7, 3, [3, 2, 2]),
])
def test_agents_are_split_evenly(agents, processes, shares):
    assert split_agents(agents, processes) == shares
    assert sum(shares) == agents


def test_split_refuses_nothing_to_split():
    with pytest.raises(ValueError):
        split_agents(0, 2)


def test_json_carries_the_whole_machine_figure_as_numbers(spread):
    one, three = spread["ppo"]
    assert one["whole_machine"] is None  # one agent: nothing to spread
    w = three["whole_machine"]
    assert w["processes"] == 2 and w["agents_per_process"] == [2, 1]
    for key in ("env_steps_per_s", "min", "max", "speedup"):
        assert isinstance(w[key], float) and w[key] > 0
    assert w["speedup"] == pytest.approx(w["env_steps_per_s"] / three["env_steps_per_s"])
    machine = spread["whole_machine"]
    assert machine["cpus"] == machine["processes"] == 2
    assert isinstance(machine["usable_cpus"], int)
    assert all(isinstance(machine[k], float) for k in ("load_average_start", "load_average_end"))


def test_json_carries_the_bf16_ceiling_only_where_bf16_was_timed(spread):
    from symreward.bench.training import bf16_gemm_hardware

    c = spread["ceiling"]
    assert spread["bf16"]["measured"] == bf16_gemm_hardware("cpu")[0]
    p = c["ppo"]
    if spread["bf16"]["measured"]:
        assert isinstance(c["bf16_gemm_flops_per_s"], float) and c["bf16_gemm_flops_per_s"] > 0
        assert c["bf16_gemm"].startswith("bf16 1024x1024 torch.mm")
        assert len(c["bf16_gemm_timings_flops_per_s"]) == len(c["gemm_timings_flops_per_s"])
        assert c["bf16_gemm_flops_per_s"] == max(c["bf16_gemm_timings_flops_per_s"])
        assert p["env_steps_per_s_bf16"] == pytest.approx(c["bf16_gemm_flops_per_s"]
                                                          / p["flops_per_env_step"])
        for row in spread["ppo"]:
            assert row["fraction_of_bf16_ceiling"] == pytest.approx(
                row["env_steps_per_s"] / p["env_steps_per_s_bf16"])
    else:
        assert c["bf16_gemm_flops_per_s"] is None and p["env_steps_per_s_bf16"] is None
        assert c["bf16_gemm_timings_flops_per_s"] == []
        assert c["bf16_gemm"].startswith("not measured: the CPU has no bf16 matrix instructions")
        assert all("fraction_of_bf16_ceiling" not in row for row in spread["ppo"])


def test_text_labels_both_figures_and_the_ceilings(spread):
    lines = text_report(spread, ["ppo"])
    text = "\n".join(lines)
    assert "one core (this process, 1 torch thread):" in lines
    assert any(line.startswith("whole machine (2 processes on ") for line in lines)
    (row,) = [line for line in lines if "x one core" in line]
    assert "K=   3" in row and "2 processes: 2+1 agents" in row
    assert "one agent: nothing to spread" in text
    assert "fp32 GEMM" in text and "bf16 matmul" in text
    assert ("of bf16 ceiling" in text) == spread["bf16"]["measured"]
    if spread["implementation"]["precision"] == "bf16":
        assert "compares it with the fp32 GEMM rate" in text
        assert "the bf16 matmul rate at the same shapes is the real limit" in text
    assert "load average (1 min):" in text
    assert "interrupted" not in text


def test_the_fp32_note_where_the_training_ran_fp32(spread):
    fp32 = {**spread, "implementation": {"kernels": "torch", "precision": "fp32"}}
    text = "\n".join(text_report(fp32, ["ppo"]))
    assert "the training ran fp32 matmuls, so the fp32 GEMM rate is its limit" in text


def test_one_cpu_says_the_whole_machine_was_not_measured():
    res = _run("--agents", "2", "--cpus", "1", *TINY)
    assert res.exit_code == 0, res.output
    assert "whole machine: not measured" in res.stdout
    assert "one core (this process, 1 torch thread):" in res.stdout
    assert "bf16 matmul" in res.stdout and "x one core" not in res.stdout
    assert "interrupted" not in res.stdout


@pytest.fixture(scope="module")
def acrobot() -> dict[str, Any]:
    """``bench --json --env Acrobot-v1`` at K = 2, one core, both algorithms."""
    res = _run("--json", "--env", "acrobot", "--agents", "2", "--cpus", "1", "--steps", "1024",
               "--repeats", "2", "--algo", "ppo", "--algo", "dqn", "--eval-agents", "5")
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_env_rows_carry_cartpole_measured_in_the_same_run(acrobot):
    from symreward.native import kernels
    from symreward.bench.training import flops_per_step

    assert acrobot["env"] == "Acrobot-v1"
    for algo in ("ppo", "dqn"):
        (row,) = acrobot[algo]
        cp = row["cartpole"]
        assert cp["repeats"] == row["repeats"] == 2
        assert isinstance(cp["env_steps_per_s"], float) and cp["env_steps_per_s"] > 0
        assert row["ratio_to_cartpole"] == pytest.approx(row["env_steps_per_s"]
                                                         / cp["env_steps_per_s"])
        # the ceiling counts Acrobot's 6 inputs and 3 actions
        c = acrobot["ceiling"][algo]
        assert c["flops_per_env_step"] == flops_per_step(algo, "Acrobot-v1")["total"]
        assert c["flops_per_env_step"] > flops_per_step(algo)["total"]
    assert "eval_overhead" not in acrobot  # its worst case is a CartPole balancing policy
    if kernels() is not None:
        assert acrobot["implementation"]["kernels"] == "fused C"


def test_env_text_gives_the_ratio_to_cartpole(acrobot):
    lines = text_report(acrobot, ["ppo", "dqn"])
    assert lines[0].endswith("; environment Acrobot-v1")
    ratios = [line for line in lines if "of CartPole's" in line]
    assert len(ratios) == 2 and all("Acrobot-v1: " in line for line in ratios)
    row = acrobot["ppo"][0]
    assert f"{row['ratio_to_cartpole']:.0%} of CartPole's" in ratios[0]
    assert any(line.startswith("evaluation overhead: not measured") for line in lines)


def test_cartpole_rows_carry_no_ratio(spread):
    assert spread["env"] == "CartPole"
    assert all("cartpole" not in row and "ratio_to_cartpole" not in row for row in spread["ppo"])
    assert not any("of CartPole's" in line for line in text_report(spread, ["ppo"]))


def test_an_unknown_env_is_one_line_exit_2():
    res = _run("--env", "NoSuchEnv-v9", *TINY)
    assert res.exit_code == 2 and "--env" in res.output and "Traceback" not in res.output
