"""The fused kernels at MountainCar's and Acrobot's sizes (2 -> 64 -> 64 -> 3, 6 -> 64 -> 64 -> 3)
against a torch reference, and the fused rollout on those environments against their own step.

The reference here is torch autograd on the same networks and losses (independent of the
hand-written backward passes of both the kernels and symreward.rl): PPO with a categorical
policy over softmax(logits) (CleanRL's loss), DQN's TD loss. Tolerances are those of
tests/test_rl_fused.py: fp32 gradients to 1e-5 relative, parameters after Adam steps to 1e-6
absolute; bf16 (and AMX) gradients within 1 % (PPO) and 5 % (DQN) of fp32.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from symreward.envs.acrobot import BatchedAcrobot
from symreward.envs.mountaincar import BatchedMountainCar
from symreward.hyperparams import TD_LOSS_BETA
from symreward.native import Kernels, abi, kernels
from symreward.native.build import _compiler
from symreward.rl import PPOConfig
from symreward.rl.fused import FusedMLPTrainer, RolloutBuffers
from symreward.rl.network import StackedAdam, StackedMLP, per_agent_clip_
from symreward.rl.ppo_impl import kernel_coef

pytestmark = pytest.mark.skipif(_compiler() is None, reason="no C compiler: kernels cannot build")

SIZES = [(2, 3), (6, 3)]  # (inputs, actions): MountainCar-v0, Acrobot-v1
IDS = ["mountaincar", "acrobot"]


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def lib() -> Kernels:
    k = kernels()
    assert k is not None, "the kernel library did not build although a compiler is present"
    return k


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


def _net(n: int, I: int, O: int, activation: str, seed: int = 0) -> StackedMLP:
    """n nets I -> 64 -> 64 -> O with random weights of gain 1.2 (tanh neither linear nor
    saturated, as after CleanRL's orthogonal init) and small random biases."""
    net = StackedMLP(n, (I, 64, 64, O), activation=activation)
    g = torch.Generator().manual_seed(seed)
    for p in net.params:
        scale = 1.2 / p.shape[1] ** 0.5 if p.dim() == 3 else 0.1
        p.copy_(torch.randn(p.shape, generator=g) * scale)
    return net


def _ppo_rows(K: int, M: int, I: int, O: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    mb = torch.randn(K, M, abi.ppo_row(I), generator=g)
    mb[..., I] = torch.randint(0, O, (K, M), generator=g).float()          # action index
    mb[..., I + 1] = float(np.log(1.0 / O)) + 0.05 * torch.randn(K, M, generator=g)
    return mb


def _dqn_rows(K: int, M: int, I: int, O: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    b = torch.randn(K, M, abi.dqn_row(I), generator=g)
    b[..., 2 * I] = torch.randint(0, O, (K, M), generator=g).float()
    b[..., 2 * I + 2] = (b[..., 2 * I + 2] > 1).float()
    return b


def _forward(params: list[torch.Tensor], x: torch.Tensor, activation: str) -> torch.Tensor:
    act = torch.tanh if activation == "tanh" else torch.relu
    h = act(torch.baddbmm(params[1], x, params[0]))
    h = act(torch.baddbmm(params[3], h, params[2]))
    return torch.baddbmm(params[5], h, params[4])


def _ppo_reference(net: StackedMLP, mb: torch.Tensor, cfg: PPOConfig
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Autograd gradients of sum_k loss_k into net.grad_flat; (K, 3) loss, value loss, entropy."""
    K, M, I = mb.shape[0], mb.shape[1], net.sizes[0]
    params = [p.detach().clone().requires_grad_(True) for p in net.params]
    x = mb[..., :I].unsqueeze(1).expand(K, 2, M, I).reshape(2 * K, M, I)
    out = _forward(params, x, "tanh").view(K, 2, M, -1)
    logp_all = torch.log_softmax(out[:, 0], -1)
    a = mb[..., I].long()
    new_logp = logp_all.gather(-1, a.unsqueeze(-1)).squeeze(-1)
    entropy = -(logp_all.exp() * logp_all).sum(-1)
    adv = mb[..., I + 2]
    adv = (adv - adv.mean(1, keepdim=True)) / (adv.std(1, keepdim=True) + 1e-8)
    ratio = torch.exp(new_logp - mb[..., I + 1])
    c = cfg.clip_coef
    pg = torch.maximum(-adv * ratio, -adv * ratio.clamp(1 - c, 1 + c)).mean(1)
    v, ret, old_v = out[:, 1, :, 0], mb[..., I + 3], mb[..., I + 4]
    v_clip = old_v + (v - old_v).clamp(-c, c)
    v_loss = 0.5 * torch.maximum((v - ret) ** 2, (v_clip - ret) ** 2).mean(1)
    loss = pg - cfg.ent_coef * entropy.mean(1) + cfg.vf_coef * v_loss
    loss.sum().backward()
    for g, p in zip(net.grads, params):
        g.copy_(p.grad)
    return torch.stack((loss, v_loss, entropy.mean(1)), 1).detach()


def _dqn_reference(net: StackedMLP, target: StackedMLP, batch: torch.Tensor, gamma: float,
                   td_loss: str = "mse") -> torch.Tensor:
    """Autograd gradients of sum_k TD loss_k into net.grad_flat; (K, 2) TD loss, mean Q.
    td_loss "smooth_l1": torch's own smooth_l1_loss (beta 1), the loss SB3's DQN minimises."""
    I = net.sizes[0]
    params = [p.detach().clone().requires_grad_(True) for p in net.params]
    q = _forward(params, batch[..., :I], "relu")
    with torch.no_grad():
        tmax = _forward(list(target.params), batch[..., I:2 * I], "relu").max(-1).values
    a = batch[..., 2 * I].long()
    qa = q.gather(-1, a.unsqueeze(-1)).squeeze(-1)
    y = batch[..., 2 * I + 1] + gamma * tmax * (1.0 - batch[..., 2 * I + 2])
    if td_loss == "smooth_l1":
        td = torch.nn.functional.smooth_l1_loss(qa, y, reduction="none").mean(1)
    else:
        td = ((qa - y) ** 2).mean(1)
    td.sum().backward()
    for g, p in zip(net.grads, params):
        g.copy_(p.grad)
    return torch.stack((td, qa.mean(1)), 1).detach()


def test_the_new_sizes_are_standard() -> None:
    assert abi.is_standard((4, 64, 64, 2)) and abi.is_standard((2, 64, 64, 3))
    assert abi.is_standard((6, 64, 64, 3))
    assert not abi.is_standard((3, 64, 64, 3)) and not abi.is_standard((6, 64, 32, 3))
    assert abi.ppo_row(abi.OBS_DIM) == abi.PPO_ROW and abi.dqn_row(abi.OBS_DIM) == abi.DQN_ROW


def _f32_rows(lib: Kernels, path: str, M: int) -> int | None:
    """batch_rows that selects the fp32 path ``path``: "bmm" (torch's bmm between the C
    kernels) or "f32" (agent by agent on the FMA microkernels; skipped where not built)."""
    if path == "f32" and not lib.has_f32_fma:
        pytest.skip("the fp32 FMA microkernels are not built here (no AVX2/FMA)")
    return M if path == "f32" else None


FP32_PATHS = ["bmm", "f32"]


@pytest.mark.parametrize("path", FP32_PATHS)
@pytest.mark.parametrize("I,O", SIZES + [(3, 3), (4, 2)], ids=IDS + ["generic-3-3", "cartpole"])
def test_ppo_fp32_steps_match_autograd(lib: Kernels, I: int, O: int, path: str) -> None:
    cfg, K, M, lr = PPOConfig(), 3, 128, 2.5e-4
    ref, fused_net = _net(2 * K, I, O, "tanh"), _net(2 * K, I, O, "tanh")
    opt = StackedAdam(ref, lr=lr, eps=cfg.adam_eps)
    fused = FusedMLPTrainer(fused_net, nets_per_agent=2, kernels=lib, precision="fp32",
                            eps=cfg.adam_eps, batch_rows=_f32_rows(lib, path, M))
    # (3 inputs are not a standard size: the bmm path whatever the rows)
    assert fused.agent_steps == ("f32" if path == "f32" and I != 3 else None)
    for step in range(1, 6):
        mb = _ppo_rows(K, M, I, O, seed=step)
        want = _ppo_reference(ref, mb, cfg)
        raw = ref.grad_flat.clone()
        with torch.no_grad():
            per_agent_clip_(ref, K, cfg.max_grad_norm)
            opt.step(step=step)
        stats = fused.ppo_step(mb, a0=0, coef=kernel_coef(cfg), lr=lr,
                               max_norm=cfg.max_grad_norm, step=step).clone()
        np.testing.assert_allclose(stats.numpy(), want.numpy(), rtol=1e-5, atol=1e-6)
        assert _rel(fused_net.grad_flat, raw) < 1e-5
    assert (ref.flat - _net(2 * K, I, O, "tanh").flat).abs().max() > 1e-4
    torch.testing.assert_close(fused_net.flat, ref.flat, rtol=0, atol=1e-6)


@pytest.mark.parametrize("path", FP32_PATHS)
@pytest.mark.parametrize("td_loss", ["mse", "smooth_l1"])
@pytest.mark.parametrize("I,O", SIZES + [(4, 2)], ids=IDS + ["cartpole"])
def test_dqn_fp32_steps_match_autograd(lib: Kernels, I: int, O: int, td_loss: str,
                                       path: str) -> None:
    K, M, lr, gamma = 3, 128, 1e-3, 0.99
    ref, fused_net = _net(K, I, O, "relu"), _net(K, I, O, "relu")
    target = _net(K, I, O, "relu", seed=7)
    opt = StackedAdam(ref, lr=lr)
    rows = _f32_rows(lib, path, M)
    fused = FusedMLPTrainer(fused_net, nets_per_agent=1, kernels=lib, precision="fp32",
                            batch_rows=rows)
    fused_target = FusedMLPTrainer(target, nets_per_agent=1, kernels=lib, precision="fp32",
                                   batch_rows=rows)
    assert fused.agent_steps == ("f32" if path == "f32" else None)
    for step in range(1, 4):
        batch = _dqn_rows(K, M, I, O, seed=step)
        if td_loss == "smooth_l1":  # TD errors on both sides of beta = 1
            batch[..., 2 * I + 1] *= 3.0
        want = _dqn_reference(ref, target, batch, gamma, td_loss)
        raw = ref.grad_flat.clone()
        with torch.no_grad():
            per_agent_clip_(ref, K, 10.0)
            opt.step(step=step)
        stats = fused.dqn_step(batch, target=fused_target, a0=0, gamma=gamma,
                               beta=TD_LOSS_BETA[td_loss], lr=lr, max_norm=10.0,
                               step=step).clone()
        np.testing.assert_allclose(stats.numpy(), want.numpy(), rtol=1e-5, atol=1e-6)
        assert _rel(fused_net.grad_flat, raw) < 1e-5
    torch.testing.assert_close(fused_net.flat, ref.flat, rtol=0, atol=1e-6)


@pytest.mark.parametrize("I,O", SIZES, ids=IDS)
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_rollout_forward_matches_torch(lib: Kernels, I: int, O: int, precision: str) -> None:
    K, E = 3, 8
    net = _net(2 * K, I, O, "tanh")
    fused = FusedMLPTrainer(net, nets_per_agent=2, kernels=lib, precision=precision)
    x = torch.randn(K, E, I, generator=torch.Generator().manual_seed(3))
    out = fused.forward_small(x, torch.empty(2 * K, E, O))
    want = net.forward(x.unsqueeze(1).expand(K, 2, E, I).reshape(2 * K, E, I))
    tol = 1e-5 if precision == "fp32" else 2e-2
    assert _rel(out, want) < tol


def _bf16_and_amx_grads(lib: Kernels, I: int, O: int) -> dict[tuple[str, str], torch.Tensor]:
    """One PPO and one DQN step's gradients in fp32, bf16 around bmm, and on AMX if present."""
    K, M, cfg = 4, 128, PPOConfig()
    paths = [("fp32", None), ("bf16", None)] + ([("amx", M)] if lib.has_amx else [])
    grads = {}
    mb, batch = _ppo_rows(K, M, I, O, seed=1), _dqn_rows(K, M, I, O, seed=2)
    for name, rows in paths:
        precision = "fp32" if name == "fp32" else "bf16"
        net = _net(2 * K, I, O, "tanh")
        fused = FusedMLPTrainer(net, nets_per_agent=2, kernels=lib, precision=precision,
                                eps=cfg.adam_eps, batch_rows=rows)
        assert fused.amx == (name == "amx")
        fused.ppo_step(mb, a0=0, coef=kernel_coef(cfg), lr=2.5e-4, max_norm=1e9, step=1)
        grads["ppo", name] = net.grad_flat.clone()
        net, target = _net(K, I, O, "relu"), _net(K, I, O, "relu", seed=7)
        mk = lambda n: FusedMLPTrainer(n, nets_per_agent=1, kernels=lib, precision=precision,
                                       batch_rows=rows)
        fused, fused_target = mk(net), mk(target)
        fused.dqn_step(batch, target=fused_target, a0=0, gamma=0.99, lr=1e-3, max_norm=None,
                       step=1)
        grads["dqn", name] = net.grad_flat.clone()
    return grads


@pytest.mark.parametrize("I,O", SIZES, ids=IDS)
def test_bf16_and_amx_steps_are_close_to_fp32(lib: Kernels, I: int, O: int) -> None:
    grads = _bf16_and_amx_grads(lib, I, O)
    for (algo, name), g in grads.items():
        if name != "fp32":
            err = _rel(g, grads[algo, "fp32"])
            assert 1e-5 < err < (1e-2 if algo == "ppo" else 5e-2), (algo, name, err)


@pytest.mark.parametrize("path", ["amx", "f32"])
@pytest.mark.parametrize("I,O", SIZES, ids=IDS)
def test_agent_by_agent_whole_update_equals_its_steps(lib: Kernels, I: int, O: int,
                                                      path: str) -> None:
    if path == "amx" and not lib.has_amx:
        pytest.skip("this CPU (or kernel) has no AMX tiles")
    if path == "f32" and not lib.has_f32_fma:
        pytest.skip("the fp32 FMA microkernels are not built here (no AVX2/FMA)")
    cfg, K, M, n_mb = PPOConfig(), 3, 128, 3
    data = torch.cat([_ppo_rows(K, M, I, O, seed=i) for i in range(n_mb)], 1)
    nets = [_net(2 * K, I, O, "tanh") for _ in range(2)]
    precision = "bf16" if path == "amx" else "fp32"
    a, b = (FusedMLPTrainer(n, nets_per_agent=2, kernels=lib, precision=precision,
                            eps=cfg.adam_eps, batch_rows=M) for n in nets)
    assert a.agent_steps == b.agent_steps == path
    stats = a.ppo_update(data, a0=0, minibatches=n_mb, coef=kernel_coef(cfg), lr=2.5e-4,
                         max_norm=0.5, first_step=1)
    for i in range(n_mb):
        s = b.ppo_step(data[:, i * M:(i + 1) * M], a0=0, coef=kernel_coef(cfg), lr=2.5e-4,
                       max_norm=0.5, step=i + 1)
        # the same arithmetic; the loss statistics' sums are compiled into each entry point
        # on its own, so fast-math may order them differently there (an ulp)
        torch.testing.assert_close(stats[:, i], s, rtol=0, atol=0 if path == "amx" else 2e-7)
    assert torch.equal(nets[0].flat, nets[1].flat)


# --- the fused rollout on MountainCar and Acrobot ------------------------------------------------
ENVS = [(BatchedMountainCar, 2), (BatchedAcrobot, 6)]


def _torch_ppo_actions(logits: torch.Tensor, logit_u: torch.Tensor) -> torch.Tensor:
    """TorchPPO.rollout's sampling with more than two actions: the inverse CDF at sigmoid(u)."""
    cdf = torch.softmax(logits, -1).cumsum(-1)
    return (cdf < torch.sigmoid(logit_u).unsqueeze(-1)).sum(-1).clamp_(max=logits.shape[-1] - 1)


@pytest.mark.parametrize("Env,D", ENVS, ids=IDS)
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_fused_rollout_matches_the_env_step(lib: Kernels, Env: type, D: int, algo: str) -> None:
    # short episodes (truncation, autoreset) and every third env started next to its goal
    # (termination in the first step)
    K, E, T, O = 3, 5, 240, 3
    npa = 2 if algo == "ppo" else 1
    net = _net(npa * K, D, O, "tanh" if algo == "ppo" else "relu", seed=1)
    net.flat.mul_(2.0)
    fused = FusedMLPTrainer(net, nets_per_agent=npa, kernels=lib, precision="fp32")
    g = torch.Generator().manual_seed(5)
    mine, ref = Env(K * E, max_episode_steps=70), Env(K * E, max_episode_steps=70)
    n0 = torch.rand(K * E, Env.NOISE_DIM, generator=g, dtype=torch.float64)
    mine.reset_states(n0)
    ref.reset_states(n0)
    near_goal = torch.tensor([0.49, 0.05] if Env is BatchedMountainCar else [3.0, 0.0, 0.0, 0.0],
                             dtype=torch.float64)
    start = mine.state.clone()
    start[::3] = near_goal
    mine.state, ref.state = start, start
    obs, ref_obs = mine.observations().view(K, E, D), ref.observations().view(K, E, D)
    buf = RolloutBuffers(T, K, E, logits=algo == "ppo", obs_dim=D, n_actions=O)
    rewards = torch.empty(T, K * E)
    noise = torch.rand(T, K * E, Env.NOISE_DIM, generator=g, dtype=torch.float64)
    if algo == "ppo":
        u = torch.logit(torch.rand(T, K, E, generator=g))
        dqn = {}
    else:
        u = torch.rand(T, K, E, generator=g)
        dqn = {"rand_a": torch.randint(0, O, (T, K, E), generator=g, dtype=torch.uint8),
               "eps": torch.linspace(1.0, 0.0, T)}
    half = T // 2  # two calls: the rollout continues where the last one stopped
    obs = fused.rollout(mine, obs, steps=half, u=u[:half], noise=noise[:half], out=buf,
                        rewards=rewards, **{k: v[:half] for k, v in dqn.items()})
    obs = fused.rollout(mine, obs, steps=T - half, u=u[half:], noise=noise[half:], out=buf,
                        start=half, rewards=rewards, **{k: v[half:] for k, v in dqn.items()})
    assert buf.actions.dtype == torch.int64  # as RolloutBuffers keeps them for 3 actions
    nets = slice(0, None, npa)
    for t in range(T):
        # Acrobot: a reset observation's cos/sin are rounded through float64 in C (one ulp)
        torch.testing.assert_close(buf.xs[t], ref_obs, rtol=0,
                                   atol=0 if Env is BatchedMountainCar else 1.2e-7)
        q = net.forward(buf.xs[t].repeat_interleave(npa, 0))[nets]     # (K, E, O)
        if algo == "ppo":
            torch.testing.assert_close(buf.logits[t], q, rtol=1e-5, atol=1e-5)
            want = _torch_ppo_actions(buf.logits[t], u[t])
        else:
            greedy = q.argmax(-1)
            want = torch.where(u[t] < dqn["eps"][t], dqn["rand_a"][t].long(), greedy)
        assert torch.equal(buf.actions[t], want), t
        res = ref.step(buf.actions[t].view(-1), reset_noise=noise[t])
        assert torch.equal(res.reward, rewards[t])
        assert torch.equal(res.terminated, buf.terminated[t])
        assert torch.equal(res.truncated, buf.truncated[t])
        assert torch.equal(res.episode_length, buf.lengths[t])
        assert torch.equal(res.final_obs, buf.final_obs[t])
        ref_obs = res.obs.view(K, E, D)
    assert torch.equal(mine.state, ref.state) and torch.equal(mine.elapsed, ref.elapsed)
    torch.testing.assert_close(obs, ref_obs, rtol=0, atol=1.2e-7)
    assert int(buf.truncated.sum()) > 0 and int(buf.terminated.sum()) >= K * E // 3
    assert len(buf.actions.unique()) == O


def test_rollout_refuses_a_net_of_the_wrong_size(lib: Kernels) -> None:
    net = _net(2, 4, 3, "tanh")
    fused = FusedMLPTrainer(net, nets_per_agent=2, kernels=lib, precision="fp32")
    env = BatchedMountainCar(2)
    obs = env.reset_states(torch.zeros(2, 1, dtype=torch.float64)).view(1, 2, 2)
    buf = RolloutBuffers(1, 1, 2, logits=True, obs_dim=2, n_actions=3)
    with pytest.raises(ValueError, match="4 inputs, the env 2"):
        fused.rollout(env, obs, steps=1, u=torch.zeros(1, 1, 2),
                      noise=torch.zeros(1, 2, 1, dtype=torch.float64), out=buf)


@pytest.mark.parametrize("Env,D", ENVS, ids=IDS)
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_fused_greedy_rollout_matches_the_torch_one(lib: Kernels, Env: type, D: int,
                                                    algo: str) -> None:
    from symreward.rl.evaluation import greedy_policy, greedy_rollout

    K, n = 3, 4
    npa = 2 if algo == "ppo" else 1
    net = _net(npa * K, D, 3, "tanh" if algo == "ppo" else "relu", seed=2)
    net.flat.mul_(2.0)
    fused = FusedMLPTrainer(net, nets_per_agent=npa, kernels=lib, precision="fp32")
    noise = torch.rand(K, n, Env.NOISE_DIM, generator=torch.Generator().manual_seed(8),
                       dtype=torch.float64)
    start = noise.clone()
    start.view(-1, Env.NOISE_DIM)[::3] = 0.5  # some start states the policies get out of soon
    got = fused.greedy_rollout(Env(K * n, max_episode_steps=90), start, chunk=16)
    want = greedy_rollout(greedy_policy(net, first=0, step=npa), Env(K * n, max_episode_steps=90),
                          start)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
