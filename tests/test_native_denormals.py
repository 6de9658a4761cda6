"""The fused Adam step stays finite where Adam's second moment has decayed into the denormals.

A weight whose gradient stays exactly 0 (a dead ReLU unit of a DQN network) keeps m = 0 while
v decays by beta2 per step; after some 10^4 steps v is denormal. kernels.c is compiled with
-ffast-math (compile step only: no flush-to-zero), and GCC then computes a vectorised sqrtf from
the RSQRTPS estimate, which reads a denormal as 0: sqrt(v) came out NaN and so did the weight.
Seen on a CPU without AVX-512 as every seed of DQN on Acrobot-v1 (the RL Zoo's settings) turning
NaN at 30-42k env steps, while the torch implementation trained on. build.py compiles with
-mno-recip (exact vector sqrt and division); this test runs the real build.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from symreward.native import kernels
from symreward.rl.fused import make_fused_trainer
from symreward.rl.network import StackedMLP

pytestmark = pytest.mark.skipif(kernels() is None, reason="no C compiler: no fused kernels")

DENORMAL = 1e-39  # below float32's smallest normal, 1.18e-38


@pytest.mark.parametrize("sizes", [(6, 256, 256, 3), (4, 64, 64, 2)])
def test_adam_on_zero_gradients_and_denormal_second_moments_stays_finite(sizes) -> None:
    torch.manual_seed(0)
    net = StackedMLP(2, sizes, activation="relu")
    trainer = make_fused_trainer(net, nets_per_agent=1, precision="fp32", eps=1e-8)
    assert trainer is not None
    before = net.flat.clone()
    trainer.m_flat.zero_()
    trainer.v_flat.fill_(DENORMAL)  # every weight: m = 0, v denormal, gradient 0
    trainer.v_flat[::7] = 0.0  # some exactly 0 (the estimate's zero case is masked)
    net.grad_flat.zero_()
    n, h1, h2 = net.n, sizes[1], sizes[2]
    trainer.k.clip_adam(trainer.P, trainer.G, trainer.M1, trainer.M2, a0=0, agents=n,
                        nets_per_agent=1, gW2=torch.zeros(n, h1, h2), hyper=trainer._adam(
                            6.3e-4, None, 30_000), W2b=None, W2tb=None, W2t=trainer.W2t,
                        norms=torch.zeros(n))
    after = net.flat.numpy()
    assert np.isfinite(after).all(), f"{int((~np.isfinite(after)).sum())} weights became NaN"
    # a zero gradient with m = 0 moves nothing
    np.testing.assert_array_equal(after, before.numpy())
