"""The PPO and DQN implementations behind one protocol (issue 12, item 2).

``make_ppo_impl`` / ``make_dqn_impl`` choose one implementation per path, once; the torch
reference and the fused kernels, driven through the same protocol calls, must agree.
"""

from __future__ import annotations

import pytest
import torch

from symreward.envs.cartpole import BatchedCartPole
from symreward.envs.params import CartPoleParams
from symreward.rl import DQNConfig, PPOConfig
from symreward.rl.dqn import build_q_net
from symreward.rl.dqn_impl import AgentStepDQN, FusedDQN, TorchDQN, make_dqn_impl
from symreward.rl.fused import RolloutBuffers
from symreward.native import kernels
from symreward.rl.network import StackedMLP
from symreward.rl.ppo import _rollout_randomness, build_ppo_net
from symreward.rl.ppo_impl import AgentStepPPO, FusedPPO, TorchPPO, make_ppo_impl
from symreward.rl.rng import AgentStreams

SEEDS = [3, 11, 40]
CPU = torch.device("cpu")
needs_kernels = pytest.mark.skipif(kernels() is None, reason="fused kernels not built here")


def _has_amx() -> bool:
    lib = kernels()
    return lib is not None and bool(lib.has_amx)


def _ppo(cfg: PPOConfig, *, use_fused: bool, agent_group: int | None = 2):
    net = build_ppo_net(SEEDS, cfg, device=CPU)
    return net, make_ppo_impl(net, cfg, use_fused=use_fused, agent_group=agent_group)


def _dqn(cfg: DQNConfig, *, use_fused: bool, agent_group: int | None = 2):
    qnet = build_q_net(SEEDS, cfg, device=CPU)
    target = StackedMLP(len(SEEDS), qnet.sizes, activation="relu", device=CPU)
    target.flat.copy_(qnet.flat)
    return qnet, target, make_dqn_impl(qnet, target, cfg, use_fused=use_fused,
                                       agent_group=agent_group)


def test_torch_is_chosen_when_the_kernels_are_not_asked_for() -> None:
    assert isinstance(_ppo(PPOConfig(), use_fused=False)[1], TorchPPO)
    assert isinstance(_dqn(DQNConfig(), use_fused=False)[2], TorchDQN)


def _has_f32_fma() -> bool:
    lib = kernels()
    return lib is not None and bool(lib.has_f32_fma)


@needs_kernels
@pytest.mark.parametrize("precision, num_steps, agent_steps", [
    ("fp32", 128, "f32"), ("fp32", 126, None), ("bf16", 48, None), ("bf16", 128, "amx")])
def test_one_implementation_per_path(precision: str, num_steps: int,
                                     agent_steps: str | None) -> None:
    """Agent by agent where the standard sizes and the rows allow it: fp32 on the FMA
    microkernels (a multiple of 4 rows, an AVX2/FMA build), bf16 on AMX tiles (a multiple of
    32, an AMX CPU); otherwise the bmm kernels. (PPO's minibatch: 4 envs x num_steps / 4.)"""
    if agent_steps == "amx" and not _has_amx():
        pytest.skip("no AMX on this CPU")
    if agent_steps == "f32" and not _has_f32_fma():
        pytest.skip("no AVX2/FMA build of the fp32 microkernels")
    ppo = _ppo(PPOConfig(precision=precision, num_steps=num_steps), use_fused=True)[1]
    assert type(ppo) is (AgentStepPPO if agent_steps else FusedPPO)
    assert ppo.fused.agent_steps == agent_steps
    dqn = _dqn(DQNConfig(precision=precision, batch_size=num_steps), use_fused=True)[2]
    assert type(dqn) is (AgentStepDQN if agent_steps else FusedDQN)
    # the thesis's 120-84 Q-network: the agent-by-agent paths take 64-64 only
    wide = _dqn(DQNConfig(precision=precision, batch_size=num_steps, hidden=(120, 84)),
                use_fused=True)[2]
    assert type(wide) is FusedDQN


@needs_kernels
def test_bmm_keeps_the_kernels_around_torchs_bmm() -> None:
    """implementation="bmm" (the path agent by agent replaces, kept to compare): never agent by
    agent, whatever the sizes and the CPU."""
    for precision in ("fp32", "bf16"):
        cfg = PPOConfig(precision=precision, num_steps=128)
        net = build_ppo_net(SEEDS, cfg, device=CPU)
        impl = make_ppo_impl(net, cfg, use_fused=True, agent_group=2, agent_steps=False)
        assert type(impl) is FusedPPO and impl.fused.agent_steps is None
        qnet, target, dqn = _dqn(DQNConfig(precision=precision), use_fused=True)
        dqn = make_dqn_impl(qnet, target, DQNConfig(precision=precision), use_fused=True,
                            agent_group=2, agent_steps=False)
        assert type(dqn) is FusedDQN


def _ppo_rollout_inputs(cfg: PPOConfig):
    K, E, T = len(SEEDS), cfg.num_envs, cfg.num_steps
    streams = AgentStreams(SEEDS)
    logit_u, noise = _rollout_randomness(streams, 1, T, K * E)
    env = BatchedCartPole([CartPoleParams()] * (K * E))
    start = streams.uniform("init_reset", 0, (E, 4), dtype=torch.float64).reshape(K * E, 4)
    return env, env.reset_states(start).view(K, E, 4), logit_u, noise


#: The thesis preset's PPO options, with a weight decay large enough to show in one update.
THESIS_PPO = {"value_loss": "arena", "weight_decay": 0.5, "lr_schedule": "arena"}


@needs_kernels
@pytest.mark.parametrize("variant", [{}, THESIS_PPO], ids=["cleanrl", "thesis"])
def test_ppo_implementations_agree_through_the_protocol(variant: dict) -> None:
    """Rollout, critic values and one update phase, each driven through ``PPOImpl``: the fused
    fp32 kernels reproduce the torch reference (same actions, same values and weights up to
    fp32 rounding), and every agent's update is the same whatever its group; with CleanRL's
    options and with the thesis preset's (ARENA's value loss, AdamW)."""
    cfg = PPOConfig(precision="fp32", num_steps=64, **variant)
    K, E, T, N = len(SEEDS), cfg.num_envs, cfg.num_steps, cfg.batch_size
    runs = []
    for use_fused, group in ((False, 2), (True, 2), (True, None)):
        net, impl = _ppo(cfg, use_fused=use_fused, agent_group=group)
        env, obs, logit_u, noise = _ppo_rollout_inputs(cfg)
        buf = RolloutBuffers(T, K, E, logits=True)
        obs = impl.rollout(env, obs, logit_u=logit_u, noise=noise, out=buf)
        values = impl.values(buf.xs.permute(1, 0, 2, 3).reshape(K, T * E, 4)).clone()
        gen = torch.Generator().manual_seed(0)
        data = torch.cat((buf.xs.permute(1, 0, 2, 3).reshape(K, N, 4),
                          torch.randn(K, N, 5, generator=gen)), -1)
        data[..., 4] = buf.actions.permute(1, 0, 2).reshape(K, N).float()
        perm = torch.stack([torch.randperm(N, generator=gen) for _ in range(K * cfg.update_epochs)])
        v_loss, ent = impl.update(data, perm.view(K, -1), lr=1e-3, first_step=1)
        runs.append((buf.actions.clone(), obs.clone(), values, v_loss.clone(), ent.clone(),
                     net.flat.clone()))
    ref = runs[0]
    for run in runs[1:]:
        assert torch.equal(run[0], ref[0]) and torch.equal(run[1], ref[1])
        for got, want in zip(run[2:], ref[2:]):
            torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    assert torch.equal(runs[1][5], runs[2][5])  # the bmm kernels: groups do not matter


@needs_kernels
@pytest.mark.parametrize("variant", [{}, {"hidden": (120, 84), "weight_decay": 0.5}],
                         ids=["default", "thesis"])
def test_dqn_implementations_agree_and_sync_the_target(variant: dict) -> None:
    """Epsilon-greedy rollout and TD updates through ``DQNImpl`` agree between torch and the
    fused fp32 kernels; after ``sync_target`` the target networks act as the Q-networks do (the
    fused target's bf16/transposed shadows are refreshed too). Also for the thesis preset's
    120-84 Q-network with AdamW."""
    cfg = DQNConfig(precision="fp32", batch_size=64, max_grad_norm=0.5, **variant)
    K, E, T = len(SEEDS), cfg.num_envs, 40
    gen = torch.Generator().manual_seed(1)
    u = torch.rand(T, K, E, generator=gen)
    rand_a = torch.rand(T, K, E, generator=gen) < 0.5
    eps = torch.linspace(1.0, 0.0, T)
    noise = torch.rand(T, K * E, 4, generator=gen, dtype=torch.float64)
    replay = torch.randn(K, 200, 11, generator=gen)
    replay[..., 8] = (replay[..., 8] > 0).float()
    replay[..., 10] = (replay[..., 10] > 1).float()
    rows = torch.randint(0, 200, (K, cfg.batch_size), generator=gen)
    rows += torch.arange(K)[:, None] * 200  # flat indices into replay.view(K * 200, 11)
    runs = []
    for use_fused in (False, True):
        qnet, target, impl = _dqn(cfg, use_fused=use_fused)
        env = BatchedCartPole([CartPoleParams()] * (K * E))
        obs = env.reset_states(torch.full((K * E, 4), 0.5, dtype=torch.float64)).view(K, E, 4)
        buf = RolloutBuffers(T, K, E, logits=False)
        impl.rollout(env, obs, u=u, rand_a=rand_a, eps=eps, noise=noise, out=buf, start=0)
        td, q = torch.empty(2, K), torch.empty(2, K)
        for step in (1, 2):
            impl.update(replay, rows, step=step, td=td[step - 1], q=q[step - 1])
        before = impl.greedy_rollout(BatchedCartPole([CartPoleParams()] * (2 * K)),
                                     torch.full((K, 2, 4), 0.3, dtype=torch.float64))
        impl.sync_target()
        assert torch.equal(target.flat, qnet.flat)
        probe = replay[:, :8, :4].clone()
        if use_fused:  # the fused TD step reads the target through its own trainer
            torch.testing.assert_close(impl.target.forward(probe, net0=0, nets=K),
                                       impl.fused.forward(probe, net0=0, nets=K))
        runs.append((buf.actions.clone(), td, q, qnet.flat.clone(), before[0]))
    (a0, td0, q0, w0, g0), (a1, td1, q1, w1, g1) = runs
    assert torch.equal(a0, a1)
    torch.testing.assert_close(td1, td0, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(q1, q0, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(w1, w0, rtol=1e-4, atol=1e-5)
    assert (g0 == g1).all()


@needs_kernels
@pytest.mark.parametrize("batch_size", [48, 64])
def test_fused_dqn_sync_target_refreshes_the_bf16_shadows(batch_size: int) -> None:
    """In bf16 the fused target networks run on bf16 copies of their weights: after TD updates
    and ``sync_target`` the targets' forward pass equals the Q-networks' exactly (48 rows: the
    bmm kernels; 64: AMX where the CPU has it)."""
    cfg = DQNConfig(precision="bf16", batch_size=batch_size)
    K = len(SEEDS)
    qnet, target, impl = _dqn(cfg, use_fused=True)
    assert isinstance(impl, FusedDQN)
    gen = torch.Generator().manual_seed(2)
    replay = torch.randn(K, 100, 11, generator=gen)
    rows = torch.randint(0, 100, (K, batch_size), generator=gen) + torch.arange(K)[:, None] * 100
    td, q = torch.empty(K), torch.empty(K)
    impl.update(replay, rows, step=1, td=td, q=q)
    probe = replay[:, :batch_size, :4].clone()
    assert not torch.equal(impl.target.forward(probe, net0=0, nets=K).clone(),
                           impl.fused.forward(probe, net0=0, nets=K).clone())
    impl.sync_target()
    assert torch.equal(impl.target.forward(probe, net0=0, nets=K).clone(),
                       impl.fused.forward(probe, net0=0, nets=K).clone())
