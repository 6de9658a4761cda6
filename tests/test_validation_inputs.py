"""Issue 11, item 6 and the Ray notes: devices, seeds and cluster addresses that cannot work are
refused with one ``Error:`` line (exit 2) before anything is written or trained."""

from __future__ import annotations

import importlib.util
import os
import socket
import subprocess
import sys

import pytest
from click.testing import CliRunner

import symreward.commands.evolve as evolve_cmd
from cli import main
from symreward.backends import BackendError
from symreward.search import SyntheticEvaluator

SMALL = ["--set", "search.population=4", "--set", "search.generations=1",
         "--set", "training.phases=2"]


@pytest.fixture()
def built(monkeypatch):
    seen = []

    def make(cfg):
        seen.append(cfg)
        return SyntheticEvaluator(phase_steps=cfg.training.phase_steps, n_phases=cfg.training.phases)

    monkeypatch.setattr(evolve_cmd, "_make_evaluator", make)
    return seen


def _error_line(res) -> str:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output, res.output
    errors = [line for line in res.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1, res.stderr
    return errors[0]


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


@pytest.mark.parametrize(("device", "needle"), [
    ("tpu", "unknown device 'tpu'; use cpu, cuda or cuda:N"),
    ("meta", "unknown device 'meta'"),
    pytest.param("cuda", "CUDA is not available",
                 marks=pytest.mark.skipif(_cuda(), reason="this machine has CUDA")),
    ("cuda:4096", "cuda:4096"),
])
def test_evolve_refuses_a_device_it_cannot_train_on(tmp_path, built, device, needle) -> None:
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL,
                                    "--set", f"training.device={device}"])
    line = _error_line(res)
    assert "config key 'training.device'" in line and needle in line, line
    assert not built and not db.exists()


@pytest.mark.parametrize("device", ["meta", "mps", "tpu"])
def test_train_refuses_a_device_it_cannot_train_on(device) -> None:
    res = CliRunner().invoke(main, ["train", "--steps", "512", "--seeds", "0",
                                    "--device", device])
    line = _error_line(res)
    assert "--device" in line and "use cpu, cuda or cuda:N" in line, line


@pytest.mark.parametrize(("overrides", "needle"), [
    (["seed_base=4294967296"], "must be <= 4294967295"),
    (["seed_base=9223372036854775800"], "must be <= 4294967295"),
    (["seed_base=4294967295", "runs=2"], "seed_base + runs - 1 must be <= 4294967295"),
])
def test_evolve_refuses_seeds_outside_the_run_seed_range(tmp_path, built, overrides,
                                                         needle) -> None:
    db = tmp_path / "s.db"
    sets = [a for o in overrides for a in ("--set", o)]
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL, *sets])
    line = _error_line(res)
    assert "config key 'seed_base'" in line and needle in line, line
    assert not built and not db.exists()


def test_the_run_seed_range_ends_at_2_to_the_32_minus_1(tmp_path, built) -> None:
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["evolve", "--db", str(db), *SMALL,
                                    "--set", "seed_base=4294967294", "--runs", "2", "--json"])
    assert res.exit_code == 0, res.output
    assert '"seed": 4294967295' in res.stdout
    res = CliRunner().invoke(main, ["evolve", "--db", str(tmp_path / "t.db"), *SMALL,
                                    "--set", "seed_base=4294967295", "--runs", "2"])
    assert "seed_base + runs - 1 must be <= 4294967295" in _error_line(res)


@pytest.mark.parametrize(("seeds", "needle"), [
    ("99999999999999999999", "is not N or N-M"),
    ("9223372036854775808", "at most 9223372036854775807"),
    ("0-9223372036854775808", "at most 9223372036854775807"),
    ("\uff11\uff12", "is not N or N-M"),  # fullwidth digits, which int() would take
])
def test_train_refuses_seeds_outside_the_range(tmp_path, seeds, needle) -> None:
    db = tmp_path / "s.db"
    res = CliRunner().invoke(main, ["train", "--steps", "512", "--seeds", seeds,
                                    "--db", str(db)])
    line = _error_line(res)
    assert "--seeds" in line and needle in line, line
    assert not db.exists()


def _closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def no_ray_yet():
    ray = pytest.importorskip("ray", reason="the Ray backend needs ray")
    if ray.is_initialized():
        pytest.skip("Ray is already initialised in this process")
    yield ray
    if ray.is_initialized():
        ray.shutdown()


@pytest.mark.parametrize("via", ["--ray-address", "RAY_ADDRESS"])
def test_unreachable_ray_address_says_no_ray_cluster(tmp_path, via) -> None:
    """In a subprocess with a time limit: Ray itself either blames token authentication or
    keeps retrying the address for minutes."""
    pytest.importorskip("ray", reason="the Ray backend needs ray")
    address = f"127.0.0.1:{_closed_port()}"
    db = tmp_path / "s.db"
    args = ["--db", str(db), *SMALL, "--backend", "ray"]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    if via == "RAY_ADDRESS":
        env["RAY_ADDRESS"] = address
    else:
        args += ["--ray-address", address]
    proc = subprocess.run([sys.executable, "-c", "from cli import main; main()", "evolve", *args],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and f"no Ray cluster at {address!r}" in errors[0], proc.stderr
    assert "Token authentication" not in proc.stderr and not db.exists()


def test_ray_client_address_names_what_it_needs(no_ray_yet) -> None:
    from symreward.backends.payload import synthetic_spec
    from symreward.backends.ray_cluster import RayEvaluator

    address = f"ray://127.0.0.1:{_closed_port()}"
    ev = RayEvaluator(spec=synthetic_spec(phase_steps=8, n_phases=2), address=address)
    needle = (r"pip install 'symreward\[ray\]'" if importlib.util.find_spec("grpc") is None
              else "no Ray cluster at")
    with pytest.raises(BackendError, match=needle):
        ev.start()
