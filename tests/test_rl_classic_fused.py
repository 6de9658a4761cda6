"""MountainCar-v0 and Acrobot-v1 train on the fused kernels (issue 13, part 2).

The trainers send these environments to the fused C kernels (rollout.c steps them in C); the
fused implementations must train as the torch reference does, as the CartPole tests check it
(tests/test_rl_impl_protocol.py, tests/test_rl_fused.py, tests/test_rl_equivalence.py): through
the protocol, fp32 fused vs torch to the same tolerances; bf16 (AMX where the CPU has it) as the
population-vs-solo tests do. DQN's random actions over 3 actions are integer indices.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from symreward.envs.acrobot import AcrobotParams
from symreward.envs.mountaincar import MountainCarParams
from symreward.envs.spec import ENV_SPECS
from symreward.expr import parse_expr
from symreward.native import kernels
from symreward.rl import AgentSpec, DQNConfig, PPOConfig, Shaping
from symreward.rl import dqn as dqn_module
from symreward.rl import ppo as ppo_module
from symreward.rl.dqn import _RandomBlocks, build_q_net, train_dqn
from symreward.rl.dqn_impl import AgentStepDQN, FusedDQN, TorchDQN, make_dqn_impl
from symreward.rl.fused import RolloutBuffers, describe_implementation, fused_refusal
from symreward.rl.network import StackedMLP
from symreward.rl.ppo import _rollout_randomness, build_ppo_net, train_ppo
from symreward.rl.ppo_impl import AgentStepPPO, FusedPPO, TorchPPO, make_ppo_impl
from symreward.rl.rng import AgentStreams

ENVS = ["MountainCar-v0", "Acrobot-v1"]
SEEDS = [3, 11, 40]
CPU = torch.device("cpu")
needs_kernels = pytest.mark.skipif(kernels() is None, reason="fused kernels not built here")


def _has_amx() -> bool:
    lib = kernels()
    return lib is not None and bool(lib.has_amx)


def _agents(name: str) -> list[AgentSpec]:
    """Three agents: default physics, physics that ends episodes early (MountainCar: a goal
    next to the start; Acrobot: weak gravity and a longer time step), and the manual shaping
    baseline."""
    spec = ENV_SPECS[name]
    other = (MountainCarParams(goal_position=-0.45) if name == "MountainCar-v0"
             else AcrobotParams(gravity=1.0, dt=0.4))
    manual = Shaping(tree=parse_expr(spec.manual_shaping, env=spec))
    return [AgentSpec(seed=1, env=spec.make_params()), AgentSpec(seed=2, env=other),
            AgentSpec(seed=3, shaping=manual, env=spec.make_params())]


# --- the refusal -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["CartPole", *ENVS])
def test_the_kernels_are_not_refused_for_the_envs_written_in_c(name: str) -> None:
    assert fused_refusal(name) is None and fused_refusal(ENV_SPECS[name]) is None
    if kernels() is not None:
        assert describe_implementation("cpu", env=name)["kernels"] == "fused C"


def test_an_env_the_kernels_do_not_step_is_refused_with_its_reason() -> None:
    other = dataclasses.replace(ENV_SPECS["Acrobot-v1"], name="Pendulum-ish",
                                env_class="some.module:BatchedOther")
    why = fused_refusal(other)
    assert why is not None and "Pendulum-ish trains on the torch reference path" in why
    assert describe_implementation("cpu", env=other) == {"kernels": "torch", "precision": "fp32",
                                                         "why": why}
    assert ppo_module.use_fused_for(other, True) is False
    assert ppo_module.use_fused_for(ENV_SPECS["MountainCar-v0"], True) is True


@needs_kernels
@pytest.mark.parametrize("name", ENVS)
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_the_trainers_pick_the_fused_implementation(name: str, algo: str,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    chosen = []
    module = ppo_module if algo == "ppo" else dqn_module
    make = module.make_ppo_impl if algo == "ppo" else module.make_dqn_impl

    def spy(*args, **kwargs):
        chosen.append(make(*args, **kwargs))
        return chosen[-1]

    monkeypatch.setattr(module, "make_ppo_impl" if algo == "ppo" else "make_dqn_impl", spy)
    agents = _agents(name)[:1]
    for precision in ("fp32", "bf16"):
        if algo == "ppo":
            train_ppo(agents, PPOConfig(total_timesteps=512, precision=precision))
        else:
            train_dqn(agents, DQNConfig(total_timesteps=100, learning_starts=50,
                                        precision=precision))
    bmm_type = FusedPPO if algo == "ppo" else FusedDQN
    agent_type = AgentStepPPO if algo == "ppo" else AgentStepDQN
    lib = kernels()
    assert type(chosen[0]) is (agent_type if lib.has_f32_fma else bmm_type)  # fp32
    assert type(chosen[1]) is (agent_type if _has_amx() else bmm_type)       # bf16


# --- the implementations through the protocol ------------------------------------------------
def _env(name: str, n: int):
    return ENV_SPECS[name].make_env([ENV_SPECS[name].make_params()] * n)


@needs_kernels
@pytest.mark.parametrize("name", ENVS)
def test_ppo_implementations_agree_through_the_protocol(name: str) -> None:
    """Rollout (3 actions sampled by the inverse CDF), critic values and one update phase on
    rows of D + 5, each through ``PPOImpl``: the fused fp32 kernels reproduce the torch
    reference (same actions and observations; values, losses and weights to fp32 rounding), and
    the bmm kernels' update does not depend on the agent groups; the fp32 agent-by-agent
    path (FMA microkernels) agrees too."""
    spec = ENV_SPECS[name]
    D, A = spec.obs_dim, spec.num_actions
    cfg = PPOConfig(precision="fp32", num_steps=64)
    K, E, T, N = len(SEEDS), cfg.num_envs, cfg.num_steps, cfg.batch_size
    agent_type = AgentStepPPO if kernels().has_f32_fma else FusedPPO
    runs = []
    for use_fused, group, agent_steps, want in ((False, 2, False, TorchPPO),
                                                (True, 2, False, FusedPPO),
                                                (True, None, False, FusedPPO),
                                                (True, None, True, agent_type)):
        net = build_ppo_net(SEEDS, cfg, device=CPU, obs_dim=D, n_actions=A)
        impl = make_ppo_impl(net, cfg, use_fused=use_fused, agent_group=group,
                             agent_steps=agent_steps)
        assert type(impl) is want
        streams = AgentStreams(SEEDS)
        logit_u, noise = _rollout_randomness(streams, 1, T, K * E, spec.noise_dim)
        env = _env(name, K * E)
        start = streams.uniform("init_reset", 0, (E, spec.noise_dim), dtype=torch.float64)
        obs = env.reset_states(start.reshape(K * E, spec.noise_dim)).view(K, E, D)
        buf = RolloutBuffers(T, K, E, logits=True, obs_dim=D, n_actions=A)
        obs = impl.rollout(env, obs, logit_u=logit_u, noise=noise, out=buf)
        xs = buf.xs.permute(1, 0, 2, 3).reshape(K, N, D)
        values = impl.values(xs).clone()
        gen = torch.Generator().manual_seed(0)
        data = torch.cat((xs, torch.randn(K, N, 5, generator=gen)), -1)
        data[..., D] = buf.actions.permute(1, 0, 2).reshape(K, N).float()
        perm = torch.stack([torch.randperm(N, generator=gen) for _ in range(K * cfg.update_epochs)])
        v_loss, ent = impl.update(data, perm.view(K, -1), lr=1e-3, first_step=1)
        runs.append((buf.actions.clone(), obs.clone(), values, v_loss.clone(), ent.clone(),
                     net.flat.clone()))
    ref = runs[0]
    assert ref[0].dtype == torch.int64 and set(ref[0].unique().tolist()) == {0, 1, 2}
    for run in runs[1:]:
        assert torch.equal(run[0], ref[0]) and torch.equal(run[1], ref[1])
        for got, want in zip(run[2:], ref[2:]):
            torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    assert torch.equal(runs[1][5], runs[2][5])


@needs_kernels
@pytest.mark.parametrize("name", ENVS)
def test_dqn_implementations_agree_with_integer_random_actions(name: str) -> None:
    """Epsilon-greedy rollout with the trainer's own random actions (int64 indices 0..2 from
    ``_RandomBlocks``) and TD updates on rows of 2D + 3, through ``DQNImpl``: torch and the
    fused fp32 kernels take the same actions (the random ones where u < eps) and reach the same
    weights; after ``sync_target`` both act alike."""
    spec = ENV_SPECS[name]
    D, A = spec.obs_dim, spec.num_actions
    cfg = DQNConfig(precision="fp32", batch_size=64, max_grad_norm=0.5)
    K, E, T = len(SEEDS), cfg.num_envs, 40
    u, rand_a, noise = _RandomBlocks(AgentStreams(SEEDS), E, spec).piece(0, T)
    assert rand_a.dtype == torch.int64 and set(rand_a.unique().tolist()) == {0, 1, 2}
    eps = torch.linspace(1.0, 0.0, T)
    gen = torch.Generator().manual_seed(1)
    C = 2 * D + 3
    replay = torch.randn(K, 200, C, generator=gen)
    replay[..., 2 * D] = torch.randint(0, A, (K, 200), generator=gen).float()
    replay[..., 2 * D + 2] = (replay[..., 2 * D + 2] > 1).float()
    rows = torch.randint(0, 200, (K, cfg.batch_size), generator=gen)
    rows += torch.arange(K)[:, None] * 200
    runs = []
    agent_type = AgentStepDQN if kernels().has_f32_fma else FusedDQN
    for use_fused, agent_steps, want in ((False, False, TorchDQN), (True, False, FusedDQN),
                                         (True, True, agent_type)):
        qnet = build_q_net(SEEDS, cfg, device=CPU, obs_dim=D, n_actions=A)
        target = StackedMLP(K, qnet.sizes, activation="relu", device=CPU)
        target.flat.copy_(qnet.flat)
        impl = make_dqn_impl(qnet, target, cfg, use_fused=use_fused, agent_group=2,
                             agent_steps=agent_steps)
        assert type(impl) is want
        env = _env(name, K * E)
        start = torch.full((K * E, spec.noise_dim), 0.5, dtype=torch.float64)
        obs = env.reset_states(start).view(K, E, D)
        buf = RolloutBuffers(T, K, E, logits=False, obs_dim=D, n_actions=A)
        impl.rollout(env, obs, u=u, rand_a=rand_a, eps=eps, noise=noise, out=buf, start=0)
        td, q = torch.empty(2, K), torch.empty(2, K)
        for step in (1, 2):
            impl.update(replay, rows, step=step, td=td[step - 1], q=q[step - 1])
        impl.sync_target()
        assert torch.equal(target.flat, qnet.flat)
        greedy = impl.greedy_rollout(_env(name, 2 * K),
                                     torch.full((K, 2, spec.noise_dim), 0.3, dtype=torch.float64))
        runs.append((buf.actions.clone(), td, q, qnet.flat.clone(), greedy))
    (a0, td0, q0, w0, g0) = runs[0]
    for a1, td1, q1, w1, g1 in runs[1:]:
        assert a0.dtype == torch.int64 and torch.equal(a0, a1)
        explore = u < eps.view(T, 1, 1)
        assert bool(explore.any()) and torch.equal(a1[explore], rand_a[explore])
        assert set(a1[explore].unique().tolist()) == {0, 1, 2}
        torch.testing.assert_close(td1, td0, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(q1, q0, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(w1, w0, rtol=1e-4, atol=1e-5)
        np.testing.assert_array_equal(g0[0], g1[0])
        np.testing.assert_array_equal(g0[1], g1[1])


# --- whole trainings ---------------------------------------------------------------------------
def _assert_tracks(fused, ref, *, atol: float) -> None:
    for a, b in zip(fused, ref):
        np.testing.assert_array_equal(a.episode_end_steps, b.episode_end_steps)
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
        for name in a.params:
            np.testing.assert_allclose(a.params[name], b.params[name], rtol=0, atol=atol)


@needs_kernels
@pytest.mark.parametrize("name", ENVS)
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_fp32_fused_training_tracks_the_torch_implementation(name: str, algo: str) -> None:
    """Whole trainings (shaping, the early-ending physics, periodic greedy evaluation included):
    the fused fp32 kernels give the torch reference's episodes, evaluation curves and weights
    (to 1e-5, as for CartPole)."""
    from symreward.rl.config import EvalConfig

    agents = _agents(name)
    ev = EvalConfig(every=512, episodes=2)
    if algo == "ppo":
        cfg = PPOConfig(total_timesteps=512 * 2, precision="fp32", eval=ev)
        runs = [train_ppo(agents, cfg, keep_params=True, implementation=how)
                for how in ("auto", "torch")]
    else:
        cfg = DQNConfig(total_timesteps=800, learning_starts=200, precision="fp32", eval=ev)
        runs = [train_dqn(agents, cfg, keep_params=True, implementation=how)
                for how in ("auto", "torch")]
    _assert_tracks(*runs, atol=1e-5)
    for a, b in zip(*runs):
        assert a.eval_curve is not None and a.eval_curve.lengths.size > 0
        np.testing.assert_array_equal(a.eval_curve.lengths, b.eval_curve.lengths)
        np.testing.assert_array_equal(a.eval_curve.returns, b.eval_curve.returns)
    assert any(r.episode_lengths.size and r.episode_lengths.min() < ENV_SPECS[name].episode_limit
               for r in runs[0])  # some episodes terminate: the test sees terminations too


@needs_kernels
@pytest.mark.parametrize("name", ENVS)
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_bf16_agent_in_population_equals_solo(name: str, algo: str) -> None:
    """bf16 (AMX where the CPU has it), as tests/test_rl_equivalence.py checks CartPole: an
    agent trained in a population equals the agent trained alone; and it stays close to the
    fp32 training (weights within bf16 rounding)."""
    agents = _agents(name)
    if algo == "ppo":
        def run(a, precision="bf16", **kw):
            return train_ppo(a, PPOConfig(total_timesteps=512 * 2, precision=precision),
                             keep_params=True, **kw)
    else:
        def run(a, precision="bf16", **kw):
            return train_dqn(a, DQNConfig(total_timesteps=800, learning_starts=200,
                                          target_network_frequency=20, precision=precision),
                             keep_params=True, **kw)
    pop = run(agents, agent_group=2)
    solo = run([agents[2]])[0]
    np.testing.assert_array_equal(pop[2].episode_lengths, solo.episode_lengths)
    for key in solo.params:
        np.testing.assert_allclose(pop[2].params[key], solo.params[key], rtol=0, atol=1e-6)
    fp32 = run(agents, precision="fp32")
    for a, b in zip(pop, fp32):
        for key in a.params:
            assert np.abs(a.params[key] - b.params[key]).max() < 5e-2, key
