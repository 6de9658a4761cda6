"""Hand-written backward passes against autograd; per-agent gradient clipping; Adam."""

from __future__ import annotations

import math

import pytest
import torch

from symreward.rl.config import DQNConfig, PPOConfig
from symreward.rl.dqn import build_q_net, dqn_train_grads
from symreward.rl.network import StackedAdam, StackedMLP, per_agent_clip_
from symreward.rl.ppo import build_ppo_net, ppo_minibatch_grads


def _views(net: StackedMLP, flat: torch.Tensor) -> list[torch.Tensor]:
    out, off = [], 0
    for s in net.shapes:
        n = s[0] * s[1] * s[2]
        out.append(flat[off:off + n].view(s))
        off += n
    return out


def _mlp(v: list[torch.Tensor], x: torch.Tensor, act) -> torch.Tensor:
    h = x
    for i in range(0, len(v) - 2, 2):
        h = act(torch.baddbmm(v[i + 1], h, v[i]))
    return torch.baddbmm(v[-1], h, v[-2])


@pytest.mark.parametrize("hidden", [(64, 64), (16, 8, 8)])
def test_ppo_manual_gradient_matches_autograd(hidden: tuple[int, ...]) -> None:
    torch.manual_seed(0)
    cfg = PPOConfig(hidden=hidden)
    K, M = 3, 32
    net = build_ppo_net([0, 1, 2], cfg, device=torch.device("cpu"))
    net.flat.add_(0.05 * torch.randn_like(net.flat))  # ratios away from 1, some clipped
    mb = torch.randn(K, M, 9)
    mb[..., 4] = (torch.rand(K, M) < 0.5).float()
    mb[..., 5] = -0.7 + 0.3 * torch.randn(K, M)
    loss, v_loss, ent = ppo_minibatch_grads(net, mb, cfg)
    p = net.flat.clone().requires_grad_(True)
    v = _views(net, p)
    x, a, old_lp, adv, ret, old_v = (mb[..., :4], mb[..., 4], mb[..., 5], mb[..., 6], mb[..., 7], mb[..., 8])
    adv = (adv - adv.mean(1, keepdim=True)) / (adv.std(1, keepdim=True) + 1e-8)
    out = _mlp(v, x.unsqueeze(1).expand(K, 2, M, 4).reshape(2 * K, M, 4), torch.tanh).view(K, 2, M, 2)
    lp = torch.log_softmax(out[:, 0], -1)
    new_lp = lp.gather(-1, a.long().unsqueeze(-1)).squeeze(-1)
    entropy = -(lp.exp() * lp).sum(-1)
    r = (new_lp - old_lp).exp()
    c = cfg.clip_coef
    pg = torch.max(-adv * r, -adv * r.clamp(1 - c, 1 + c)).mean(1)
    val = out[:, 1, :, 0]
    vc = old_v + (val - old_v).clamp(-c, c)
    vl = 0.5 * torch.max((val - ret) ** 2, (vc - ret) ** 2).mean(1)
    ref = pg - cfg.ent_coef * entropy.mean(1) + cfg.vf_coef * vl
    ref.sum().backward()
    torch.testing.assert_close(loss, ref.detach(), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(v_loss, vl.detach(), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(ent, entropy.mean(1).detach(), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(net.grad_flat, p.grad, atol=1e-6, rtol=1e-4)


def test_dqn_manual_gradient_matches_autograd() -> None:
    torch.manual_seed(1)
    cfg = DQNConfig()
    K, N = 2, 64
    q = build_q_net([3, 4], cfg, device=torch.device("cpu"))
    tgt = build_q_net([5, 6], cfg, device=torch.device("cpu"))
    batch = torch.randn(K, N, 11)
    batch[..., 8] = (torch.rand(K, N) < 0.5).float()
    batch[..., 10] = (torch.rand(K, N) < 0.2).float()
    loss, q_mean = dqn_train_grads(q, tgt, batch, cfg.gamma)
    p = q.flat.clone().requires_grad_(True)
    out = _mlp(_views(q, p), batch[..., :4], torch.relu)
    with torch.no_grad():
        t = _mlp(_views(tgt, tgt.flat), batch[..., 4:8], torch.relu).amax(-1)
    target = batch[..., 9] + cfg.gamma * t * (1 - batch[..., 10])
    qa = out.gather(-1, batch[..., 8].long().unsqueeze(-1)).squeeze(-1)
    ref = ((qa - target) ** 2).mean(1)
    ref.sum().backward()
    torch.testing.assert_close(loss, ref.detach(), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(q_mean, qa.mean(1).detach())
    torch.testing.assert_close(q.grad_flat, p.grad, atol=1e-6, rtol=1e-4)


def test_per_agent_clipping_differs_from_global_clipping() -> None:
    net = StackedMLP(2, (4, 8, 8, 2))
    torch.manual_seed(0)
    net.grad_flat.copy_(torch.randn_like(net.grad_flat) * 0.01)
    for g in net.grads:
        g[1].mul_(1000.0)  # agent 1: huge gradient, agent 0: small
    before = [g.clone() for g in net.grads]
    per_agent = [g.clone() for g in before]
    norms = per_agent_clip_(net, 2, 0.5)
    # agent 0 below the limit: untouched; agent 1 scaled to norm 0.5
    for g, b in zip(net.grads, before):
        torch.testing.assert_close(g[0], b[0])
    agent1 = torch.cat([g[1].flatten() for g in net.grads])
    assert math.isclose(float(agent1.norm()), 0.5, rel_tol=1e-4)
    expected = torch.cat([b[1].flatten() for b in before]).norm()
    assert math.isclose(float(norms[1]), float(expected), rel_tol=1e-5)
    # torch's (global) clip_grad_norm_ would also shrink agent 0
    ts = [torch.nn.Parameter(b.clone()) for b in per_agent]
    for t in ts:
        t.grad = t.detach().clone()
    torch.nn.utils.clip_grad_norm_(ts, 0.5)
    assert float(ts[0].grad[0].norm()) < 0.5 * float(before[0][0].norm())
    # per agent equals clip_grad_norm_ applied to that agent alone
    alone = [torch.nn.Parameter(b[1].clone()) for b in before]
    for t in alone:
        t.grad = t.detach().clone()
    torch.nn.utils.clip_grad_norm_(alone, 0.5)
    for g, t in zip(net.grads, alone):
        torch.testing.assert_close(g[1], t.grad)


def test_stacked_adam_matches_torch_adam_per_net() -> None:
    torch.manual_seed(0)
    net = StackedMLP(3, (4, 8, 8, 2))
    net.flat.copy_(torch.randn_like(net.flat))
    opt = StackedAdam(net, lr=1e-2, eps=1e-5)
    ref_params = [torch.nn.Parameter(p[1].clone()) for p in net.params]
    ref = torch.optim.Adam(ref_params, lr=1e-2, eps=1e-5)
    sub = net.subset(1, 2)
    for step in range(1, 6):
        grads = [torch.randn_like(p) for p in net.params]
        for g, dst in zip(grads, net.grads):
            dst.copy_(g)
        opt.step(sub, step=step)
        for rp, g in zip(ref_params, grads):
            rp.grad = g[1].clone()
        ref.step()
    for p, rp in zip(net.params, ref_params):
        torch.testing.assert_close(p[1], rp.detach(), atol=1e-6, rtol=1e-5)


def test_ppo_init_is_cleanrl_orthogonal() -> None:
    net = build_ppo_net([0], PPOConfig(), device=torch.device("cpu"))
    w0 = net.params[0][0]  # actor first layer (4, 64): orthogonal rows scaled by sqrt(2)
    torch.testing.assert_close(w0 @ w0.T, 2.0 * torch.eye(4), atol=1e-5, rtol=0)
    actor_head, critic_head = net.params[4][0], net.params[4][1]
    assert math.isclose(float(actor_head.norm(dim=0)[0]), 0.01, rel_tol=1e-4)
    assert math.isclose(float(critic_head[:, 0].norm()), 1.0, rel_tol=1e-4)
    assert torch.all(critic_head[:, 1] == 0)  # padding column
    assert all(torch.all(b == 0) for b in net.params[1::2])
