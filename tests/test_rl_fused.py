"""The fused C kernels (symreward.native) against the torch implementation they replace.

Tolerances: in fp32 the fused step computes the same sums in another order (and tanh by a
rational approximation), so gradients agree to 1e-5 relative and parameters after five Adam
steps to 1e-6 absolute. In bf16 the hidden matmuls round their operands to 8 mantissa bits, so
gradients agree with fp32 to about 1 % for PPO (measured 0.3 %) and 5 % for DQN (measured 2 %:
its TD error is a small difference of two rounded values).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from symreward.hyperparams import TD_LOSS_BETA
from symreward.rl import AgentSpec, DQNConfig, PPOConfig
from symreward.rl.dqn import build_q_net, dqn_train_grads, train_dqn
from symreward.rl.fused import FusedMLPTrainer, resolve_precision
from symreward.native import Kernels, kernels
from symreward.native.build import _compiler
from symreward.rl.network import StackedAdam, StackedMLP, per_agent_clip_
from symreward.rl.ppo import _kernel_coef, build_ppo_net, ppo_minibatch_grads, train_ppo
from symreward.rl.ppo_impl import value_loss_scale
from symreward.rl.rng import AgentStreams, fisher_yates, hash32

pytestmark = pytest.mark.skipif(_compiler() is None, reason="no C compiler: kernels cannot build")
CPU = torch.device("cpu")


@pytest.fixture(autouse=True)
def one_thread():
    # as the trainers run (symreward.rl.threads.torch_threads): with two threads torch's own
    # reference ops are not bitwise reproducible (seen: 2e-5 relative differences between runs)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def lib() -> Kernels:
    k = kernels()
    assert k is not None, "the kernel library did not build although a compiler is present"
    return k


def _minibatch(K: int, M: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    mb = torch.randn(K, M, 9, generator=g)
    mb[..., 4] = (mb[..., 4] > 0).float()
    mb[..., 5] = -0.69 + 0.05 * torch.randn(K, M, generator=g)  # old logprobs near log(0.5)
    return mb


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


#: The PPO options of the thesis preset (ARENA's value loss, AdamW, ARENA's schedule), with a
#: weight decay large enough that a path without it would miss the tolerances below.
THESIS_PPO = {"value_loss": "arena", "weight_decay": 0.5, "lr_schedule": "arena"}


@pytest.mark.parametrize("variant", [{}, THESIS_PPO], ids=["cleanrl", "thesis"])
@pytest.mark.parametrize("hidden", [(64, 64), (32, 48)])
def test_ppo_fp32_step_matches_torch_reference(lib: Kernels, hidden: tuple[int, int],
                                               variant: dict) -> None:
    cfg = PPOConfig(hidden=hidden, **variant)
    K, M, lr = 3, 128, 2.5e-4
    with torch.inference_mode():
        ref = build_ppo_net(range(K), cfg, device=CPU)
        fused_net = build_ppo_net(range(K), cfg, device=CPU)
        opt = StackedAdam(ref, lr=lr, eps=cfg.adam_eps, weight_decay=cfg.weight_decay)
        fused = FusedMLPTrainer(fused_net, nets_per_agent=2, kernels=lib, precision="fp32",
                                eps=cfg.adam_eps, weight_decay=cfg.weight_decay)
        for step in range(1, 6):
            mb = _minibatch(K, M, seed=step)
            loss, v_loss, ent = ppo_minibatch_grads(ref, mb, cfg)
            raw = ref.grad_flat.clone()  # the kernels keep the unclipped gradient
            per_agent_clip_(ref, K, cfg.max_grad_norm)
            opt.step(step=step)
            stats = fused.ppo_step(mb, a0=0, coef=_kernel_coef(cfg), lr=lr,
                                   max_norm=cfg.max_grad_norm, step=step).clone()
            stats[:, 1] *= value_loss_scale(cfg)
            np.testing.assert_allclose(stats.numpy(), torch.stack((loss, v_loss, ent), 1).numpy(),
                                       rtol=1e-5, atol=1e-6)
            assert _rel(fused_net.grad_flat, raw) < 1e-5
        moved = (ref.flat - build_ppo_net(range(K), cfg, device=CPU).flat).abs().max()
        assert moved > 1e-4  # the steps did change the weights
        torch.testing.assert_close(fused_net.flat, ref.flat, rtol=0, atol=1e-6)


def test_ppo_bf16_step_is_close_to_fp32(lib: Kernels) -> None:
    cfg = PPOConfig()
    K, M = 4, 128
    mb = _minibatch(K, M)
    grads = {}
    with torch.inference_mode():
        for precision in ("fp32", "bf16"):
            net = build_ppo_net(range(K), cfg, device=CPU)
            fused = FusedMLPTrainer(net, nets_per_agent=2, kernels=lib, precision=precision,
                                    eps=cfg.adam_eps)
            fused.ppo_step(mb, a0=0, coef=_kernel_coef(cfg), lr=2.5e-4, max_norm=1e9, step=1)
            grads[precision] = net.grad_flat.clone()
    err = _rel(grads["bf16"], grads["fp32"])
    assert 1e-5 < err < 1e-2  # rounded (not secretly fp32), and close


@pytest.mark.parametrize("max_norm,td_loss", [(None, "mse"), (0.5, "mse"), (None, "smooth_l1")])
def test_dqn_fp32_step_matches_torch_reference(lib: Kernels, max_norm: float | None,
                                               td_loss: str) -> None:
    cfg = DQNConfig(td_loss=td_loss)
    K, M = 3, 128
    g = torch.Generator().manual_seed(1)
    with torch.inference_mode():
        ref = build_q_net(range(K), cfg, device=CPU)
        fused_net = build_q_net(range(K), cfg, device=CPU)
        target = StackedMLP(K, ref.sizes, activation="relu")
        target.flat.copy_(ref.flat + 0.01 * torch.randn(ref.flat.shape, generator=g))
        opt = StackedAdam(ref, lr=1e-3, eps=cfg.adam_eps)
        fused = FusedMLPTrainer(fused_net, nets_per_agent=1, kernels=lib, precision="fp32",
                                eps=cfg.adam_eps)
        fused_target = FusedMLPTrainer(target, nets_per_agent=1, kernels=lib, precision="fp32")
        for step in range(1, 4):
            batch = torch.randn(K, M, 11, generator=g)
            batch[..., 8] = (batch[..., 8] > 0).float()
            batch[..., 10] = (batch[..., 10] > 1).float()
            batch[..., 9] *= 3.0  # rewards: TD errors on both sides of smooth L1's beta
            td, qm = dqn_train_grads(ref, target, batch, cfg.gamma, td_loss=td_loss)
            if max_norm is not None:
                per_agent_clip_(ref, K, max_norm)
            opt.step(step=step)
            stats = fused.dqn_step(batch, target=fused_target, a0=0, gamma=cfg.gamma, lr=1e-3,
                                   max_norm=max_norm, step=step,
                                   beta=TD_LOSS_BETA[td_loss]).clone()
            np.testing.assert_allclose(stats.numpy(), torch.stack((td, qm), 1).numpy(),
                                       rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(fused_net.flat, ref.flat, rtol=0, atol=1e-6)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_rollout_forward_agrees_with_training_forward(lib: Kernels, precision: str) -> None:
    cfg = PPOConfig()
    K, E = 5, 4
    x = torch.randn(K, E, 4, generator=torch.Generator().manual_seed(2))
    with torch.inference_mode():
        net = build_ppo_net(range(K), cfg, device=CPU)
        fused = FusedMLPTrainer(net, nets_per_agent=2, kernels=lib, precision=precision)
        small = fused.forward_small(x, torch.empty(2 * K, E, 2)).clone()
        train = fused.forward(x, net0=0, nets=2 * K).clone()
        reference = net.forward(x.unsqueeze(1).expand(K, 2, E, 4).reshape(2 * K, E, 4))
    # same rounding in both fused paths; bf16 vs the fp32 torch forward: bf16-sized differences
    torch.testing.assert_close(small, train, rtol=0, atol=1e-5 if precision == "fp32" else 3e-3)
    torch.testing.assert_close(small, reference, rtol=0, atol=1e-5 if precision == "fp32" else 2e-2)


def test_native_random_numbers_are_bit_identical_to_torch(lib: Kernels) -> None:
    streams = AgentStreams([0, 5, 2**40 + 3])
    for counter in (0, 7, 2**33 + 5):
        bits = streams.bits("rollout", counter, (3, 5))
        key = streams._keys[2].view(-1, 1, 1)
        assert torch.equal(bits, hash32(key, counter, torch.arange(15).view(1, 3, 5)))
    perms = streams.permutations("minibatch", 3, (4, 512))
    twin = fisher_yates(streams.bits("minibatch", 3, (4, 512)).reshape(-1, 512)).view(3, 4, 512)
    assert torch.equal(perms, twin)
    assert torch.equal(perms.sort(-1).values, torch.arange(512).expand(3, 4, 512))
    assert not torch.equal(perms[0, 0], perms[0, 1]) and not torch.equal(perms[0, 0], perms[1, 0])


def test_loading_the_library_keeps_denormals() -> None:
    # a fast-math build linked with crtfastmath.o would switch on flush-to-zero process-wide
    code = ("import torch; from symreward.native import kernels; assert kernels() is not None;"
            "print((torch.tensor([1e-39]) / 10).item())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert float(out.stdout) > 0.0


def test_auto_precision_follows_the_cpu() -> None:
    flags = open("/proc/cpuinfo").read()
    expect = "bf16" if ("amx_bf16" in flags or "avx512_bf16" in flags) else "fp32"
    assert resolve_precision("auto") == expect
    assert resolve_precision("fp32") == "fp32"
    with pytest.raises(ValueError):
        resolve_precision("fp16")
    with pytest.raises(ValueError, match="precision"):
        PPOConfig(precision="half")
    with pytest.raises(ValueError, match="implementation"):
        train_ppo([AgentSpec(seed=0)], PPOConfig(total_timesteps=512), implementation="cuda")


@pytest.mark.parametrize("thesis", [False, True], ids=["default", "thesis"])
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_fp32_fused_training_tracks_the_torch_implementation(algo: str, thesis: bool) -> None:
    """The fused fp32 kernels train as torch does, with the defaults and with the thesis
    preset's options (ARENA's value loss, AdamW, ARENA's schedule; DQN 120-84 with AdamW)."""
    agents = [AgentSpec(seed=1), AgentSpec(seed=2)]
    if algo == "ppo":
        cfg = PPOConfig(total_timesteps=512 * 2, precision="fp32",
                        **(THESIS_PPO if thesis else {}))
        fused = train_ppo(agents, cfg, keep_params=True)
        ref = train_ppo(agents, cfg, keep_params=True, implementation="torch")
    else:
        cfg = DQNConfig(total_timesteps=800, learning_starts=200, precision="fp32",
                        **({"hidden": (120, 84), "weight_decay": 0.5} if thesis else {}))
        fused = train_dqn(agents, cfg, keep_params=True)
        ref = train_dqn(agents, cfg, keep_params=True, implementation="torch")
    for a, b in zip(fused, ref):
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        for name in a.params:
            np.testing.assert_allclose(a.params[name], b.params[name], rtol=0, atol=1e-5)


def test_native_cartpole_step_matches_the_torch_step(lib: Kernels) -> None:
    from symreward.envs import VARIANTS
    from symreward.envs.cartpole import BatchedCartPole

    params = [VARIANTS[name] for name in sorted(VARIANTS)] * 8
    envs = [BatchedCartPole(params, max_episode_steps=60) for _ in range(2)]
    envs[1]._native = False  # the torch implementation
    g = torch.Generator().manual_seed(3)
    noise = torch.rand(len(params), 4, generator=g, dtype=torch.float64)
    for env in envs:
        env.reset_states(noise)
    resets = 0
    for _ in range(400):
        actions = torch.randint(0, 2, (len(params),), generator=g)
        noise = torch.rand(len(params), 4, generator=g, dtype=torch.float64)
        a, b = (env.step(actions, reset_noise=noise) for env in envs)
        for field in ("terminated", "truncated", "episode_length", "reward"):
            assert torch.equal(getattr(a, field), getattr(b, field)), field
        torch.testing.assert_close(a.final_obs, b.final_obs, rtol=0, atol=1e-6)
        torch.testing.assert_close(envs[0].state, envs[1].state, rtol=0, atol=1e-12)
        resets += int((a.episode_length > 0).sum())
    assert resets > 100  # both terminations and truncations (60 steps) happened


def _amx(lib: Kernels) -> None:
    if not lib.has_amx:
        pytest.skip("this CPU (or kernel) has no AMX tiles")


def _amx_ppo_trainer(lib: Kernels, cfg: PPOConfig) -> FusedMLPTrainer:
    """Two PPO agents on the AMX path with minibatches of 128 rows (skips without AMX)."""
    _amx(lib)
    fused = FusedMLPTrainer(build_ppo_net(range(2), cfg, device=CPU), nets_per_agent=2,
                            kernels=lib, precision="bf16", batch_rows=128)
    assert fused.amx
    return fused


@pytest.mark.parametrize("variant", [{}, THESIS_PPO], ids=["cleanrl", "thesis"])
def test_amx_whole_update_equals_minibatch_by_minibatch_steps(lib: Kernels, variant: dict) -> None:
    # the update runs agent by agent (all minibatches of agent 0, then agent 1, ...): the same
    # arithmetic as minibatch by minibatch, so the parameters must agree bit for bit
    _amx(lib)
    cfg = PPOConfig(**variant)
    K, M, n_mb = 3, 128, 4
    data = torch.cat([_minibatch(K, M, seed=i) for i in range(n_mb)], 1)
    with torch.inference_mode():
        nets = [build_ppo_net(range(K), cfg, device=CPU) for _ in range(2)]
        a, b = (FusedMLPTrainer(n, nets_per_agent=2, kernels=lib, precision="bf16",
                                eps=cfg.adam_eps, batch_rows=M, weight_decay=cfg.weight_decay)
                for n in nets)
        assert a.amx and b.amx
        stats = a.ppo_update(data, a0=0, minibatches=n_mb, coef=_kernel_coef(cfg), lr=2.5e-4,
                             max_norm=0.5, first_step=1)
        for i in range(n_mb):
            s = b.ppo_step(data[:, i * M:(i + 1) * M], a0=0, coef=_kernel_coef(cfg), lr=2.5e-4,
                           max_norm=0.5, step=i + 1)
            assert torch.equal(stats[:, i], s)
    assert torch.equal(nets[0].flat, nets[1].flat)


def test_amx_steps_are_close_to_fp32(lib: Kernels) -> None:
    _amx(lib)
    K, M = 4, 128
    grads = {}
    with torch.inference_mode():
        cfg = PPOConfig()
        mb = _minibatch(K, M)
        for precision, rows in (("fp32", None), ("bf16", M)):
            net = build_ppo_net(range(K), cfg, device=CPU)
            fused = FusedMLPTrainer(net, nets_per_agent=2, kernels=lib, precision=precision,
                                    eps=cfg.adam_eps, batch_rows=rows)
            assert fused.amx == (precision == "bf16")
            fused.ppo_step(mb, a0=0, coef=_kernel_coef(cfg), lr=2.5e-4, max_norm=1e9, step=1)
            grads["ppo", precision] = net.grad_flat.clone()
        dcfg = DQNConfig()
        batch = torch.randn(K, M, 11, generator=torch.Generator().manual_seed(4))
        batch[..., 8] = (batch[..., 8] > 0).float()
        batch[..., 10] = (batch[..., 10] > 1).float()
        for precision, rows in (("fp32", None), ("bf16", M)):
            net = build_q_net(range(K), dcfg, device=CPU)
            target = StackedMLP(K, net.sizes, activation="relu")
            target.flat.copy_(net.flat * 0.9)
            mk = lambda n: FusedMLPTrainer(n, nets_per_agent=1, kernels=lib, precision=precision,
                                           batch_rows=rows)
            fused, fused_target = mk(net), mk(target)
            fused.dqn_step(batch, target=fused_target, a0=0, gamma=0.99, lr=1e-3, max_norm=None,
                           step=1)
            grads["dqn", precision] = net.grad_flat.clone()
    # measured: PPO 0.3 %, DQN 2 % (the TD error is a small difference of two rounded values)
    for algo, tol in (("ppo", 1e-2), ("dqn", 5e-2)):
        err = _rel(grads[algo, "bf16"], grads[algo, "fp32"])
        assert 1e-5 < err < tol, (algo, err)


@pytest.mark.parametrize("how", ["disabled", "no compiler"])
def test_without_the_kernels_training_falls_back_to_torch(how: str, tmp_path) -> None:
    import json
    import os

    code = ("import warnings, json\n"
            "warnings.simplefilter('always')\n"
            "from symreward.rl import AgentSpec, PPOConfig, train_population\n"
            "from symreward.native import kernels, build_error\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    r = train_population('ppo', [AgentSpec(seed=0)], config=PPOConfig(total_timesteps=1024))\n"
            "print(json.dumps({'kernels': kernels() is not None, 'why': build_error(),\n"
            "                  'warned': any('torch implementation' in str(x.message) for x in w),\n"
            "                  'episodes': int(len(r[0].episode_lengths))}))\n")
    env = {**os.environ, "SYMREWARD_CACHE": str(tmp_path)}
    if how == "disabled":
        env["SYMREWARD_NATIVE"] = "0"
    else:  # only the interpreter's own folder on PATH: no cc, gcc or clang
        env["PATH"] = str(tmp_path)
        env.pop("CC", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=env)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["kernels"] is False and got["episodes"] > 0
    if how == "disabled":  # asked for: no warning
        assert "SYMREWARD_NATIVE" in got["why"] and not got["warned"]
    else:
        assert "no C compiler" in got["why"] and got["warned"]


def test_amx_calls_refuse_minibatches_larger_than_their_workspace(lib: Kernels) -> None:
    cfg = PPOConfig()
    with torch.inference_mode():
        fused = _amx_ppo_trainer(lib, cfg)
        with pytest.raises(ValueError, match="workspace too small"):
            fused.ppo_step(_minibatch(2, 256), a0=0, coef=_kernel_coef(cfg), lr=1e-4,
                           max_norm=0.5, step=1)
        with pytest.raises(ValueError, match="multiple of 32"):
            fused.ppo_update(_minibatch(2, 4 * 48), a0=0, minibatches=4, coef=_kernel_coef(cfg),
                             lr=1e-4, max_norm=0.5, first_step=1)


def test_unwritable_cache_falls_back_to_the_temp_dir(tmp_path) -> None:
    import os

    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache folder should be")
    from native_helpers import FAST_BUILD  # this is about where the cache goes, not speed

    env = {**os.environ, "SYMREWARD_CACHE": str(blocker / "cache"), "TMPDIR": str(tmp_path),
           "SYMREWARD_NATIVE_CFLAGS": FAST_BUILD}
    code = "from symreward.native import kernels; assert kernels() is not None"
    subprocess.run([sys.executable, "-c", code], check=True, env=env, capture_output=True)
    assert list((tmp_path / f"symreward-{os.getuid()}" / "native").glob("kernels-*.so"))


def test_amx_training_works_in_a_forked_child(lib: Kernels) -> None:
    # the tile permission belongs to a process: a forked child must ask again, not crash
    import os

    cfg = PPOConfig()
    with torch.inference_mode():
        fused = _amx_ppo_trainer(lib, cfg)
        fused.ppo_step(_minibatch(2, 128), a0=0, coef=_kernel_coef(cfg), lr=1e-4, max_norm=0.5,
                       step=1)
        pid = os.fork()
        if pid == 0:  # child: one more step, exit 0 on success
            try:
                fused.ppo_step(_minibatch(2, 128), a0=0, coef=_kernel_coef(cfg), lr=1e-4,
                               max_norm=0.5, step=2)
                os._exit(0)
            except BaseException:
                os._exit(3)
        _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status


# Kernel calls whose scratch grows with the minibatch (the PPO and DQN losses and the AMX
# steps, on the standard and other network sizes) and a network wide enough that a copy of its
# W2 weighs 512 kB, each in a thread with a 256 kB stack: the kernels used to keep such arrays
# on the C stack (float adv[M] ...) and crashed with a segmentation fault.
_SMALL_STACK_SCRIPT = """
import json, threading, torch
torch.set_num_threads(1)
from symreward.rl import DQNConfig, PPOConfig
from symreward.rl.dqn import build_q_net
from symreward.rl.fused import FusedMLPTrainer
from symreward.native import kernels
from symreward.rl.network import StackedMLP
from symreward.rl.ppo import _kernel_coef, build_ppo_net

lib, cpu, M = kernels(), torch.device("cpu"), 32768
g = torch.Generator().manual_seed(0)

def trainer(net, npa, precision, rows):
    return FusedMLPTrainer(net, nets_per_agent=npa, kernels=lib, precision=precision,
                           batch_rows=rows)

def ppo(hidden, precision, rows=M):
    cfg = PPOConfig(hidden=hidden)
    fused = trainer(build_ppo_net(range(1), cfg, device=cpu), 2, precision, rows)
    mb = torch.randn(1, rows, 9, generator=g)
    mb[..., 4] = (mb[..., 4] > 0).float()
    stats = fused.ppo_step(mb, a0=0, coef=_kernel_coef(cfg), lr=1e-4, max_norm=0.5, step=1)
    fused.forward_small(torch.randn(1, 8, 4, generator=g), torch.empty(2, 8, 2))
    return fused.amx, bool(torch.isfinite(stats).all())

def dqn(hidden, precision):
    cfg = DQNConfig(hidden=hidden)
    net = build_q_net(range(1), cfg, device=cpu)
    target = StackedMLP(1, net.sizes, activation="relu")
    target.flat.copy_(net.flat)
    fused, fused_target = trainer(net, 1, precision, M), trainer(target, 1, precision, M)
    batch = torch.randn(1, M, 11, generator=g)
    batch[..., 8] = (batch[..., 8] > 0).float()
    stats = fused.dqn_step(batch, target=fused_target, a0=0, gamma=0.99, lr=1e-4, max_norm=None,
                           step=1)
    return fused.amx, bool(torch.isfinite(stats).all())

def run():
    with torch.inference_mode():
        results = [ppo((64, 64), "fp32"), ppo((64, 64), "bf16"), ppo((32, 48), "fp32"),
                   dqn((64, 64), "fp32"), dqn((64, 64), "bf16"), dqn((32, 48), "fp32"),
                   ppo((512, 512), "bf16", rows=64)]
    print(json.dumps(results), flush=True)

threading.stack_size(256 * 1024)
worker = threading.Thread(target=run)
worker.start()
worker.join()
"""


def test_large_minibatches_and_wide_networks_need_no_stack(lib: Kernels) -> None:
    import json

    out = subprocess.run([sys.executable, "-c", _SMALL_STACK_SCRIPT], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    results = json.loads(out.stdout.strip().splitlines()[-1])
    assert all(finite for _, finite in results)
    assert [amx for amx, _ in results][:2] == [False, lib.has_amx]  # both PPO paths ran


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_training_with_a_minibatch_larger_than_the_old_stack_limit(precision: str) -> None:
    # with the stack cut to 1 MiB (so the minibatch, and the test, stay small): PPO minibatches
    # of 65536 rows took 1.3 MiB of stack arrays, DQN batches of 131072 rows 1 MiB
    import resource

    code = ("from symreward.rl import AgentSpec, DQNConfig, PPOConfig\n"
            "from symreward.rl.dqn import train_dqn\n"
            "from symreward.rl.ppo import train_ppo\n"
            f"p = '{precision}'\n"
            "ppo = train_ppo([AgentSpec(seed=0)], PPOConfig(num_envs=256, num_steps=256,"
            " num_minibatches=1, update_epochs=1, total_timesteps=65536, precision=p))\n"
            "M = 1 << 17\n"
            "dqn = train_dqn([AgentSpec(seed=0)], DQNConfig(batch_size=M, buffer_size=M,"
            " learning_starts=M, train_frequency=1, num_envs=1024, total_timesteps=M + 2048,"
            " precision=p))\n"
            "print(len(ppo[0].episode_lengths), len(dqn[0].episode_lengths))\n")

    def small_stack() -> None:
        resource.setrlimit(resource.RLIMIT_STACK, (1 << 20, resource.getrlimit(
            resource.RLIMIT_STACK)[1]))

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, preexec_fn=small_stack)
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    ppo_episodes, dqn_episodes = map(int, out.stdout.split())
    assert ppo_episodes > 100 and dqn_episodes > 100
