"""VecNormalize as SB3 does it (issue 24, section 1): ``training.ppo.normalize_obs`` /
``normalize_reward``.

* the statistics and the normalised values against SB3's formulas on a hand-made stream of
  observations, rewards and episode ends (mean, var, count, clipping, return scaling), and
  against SB3's own ``VecNormalize`` where stable-baselines3 is installed;
* the torch and the fused implementations train alike with it on (as the fused-vs-torch tests
  of tests/test_rl_fused.py and tests/test_rl_classic_fused.py check without it), and an agent
  trained in a population equals the agent trained alone;
* the periodic greedy evaluation reads the training statistics of its moment and changes
  nothing; the shaping expression reads the raw observations;
* off by default: no new metrics, no change to the config's stored shape or fingerprint.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from symreward.canonical import evaluation_fingerprint
from symreward.config import load_config, with_legacy_values
from symreward.envs.spec import ENV_SPECS
from symreward.expr import parse_expr
from symreward.hyperparams import config_to_dict
from symreward.native import kernels
from symreward.rl import AgentSpec, PPOConfig, Shaping
from symreward.rl import ppo as ppo_module
from symreward.rl.config import EvalConfig
from symreward.rl.evaluation import eval_reset_noise, greedy_policy, greedy_rollout
from symreward.rl.fused import RolloutBuffers
from symreward.rl.normalize import Normalizer, RunningMeanStd
from symreward.rl.ppo import _rollout_randomness, build_ppo_net, train_ppo
from symreward.rl.ppo_impl import AgentStepPPO, FusedPPO, TorchPPO, make_ppo_impl
from symreward.rl.rng import AgentStreams
from symreward.rl.shaping import PopulationShaping

needs_kernels = pytest.mark.skipif(kernels() is None, reason="fused kernels not built here")
ENVS = ["CartPole", "MountainCar-v0", "Acrobot-v1"]
GAMMA = 0.99


# --- SB3's formulas, written out (stable_baselines3/common/running_mean_std.py and
# vec_env/vec_normalize.py, SB3 2.7.0 = DLR-RM/stable-baselines3 e05d2dbe, 2.9.0a4, in these) ---
class _Rms:
    def __init__(self, shape: tuple[int, ...] = ()) -> None:
        self.mean, self.var, self.count = np.zeros(shape), np.ones(shape), 1e-4

    def update(self, arr: np.ndarray) -> None:
        m, v, n = np.mean(arr, axis=0), np.var(arr, axis=0), arr.shape[0]
        delta, tot = m - self.mean, self.count + n
        self.mean = self.mean + delta * n / tot
        m2 = self.var * self.count + v * n + np.square(delta) * self.count * n / (self.count + n)
        self.var = m2 / (self.count + n)
        self.count = n + self.count


def _sb3_formulas(obs: np.ndarray, rewards: np.ndarray, dones: np.ndarray, *, dtype=np.float32
                  ) -> tuple[np.ndarray, np.ndarray, list[tuple[_Rms, _Rms]]]:
    """One VecNormalize per agent over its E envs: obs (T + 1, K, E, D) (row 0 the reset's),
    rewards and dones (T, K, E). Returns the normalised observations, rewards and each agent's
    (obs, return) statistics. ``dtype``: what the batch moments are taken in (SB3: the
    observation's float32; float64 is this package's documented choice)."""
    T, K = rewards.shape[0], rewards.shape[1]
    n_obs = np.empty(obs.shape, np.float32)
    n_rew = np.empty(rewards.shape, np.float32)
    stats = []
    for k in range(K):
        o_rms, r_rms, ret = _Rms(obs.shape[-1:]), _Rms(), np.zeros(obs.shape[2])

        def norm(x: np.ndarray) -> np.ndarray:
            return np.clip((x - o_rms.mean) / np.sqrt(o_rms.var + 1e-8), -10, 10).astype(np.float32)

        o_rms.update(obs[0, k].astype(dtype))  # reset()
        n_obs[0, k] = norm(obs[0, k])
        for t in range(T):                     # step_wait()
            o_rms.update(obs[t + 1, k].astype(dtype))
            n_obs[t + 1, k] = norm(obs[t + 1, k])
            ret = ret * GAMMA + rewards[t, k]
            r_rms.update(ret)
            n_rew[t, k] = np.clip(rewards[t, k] / np.sqrt(r_rms.var + 1e-8), -10, 10)
            ret[dones[t, k]] = 0
        stats.append((o_rms, r_rms))
    return n_obs, n_rew, stats


def _stream(T: int = 60, K: int = 2, E: int = 3, D: int = 2, seed: int = 0):
    """Observations near a constant with an outlier late (clipped at +-10), rewards of about 1
    with one very large one (clipped), and episode ends that reset the returns."""
    rng = np.random.default_rng(seed)
    noise = 0.01 * rng.standard_normal((T + 1, K, E, D))
    obs = (np.array([0.5, -2.0])[:D] + noise).astype(np.float32)
    obs[T - 2, 0, 1, 0] = 5.0
    obs[T, 1, 2, 1] = -7.0
    rewards = (1.0 + 0.1 * rng.standard_normal((T, K, E))).astype(np.float32)
    rewards[T // 2, 1, 0] = 1e4
    rewards[T // 3, 0, 2] = -1e4
    dones = rng.random((T, K, E)) < 0.05
    return obs, rewards, dones


def _ours(obs: np.ndarray, rewards: np.ndarray, dones: np.ndarray):
    T, K, E, D = rewards.shape[0], obs.shape[1], obs.shape[2], obs.shape[3]
    norm = Normalizer(K, E, D, obs=True, reward=True, gamma=GAMMA)
    o = torch.from_numpy(obs)
    out = torch.empty(o.shape)
    norm.observe(o[0])
    out[0] = norm.normalize_obs(o[0])
    for t in range(T):
        norm.observe(o[t + 1])
        out[t + 1] = norm.normalize_obs(o[t + 1])
    r = norm.scale_rewards(torch.from_numpy(rewards), torch.from_numpy(dones))
    return out.numpy(), r.numpy(), norm


def test_the_statistics_and_values_are_sb3s_formulas_on_a_hand_made_stream() -> None:
    obs, rewards, dones = _stream()
    n_obs, n_rew, norm = _ours(obs, rewards, dones)
    assert (np.abs(n_obs) == 10).any() and (np.abs(n_rew) == 10).any()  # both clips taken
    # SB3's arithmetic with the batch moments in float64 (ours): the same to float64 rounding
    ref_obs, ref_rew, stats = _sb3_formulas(obs, rewards, dones, dtype=np.float64)
    for k, (o_rms, r_rms) in enumerate(stats):
        np.testing.assert_allclose(norm.obs_rms.mean[k].numpy(), o_rms.mean, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(norm.obs_rms.var[k].numpy(), o_rms.var, rtol=1e-12)
        np.testing.assert_allclose(float(norm.ret_rms.mean[k]), r_rms.mean, rtol=1e-12)
        np.testing.assert_allclose(float(norm.ret_rms.var[k]), r_rms.var, rtol=1e-12)
        assert norm.obs_rms.count == o_rms.count and norm.ret_rms.count == r_rms.count
    np.testing.assert_allclose(n_obs, ref_obs, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(n_rew, ref_rew, rtol=1e-6, atol=1e-7)
    # SB3's own float32 batch moments: within float32 rounding
    ref_obs32, ref_rew32, stats32 = _sb3_formulas(obs, rewards, dones)
    np.testing.assert_allclose(n_obs, ref_obs32, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(n_rew, ref_rew32, rtol=1e-6, atol=1e-7)
    # the counts: 1e-4 + E per observation batch (the reset's included), E per reward step
    T, E = rewards.shape[0], rewards.shape[2]
    assert norm.obs_rms.count == pytest.approx(1e-4 + E * (T + 1), abs=1e-9)
    assert norm.ret_rms.count == pytest.approx(1e-4 + E * T, abs=1e-9)


def test_the_statistics_start_as_sb3s_and_normalising_reads_them_only() -> None:
    rms = RunningMeanStd(3, (2,))
    assert rms.count == 1e-4 and torch.equal(rms.mean, torch.zeros(3, 2, dtype=torch.float64))
    assert torch.equal(rms.var, torch.ones(3, 2, dtype=torch.float64))
    norm = Normalizer(2, 4, 2, obs=True, reward=False, gamma=GAMMA)
    x = torch.randn(2, 4, 2)
    norm.observe(x)
    before = norm.obs_rms.mean.clone(), norm.obs_rms.var.clone(), norm.obs_rms.count
    y = norm.normalize_obs(torch.randn(2, 7, 2) * 100)
    assert y.dtype == torch.float32 and float(y.abs().max()) == 10.0
    assert torch.equal(norm.obs_rms.mean, before[0]) and torch.equal(norm.obs_rms.var, before[1])
    assert norm.obs_rms.count == before[2]
    # without reward normalisation the rewards pass through
    r = torch.randn(3, 2, 4)
    assert torch.equal(norm.scale_rewards(r, torch.zeros(3, 2, 4, dtype=torch.bool)), r)


def test_against_sb3s_own_vecnormalize_where_installed() -> None:
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    from gymnasium import spaces

    obs, rewards, dones = _stream()
    n_obs, n_rew, norm = _ours(obs, rewards, dones)
    T, K, E, D = rewards.shape[0], obs.shape[1], obs.shape[2], obs.shape[3]

    class Replay(vec_env.VecEnv):  # one agent's E envs replaying the stream
        def __init__(self, k: int) -> None:
            super().__init__(E, spaces.Box(-np.inf, np.inf, (D,), np.float32), spaces.Discrete(2))
            self.k, self.t = k, 0

        def reset(self):
            self.t = 0
            return obs[0, self.k].copy()

        def step_async(self, actions) -> None:
            pass

        def step_wait(self):
            self.t += 1
            t = self.t - 1
            return (obs[self.t, self.k].copy(), rewards[t, self.k].copy(), dones[t, self.k].copy(),
                    [{} for _ in range(E)])

        def close(self) -> None: ...
        def get_attr(self, name, indices=None): return [None] * E
        def set_attr(self, name, value, indices=None) -> None: ...
        def env_method(self, *a, **kw): return [None] * E
        def env_is_wrapped(self, wrapper_class, indices=None): return [False] * E

    for k in range(K):
        venv = vec_env.VecNormalize(Replay(k), gamma=GAMMA)
        got = [venv.reset()]
        got_r = []
        for _ in range(T):
            o, r, _, _ = venv.step(np.zeros(E, dtype=np.int64))
            got.append(o)
            got_r.append(r)
        np.testing.assert_allclose(n_obs[:, k], np.stack(got), rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(n_rew[:, k], np.stack(got_r), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(norm.obs_rms.mean[k].numpy(), venv.obs_rms.mean, rtol=1e-6,
                                   atol=1e-7)
        np.testing.assert_allclose(float(norm.ret_rms.var[k]), venv.ret_rms.var, rtol=1e-12)


# --- the trainers ------------------------------------------------------------------------------
def _agents(name: str) -> list[AgentSpec]:
    """Unshaped, additive manual shaping and the manual shaping as a potential."""
    spec = ENV_SPECS[name]
    tree = parse_expr(spec.manual_shaping, env=spec)
    p = spec.make_params()
    return [AgentSpec(seed=1, env=p), AgentSpec(seed=2, shaping=Shaping(tree=tree), env=p),
            AgentSpec(seed=3, shaping=Shaping(tree=tree, mode="potential"), env=p)]


def _cfg(**kw) -> PPOConfig:
    base = dict(total_timesteps=256 * 4, num_envs=16, num_steps=16, precision="fp32",
                normalize_obs=True, normalize_reward=True, eval=EvalConfig(every=512, episodes=2))
    base.update(kw)
    return PPOConfig(**base)


@needs_kernels
@pytest.mark.parametrize("name", ENVS)
def test_fused_and_torch_train_alike_with_normalisation(name: str) -> None:
    """Whole trainings with both normalisations, shaping of both modes and periodic greedy
    evaluation: the fused fp32 kernels give the torch reference's episodes and evaluations
    exactly, the same statistics exactly (they see the same raw observations and rewards) and
    the same weights to 1e-5."""
    agents = _agents(name)
    fused, ref = (train_ppo(agents, _cfg(), keep_params=True, implementation=how)
                  for how in ("auto", "torch"))
    for a, b in zip(fused, ref):
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
        np.testing.assert_array_equal(a.eval_curve.lengths, b.eval_curve.lengths)
        np.testing.assert_array_equal(a.eval_curve.returns, b.eval_curve.returns)
        assert a.normalization == b.normalization and a.normalization is not None
        for key in a.update_metrics:
            if key.startswith(("obs_", "return_")):
                np.testing.assert_array_equal(a.update_metrics[key], b.update_metrics[key])
        for key in a.params:
            np.testing.assert_allclose(a.params[key], b.params[key], rtol=0, atol=1e-5)


@needs_kernels
@pytest.mark.parametrize("name", ["CartPole", "MountainCar-v0"])
def test_the_rollouts_agree_through_the_protocol(name: str) -> None:
    """One rollout with observation normalisation through ``PPOImpl.rollout``: torch and the
    fused kernels (one C call per step, normalised in between) take the same actions, keep the
    same normalised (xs) and raw (raw_xs) observations and leave the same statistics."""
    spec = ENV_SPECS[name]
    D, A = spec.obs_dim, spec.num_actions
    seeds = [3, 11]
    cfg = PPOConfig(precision="fp32", num_steps=32)
    K, E, T = len(seeds), cfg.num_envs, cfg.num_steps
    runs = []
    for use_fused in (False, True):
        net = build_ppo_net(seeds, cfg, device=torch.device("cpu"), obs_dim=D, n_actions=A)
        impl = make_ppo_impl(net, cfg, use_fused=use_fused, agent_group=None)
        # (the fused rollout is the same whichever fused class does the updates)
        assert isinstance(impl, (FusedPPO, AgentStepPPO) if use_fused else TorchPPO)
        streams = AgentStreams(seeds)
        logit_u, noise = _rollout_randomness(streams, 1, T, K * E, spec.noise_dim)
        env = spec.make_env([spec.make_params()] * (K * E))
        start = streams.uniform("init_reset", 0, (E, spec.noise_dim), dtype=torch.float64)
        obs = env.reset_states(start.reshape(K * E, spec.noise_dim)).view(K, E, D)
        norm = Normalizer(K, E, D, obs=True, reward=False, gamma=GAMMA)
        norm.observe(obs)
        buf = RolloutBuffers(T, K, E, logits=True, obs_dim=D, n_actions=A)
        buf.raw_xs = torch.empty(T, K, E, D)
        obs = impl.rollout(env, obs, logit_u=logit_u, noise=noise, out=buf, norm=norm)
        runs.append((buf.actions.clone(), buf.xs.clone(), buf.raw_xs.clone(), obs.clone(),
                     norm.obs_rms.mean.clone(), norm.obs_rms.var.clone()))
        # what the network read is the normalisation of the raw observations
        assert not torch.equal(buf.xs, buf.raw_xs)
    for got, want in zip(runs[1], runs[0]):
        assert torch.equal(got, want)


@pytest.mark.parametrize("implementation", ["torch", "auto"])
def test_an_agent_in_a_population_is_the_agent_alone(implementation: str) -> None:
    """Each agent normalises with statistics of its own envs only."""
    agents = _agents("MountainCar-v0")
    cfg = _cfg(eval=None)
    pop = train_ppo(agents, cfg, keep_params=True, implementation=implementation)
    solo = train_ppo([agents[1]], cfg, keep_params=True, implementation=implementation)[0]
    np.testing.assert_array_equal(pop[1].episode_lengths, solo.episode_lengths)
    assert pop[1].normalization == solo.normalization
    for key in solo.params:
        np.testing.assert_allclose(pop[1].params[key], solo.params[key], rtol=0, atol=1e-6)


@pytest.mark.parametrize("implementation", ["torch", "auto"])
def test_evaluation_reads_the_training_statistics_and_changes_nothing(implementation: str
                                                                       ) -> None:
    """One evaluation after the last update: its episodes are a greedy rollout of the final
    weights on observations normalised with the final statistics the result reports; and the
    training is bit-identical with the evaluation off (the statistics frozen while it runs)."""
    spec = ENV_SPECS["CartPole"]
    agents = [AgentSpec(seed=s) for s in (4, 5)]
    base = dict(total_timesteps=512 * 3, precision="fp32", normalize_obs=True,
                normalize_reward=True)
    ev = EvalConfig(every=512 * 3, episodes=4)
    with_eval = train_ppo(agents, PPOConfig(**base, eval=ev), keep_params=True,
                          implementation=implementation)
    without = train_ppo(agents, PPOConfig(**base), keep_params=True,
                        implementation=implementation)
    for a, b in zip(with_eval, without):
        np.testing.assert_array_equal(a.episode_lengths, b.episode_lengths)
        assert a.normalization == b.normalization
        for key in a.params:
            np.testing.assert_array_equal(a.params[key], b.params[key])
    # the evaluation by hand: final weights, final statistics, the evaluation's start states
    cfg = PPOConfig(**base)
    net = build_ppo_net([a.seed for a in agents], cfg, device=torch.device("cpu"))
    for k, r in enumerate(with_eval):
        for i, (w, b) in enumerate(zip(net.weights, net.biases)):
            w[2 * k].copy_(torch.from_numpy(r.params[f"actor.W{i}"]))
            b[2 * k, 0].copy_(torch.from_numpy(r.params[f"actor.b{i}"]))
    mean = torch.tensor([r.normalization["obs"]["mean"] for r in with_eval], dtype=torch.float64)
    var = torch.tensor([r.normalization["obs"]["var"] for r in with_eval], dtype=torch.float64)

    def frozen(x: torch.Tensor) -> torch.Tensor:
        z = (x.to(torch.float64) - mean[:, None]) / torch.sqrt(var[:, None] + 1e-8)
        return z.clamp(-10, 10).to(torch.float32)

    env = spec.make_env([spec.make_params()] * (2 * ev.episodes))
    noise = eval_reset_noise([a.seed for a in agents], 0, ev.episodes)
    lengths, _ = greedy_rollout(greedy_policy(net, first=0, step=2), env, noise,
                                obs_transform=frozen)
    for k, r in enumerate(with_eval):
        assert r.eval_curve.steps.tolist() == [512 * 3]
        np.testing.assert_array_equal(r.eval_curve.lengths[0], lengths[k])


def test_the_shaping_reads_raw_observations(monkeypatch: pytest.MonkeyPatch) -> None:
    """Under observation normalisation the shaping term gets, as s, exactly the raw
    observations the statistics were updated with (the reset's, then each step's), and as s'
    the raw final observations, which continue them where no episode ended."""
    seen_obs: list[torch.Tensor] = []
    seen_terms: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    observe, term = Normalizer.observe, PopulationShaping.term

    def spy_observe(self, obs):
        seen_obs.append(obs.clone())
        return observe(self, obs)

    def spy_term(self, obs, next_obs, terminated, **kw):
        seen_terms.append((obs.clone(), next_obs.clone(), terminated.clone()))
        return term(self, obs, next_obs, terminated, **kw)

    monkeypatch.setattr(Normalizer, "observe", spy_observe)
    monkeypatch.setattr(PopulationShaping, "term", spy_term)
    agents = _agents("MountainCar-v0")
    cfg = _cfg(eval=None, total_timesteps=256 * 2)
    train_ppo(agents, cfg, implementation="torch")
    T = cfg.num_steps
    assert len(seen_terms) == cfg.num_updates and len(seen_obs) == 1 + T * cfg.num_updates
    for u, (s, s_next, terminated) in enumerate(seen_terms):
        acted = torch.stack(seen_obs[u * T:(u + 1) * T])        # (T, K, E, D), raw
        assert torch.equal(s, acted)
        # s' is raw too: where the step did not end the episode it is the next s
        after = torch.stack(seen_obs[u * T + 1:(u + 1) * T + 1])
        assert s_next.shape == after.shape
        cont = ~(terminated | (s_next != after).any(-1))
        assert bool(cont.float().mean() > 0.9)
        assert torch.equal(s_next[cont], after[cont])
        assert float(s[..., 0].min()) >= -1.2 and float(s[..., 0].max()) <= 0.6  # physical


def test_the_results_carry_the_statistics_and_nothing_changes_by_default() -> None:
    agents = _agents("MountainCar-v0")[:1]
    on = train_ppo(agents, _cfg(eval=None), implementation="torch")[0]
    names = ["obs_mean.position", "obs_mean.velocity", "obs_var.position", "obs_var.velocity",
             "return_var"]
    assert set(names) <= set(on.update_metrics)
    n = len(on.update_metrics["step"])
    assert all(on.update_metrics[name].shape == (n,) for name in names)
    assert on.update_metrics["obs_mean.velocity"][-1] == on.normalization["obs"]["mean"][1]
    assert on.update_metrics["return_var"][-1] == on.normalization["return"]["var"]
    assert on.normalization["obs"]["count"] == pytest.approx(1e-4 + 16 * (1 + 16 * 4))
    only_obs = train_ppo(agents, _cfg(eval=None, normalize_reward=False),
                         implementation="torch")[0]
    assert only_obs.normalization["return"] is None and "return_var" not in only_obs.update_metrics
    off = train_ppo(agents, _cfg(eval=None, normalize_obs=False, normalize_reward=False),
                    implementation="torch")[0]
    assert off.normalization is None
    assert set(off.update_metrics) == {"step", "value_loss", "entropy"}


def test_defaults_keep_the_stored_config_and_the_fingerprint() -> None:
    """Off by default: configs store as before (the keys are left out at False), a config
    stored before the keys reads as off, the fingerprint at the defaults is unchanged and
    includes the setting when it is on."""
    assert "normalize_obs" not in config_to_dict(PPOConfig())
    assert config_to_dict(PPOConfig(normalize_obs=True))["normalize_obs"] is True
    explicit = load_config(overrides=["training.ppo.normalize_obs=false",
                                      "training.ppo.normalize_reward=false"])
    on = load_config(overrides=["training.ppo.normalize_obs=true"])
    fp = evaluation_fingerprint(load_config(), env_variant="CartPole")
    assert evaluation_fingerprint(explicit, env_variant="CartPole") == fp
    assert evaluation_fingerprint(on, env_variant="CartPole") != fp
    legacy = with_legacy_values({"training": {"ppo": {}}})
    assert legacy["training"]["ppo"]["normalize_obs"] is False
    assert legacy["training"]["ppo"]["normalize_reward"] is False
    # MountainCar's Zoo layer turns it on, so it is in that environment's fingerprint
    mc = load_config(options={"env": "MountainCar-v0"})
    assert mc.training.ppo.normalize_obs and mc.training.ppo.normalize_reward
    mc_off = load_config(options={"env": "MountainCar-v0"},
                         overrides=["training.ppo.normalize_obs=false",
                                    "training.ppo.normalize_reward=false"])
    assert (evaluation_fingerprint(mc, env_variant="MountainCar-v0")
            != evaluation_fingerprint(mc_off, env_variant="MountainCar-v0"))


def test_the_config_reaches_the_trainer() -> None:
    from symreward.search.evaluation import rl_config_of

    cfg = load_config(options={"env": "MountainCar-v0"}, quick=True)
    rl = rl_config_of(cfg)
    assert isinstance(rl, PPOConfig) and rl.normalize_obs and rl.normalize_reward
    assert dataclasses.replace(rl, normalize_obs=False).normalize_obs is False
    assert ppo_module.normalizer_of(rl, 2, 3, 2) is not None
    assert ppo_module.normalizer_of(PPOConfig(), 2, 3, 2) is None
