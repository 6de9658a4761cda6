"""Environments as data (issue 13): the specs, the languages they give, keys and fingerprints
per environment, and CartPole's values pinned as they were before specs existed."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from symreward.canonical import canonical_key, evaluation_fingerprint, probe_states
from symreward.config import load_config
from symreward.envs import ENV_SPECS, env_spec, resolve_env
from symreward.expr import MANUAL_SHAPING, ExprError, gp_pset, parse_expr


# -- CartPole pinned (values computed on the code before EnvSpec) ------------------------------

def test_cartpole_keys_pinned() -> None:
    assert canonical_key(parse_expr(MANUAL_SHAPING, gp_pset("signed"))) == \
        "sem1:b5136573418cc638bbf5bd4a02077b38"
    assert canonical_key(parse_expr("add(x, mul(omega, 0.5))", gp_pset("signed"))) == \
        "sem1:f2821fff72fb865f50c2bfe84254747d"
    assert canonical_key(parse_expr("adiv(theta, v)", gp_pset("thesis")), division="thesis") == \
        "sem1-adiv:41edb33f5bb25202c508a9a36be608b2"
    assert hashlib.sha256(probe_states(4).tobytes()).hexdigest()[:16] == "a9271fffb1e912d6"


@pytest.mark.parametrize("args, env, expected", [
    ({}, "CartPole", "b81de22abc5cb2dd7270c3803c62dd46"),
    ({"options": {"training.algo": "dqn"}}, "CartPole", "7dacee0a70aa49125ecc61df13d5b121"),
    ({"overrides": ["search.division=thesis"]}, "CartPole", "cb6265413df73c02ec65f4c279971bd6"),
    ({"quick": True, "options": {"env": "HighGravity"}}, "HighGravity",
     "43f4f3a73b42408efba2f10bc825ea67"),
])
def test_cartpole_fingerprints_pinned(args: dict, env: str, expected: str) -> None:
    assert evaluation_fingerprint(load_config(**args), env_variant=env) == expected


def test_cartpole_pset_unchanged() -> None:
    from symreward.expr import default_pset, reading_pset
    from symreward.expr.pset import pset_primitives

    assert default_pset().arguments == ["x", "v", "theta", "omega"]
    assert reading_pset(True).arguments == ["x", "v", "theta", "omega", "action"]
    assert pset_primitives(gp_pset("thesis")) == ("add", "sub", "mul", "adiv", "pow", "neg", "abs")


# -- the specs --------------------------------------------------------------------------------

def test_cartpole_spec_reproduces_todays_constants() -> None:
    from symreward.canonical import PROBE_HIGH, PROBE_LOW
    from symreward.config import FitnessConfig
    from symreward.convergence import MAX_EPISODE_LENGTH, SOLVED_LENGTH
    from symreward.envs import VARIANTS
    from symreward.envs.cartpole import MAX_EPISODE_STEPS
    from symreward.expr import CARTPOLE_VARIABLES

    spec = env_spec("CartPole-v1")
    assert spec is env_spec("HighGravity") is env_spec("symreward/CartPole-ShortPole-v1")
    assert spec.variables == CARTPOLE_VARIABLES
    assert (spec.probe_low, spec.probe_high) == (PROBE_LOW, PROBE_HIGH)
    assert (spec.obs_low, spec.obs_high) == (FitnessConfig().domain_low, FitnessConfig().domain_high)
    assert spec.threshold == SOLVED_LENGTH == 475.0 and spec.measure == "length"
    assert spec.episode_limit == MAX_EPISODE_LENGTH == MAX_EPISODE_STEPS
    assert spec.manual_shaping == MANUAL_SHAPING
    assert spec.variants == tuple(VARIANTS) and spec.num_actions == 2 and spec.obs_dim == 4
    assert dict(spec.training_layer) == {}


@pytest.mark.parametrize("name, module, cls, threshold, variables", [
    ("MountainCar-v0", "symreward.envs.mountaincar", "BatchedMountainCar", -110.0,
     ("position", "velocity")),
    ("Acrobot-v1", "symreward.envs.acrobot", "BatchedAcrobot", -100.0,
     ("cos1", "sin1", "cos2", "sin2", "omega1", "omega2")),
])
def test_sparse_specs_match_their_envs(name: str, module: str, cls: str, threshold: float,
                                       variables: tuple[str, ...]) -> None:
    import importlib

    mod = importlib.import_module(module)
    env_cls = getattr(mod, cls)
    spec = ENV_SPECS[name]
    assert spec.gym_id == name and spec.variables == variables
    assert spec.threshold == threshold and spec.measure == "return"
    assert spec.obs_dim == env_cls.OBS_DIM and spec.noise_dim == env_cls.NOISE_DIM
    assert spec.num_actions == env_cls.NUM_ACTIONS == 3
    assert spec.episode_limit == mod.MAX_EPISODE_STEPS
    assert spec.worst_return == -spec.episode_limit
    assert resolve_env(name)[0] == name and resolve_env(name.split("-")[0].lower())[0] == name
    assert spec.variants == () and spec.training_layer and "Zoo" in spec.training_source


@pytest.mark.parametrize("name", ["MountainCar-v0", "Acrobot-v1"])
def test_spec_reward_is_the_envs_reward(name: str) -> None:
    import torch

    spec = ENV_SPECS[name]
    env = spec.make_env([spec.make_params()] * 8)
    env.reset_states(torch.rand(8, spec.noise_dim, dtype=torch.float64))
    terminated = torch.tensor([True, False] * 4)
    assert torch.equal(spec.reward(terminated), env._reward(terminated))


def test_manual_baselines() -> None:
    from symreward.expr import evaluate_numpy
    from symreward.expr.pset import gp_pset

    rng = np.random.default_rng(0)
    t1, t2 = rng.uniform(-np.pi, np.pi, (2, 500))
    states = np.stack([np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2),
                       rng.normal(size=500), rng.normal(size=500)], 1)
    acrobot = ENV_SPECS["Acrobot-v1"]
    tree = parse_expr(acrobot.manual_shaping, gp_pset(env=acrobot))
    height = -np.cos(t1) - np.cos(t1 + t2)
    np.testing.assert_allclose(evaluate_numpy(tree, states, pset=gp_pset(env=acrobot)),
                               (height + 2) / 4, atol=1e-12)
    mc = ENV_SPECS["MountainCar-v0"]
    pos, vel = rng.uniform(-1.2, 0.6, 500), rng.uniform(-0.07, 0.07, 500)
    tree = parse_expr(mc.manual_shaping, env=mc)
    f = evaluate_numpy(tree, np.stack([pos, vel], 1), pset=gp_pset(env=mc))
    np.testing.assert_allclose(f, ((vel / 0.07) ** 2 + (pos + 1.2) / 1.8) / 2, atol=1e-12)
    assert f.min() >= 0.0 and f.max() <= 1.0
    for spec in ENV_SPECS.values():
        assert spec.manual_source


def test_unknown_env_did_you_mean() -> None:
    with pytest.raises(ValueError, match=r"did you mean 'MountainCar-v0'\?.*known variants"):
        env_spec("MountainCar-v1")
    with pytest.raises(ValueError, match=r"did you mean 'Acrobot-v1'\?"):
        resolve_env("Acrobt-v1")


# -- the language -----------------------------------------------------------------------------

def test_parse_error_names_the_envs_variables() -> None:
    with pytest.raises(ExprError, match=r"unknown name 'theta'.*variables \(of MountainCar-v0\): "
                                        r"position, velocity;"):
        parse_expr("theta + 1", env=env_spec("MountainCar-v0"))
    with pytest.raises(ExprError, match=r"variables \(of Acrobot-v1\): cos1, sin1, cos2, sin2, "
                                        r"omega1, omega2"):
        parse_expr("position", gp_pset(env=env_spec("Acrobot-v1")))
    with pytest.raises(ExprError, match=r"unknown name 'position'.*variables: x, v, theta, omega"):
        parse_expr("position")
    assert str(parse_expr("velocity * 2", env=env_spec("MountainCar-v0"))) == "mul(velocity, 2)"


def test_the_language_takes_a_spec_never_a_name() -> None:
    """The expression language sits below the environments: it reads an environment's
    variables from its spec, and refuses a name it would have to resolve."""
    from symreward.envs.spec import env_name, manual_shaping
    from symreward.expr.pset import reading_pset

    for call in (lambda: gp_pset("signed", "MountainCar-v0"),
                 lambda: reading_pset(env="MountainCar-v0"),
                 lambda: parse_expr("velocity", env="MountainCar-v0")):
        with pytest.raises(TypeError, match=r"env_spec\('MountainCar-v0'\)"):
            call()
    assert gp_pset("thesis", env=env_spec("HighGravity")) is gp_pset("thesis")  # CartPole's set
    assert env_name("HighGravity") == "CartPole" and env_name(None) == "CartPole"
    assert env_name(ENV_SPECS["Acrobot-v1"]) == "Acrobot-v1"
    assert manual_shaping() == MANUAL_SHAPING
    assert manual_shaping("MountainCar") == ENV_SPECS["MountainCar-v0"].manual_shaping


def test_division_option_kept_for_other_envs() -> None:
    from symreward.expr.pset import pset_primitives

    assert "adiv" in pset_primitives(gp_pset("thesis", env=ENV_SPECS["Acrobot-v1"]))
    assert "adiv" not in pset_primitives(gp_pset("signed", env=ENV_SPECS["Acrobot-v1"]))
    tree = parse_expr("adiv(position, velocity)", gp_pset("thesis", env=ENV_SPECS["MountainCar-v0"]))
    assert canonical_key(tree, division="thesis", env="MountainCar-v0").startswith(
        "sem1-adiv@MountainCar-v0:")


def test_keys_and_fingerprints_differ_across_envs() -> None:
    const = {name: canonical_key(parse_expr("add(0.25, 0.5)", env=None if name == "CartPole"
                                            else ENV_SPECS[name]), env=name) for name in ENV_SPECS}
    assert const["CartPole"] == canonical_key(parse_expr("add(0.25, 0.5)"))  # CartPole as before
    assert len(set(const.values())) == 3
    assert const["MountainCar-v0"].startswith("sem1@MountainCar-v0:")
    prints = {name: evaluation_fingerprint(load_config(options={"env": name}), env_variant=name)
              for name in ENV_SPECS}
    assert len(set(prints.values())) == 3
    assert probe_states(env="Acrobot-v1").shape == (256, 6)


# -- config and store -------------------------------------------------------------------------

def test_env_layer_applied_after_defaults_and_recorded() -> None:
    from symreward.config import ConfigError, from_dict, to_dict, with_legacy_values

    cfg = load_config(options={"env": "Acrobot-v1"}, overrides=["training.ppo.num_steps=32"])
    assert cfg.training.ppo.num_envs == 16 and cfg.training.ppo.num_steps == 32  # --set wins
    assert cfg.training.ppo.gae_lambda == 0.94 and cfg.training.dqn.hidden == (256, 256)
    assert cfg.fitness.domain_low == ENV_SPECS["Acrobot-v1"].obs_low
    stored = to_dict(cfg)
    assert stored["env_spec"]["id"] == "Acrobot-v1" and stored["env_spec"]["actions"] == 3
    assert from_dict(stored) == cfg
    stored["env_spec"]["threshold"] = 0.0
    with pytest.raises(ConfigError, match="env_spec"):
        from_dict(stored)
    with pytest.raises(ConfigError, match="env_spec"):
        load_config(overrides=["env_spec.actions=5"])
    # CartPole's layer is empty; a stored config from before specs reads as CartPole
    assert load_config(options={"env": "CartPole"}) == load_config()
    old = to_dict(load_config())
    del old["env_spec"]
    assert with_legacy_values(old) == to_dict(load_config())
    with pytest.raises(ConfigError, match=r"fitness.domain_low.*2 bounds \(position, velocity\)"):
        load_config(options={"env": "MountainCar-v0"}, overrides=["fitness.domain_low=[0,0,0,0]"])


# -- training ---------------------------------------------------------------------------------

def test_ppo_grads_with_three_actions_match_autograd() -> None:
    import torch

    from symreward.hyperparams import build_rl_config
    from symreward.rl.network import StackedMLP
    from symreward.rl.ppo import build_ppo_net, ppo_minibatch_grads

    cfg = build_rl_config("ppo", load_config(options={"env": "MountainCar-v0"}).training.ppo,
                          total_timesteps=256)
    cfg_ent = dataclasses.replace(cfg, ent_coef=0.05)
    net = build_ppo_net([3, 4], cfg_ent, device=torch.device("cpu"), obs_dim=2, n_actions=3)
    torch.nn.init.normal_(net.flat, std=0.3)
    g = torch.Generator().manual_seed(0)
    K, M = 2, 16
    x = torch.randn(K, M, 2, generator=g)
    a = torch.randint(0, 3, (K, M), generator=g).float()
    mb = torch.cat((x, a.unsqueeze(-1), torch.randn(K, M, 4, generator=g) * 0.3), -1)
    net.grad_flat.zero_()
    loss, _, _ = ppo_minibatch_grads(net, mb, cfg_ent)
    ours = [g.clone() for g in net.grads]

    params = [p.clone().requires_grad_(True) for p in net.params]
    ws, bs = params[0::2], params[1::2]
    x2 = x.unsqueeze(1).expand(K, 2, M, 2).reshape(2 * K, M, 2)
    h = x2
    for i, (w, b) in enumerate(zip(ws, bs)):
        h = torch.baddbmm(b, h, w)
        if i < len(ws) - 1:
            h = torch.tanh(h)
    o = h.view(K, 2, M, 3)
    logp_all = torch.log_softmax(o[:, 0], -1)
    new_logp = logp_all.gather(-1, a.long().unsqueeze(-1)).squeeze(-1)
    entropy = -(logp_all.exp() * logp_all).sum(-1)
    old_logp, adv, ret, old_v = mb[..., 3], mb[..., 4], mb[..., 5], mb[..., 6]
    adv = (adv - adv.mean(1, keepdim=True)) / (adv.std(1, keepdim=True) + 1e-8)
    ratio = torch.exp(new_logp - old_logp)
    c = cfg_ent.clip_coef
    pg = torch.maximum(-adv * ratio, -adv * ratio.clamp(1 - c, 1 + c)).mean(1)
    v = o[:, 1, :, 0]
    if cfg_ent.clip_vloss:
        v_clip = old_v + (v - old_v).clamp(-c, c)
        v_loss = 0.5 * torch.maximum((v - ret) ** 2, (v_clip - ret) ** 2).mean(1)
    else:
        v_loss = 0.5 * ((v - ret) ** 2).mean(1)
    total = (pg - cfg_ent.ent_coef * entropy.mean(1) + cfg_ent.vf_coef * v_loss)
    torch.testing.assert_close(total, loss)
    total.sum().backward()
    assert isinstance(net, StackedMLP)
    for mine, p in zip(ours, params):
        torch.testing.assert_close(mine, p.grad, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
@pytest.mark.parametrize("name", ["MountainCar-v0", "Acrobot-v1"])
def test_training_measures_the_return(algo: str, name: str) -> None:
    from symreward.hyperparams import build_rl_config
    from symreward.rl import AgentSpec, Shaping, train_population
    from symreward.rl.fused import describe_implementation

    spec = ENV_SPECS[name]
    small = ([f"training.ppo.{k}={v}" for k, v in
              (("num_envs", 2), ("num_steps", 256), ("num_minibatches", 4))] if algo == "ppo"
             else ["training.dqn.learning_starts=100"])
    hyper = getattr(load_config(options={"env": name, "training.algo": algo},
                                overrides=[f"training.{algo}.hidden=[16,16]", *small]).training, algo)
    rl = build_rl_config(algo, hyper, total_timesteps=2048 if algo == "ppo" else 1100)
    tree = parse_expr(spec.manual_shaping, env=spec)
    res = train_population(algo, [AgentSpec(0, env=spec.make_params()),
                                  AgentSpec(1, Shaping(tree), env=spec.make_params())], config=rl)
    for r in res:
        assert r.measure == "return" and r.threshold == spec.threshold
        assert r.episode_lengths.size >= 2
        assert np.all(r.episode_returns <= 0) and np.all(r.episode_returns >= -spec.episode_limit)
        if name == "MountainCar-v0":  # -1 on every step
            np.testing.assert_array_equal(r.episode_returns, -r.episode_lengths)
    assert res[1].shaping_mean is not None and res[1].shaping_mean > 0
    from symreward.native import kernels

    if kernels() is not None:  # the fused kernels step these envs too (issue 13, part 2)
        assert describe_implementation("cpu", env=name)["kernels"] == "fused C"


def test_learning_curve_starts_at_the_worst_return() -> None:
    from symreward.fitness import learning_curve

    c = learning_curve(np.array([300, 700]), np.array([-200.0, -150.0]), phase_steps=256,
                       n_phases=3, initial=-200.0, measure="return")
    np.testing.assert_array_equal(c.mean_length, [-200.0, -200.0, -150.0])
    assert c.to_json_dict() == {"steps": [256, 512, 768], "mean_return": [-200.0, -200.0, -150.0]}


def test_success_threshold() -> None:
    from symreward.convergence import success_threshold

    assert success_threshold() == ("length", 475.0) == success_threshold("HighGravity")
    assert success_threshold("MountainCar-v0") == ("return", -110.0)
    assert success_threshold("Acrobot-v1") == ("return", -100.0)


def test_specs_are_frozen_and_hashable() -> None:
    spec = ENV_SPECS["MountainCar-v0"]
    assert len({hash(s) for s in ENV_SPECS.values()}) == 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.threshold = 0.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        spec.training_layer["training.ppo.num_envs"] = 1  # type: ignore[index]
