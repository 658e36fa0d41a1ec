"""Behaviour cloning of the analytic policy (baselines/imitation.py)."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from baselines import imitation  # noqa: E402
from baselines.common import ObsSpec  # noqa: E402

KW = dict(imitation.DEFAULT_ENV_KWARGS)


@pytest.fixture(scope="module")
def data():
    X, Y, _ = imitation.collect(8, 150, KW, seed=imitation.BC_SEED)
    Xv, Yv, _ = imitation.collect(4, 150, KW, seed=imitation.BC_SEED + 777)  # held-out episodes
    return X, Y, Xv, Yv


def test_bc_improves_over_untrained(data):
    X, Y, Xv, Yv = data
    spec = ObsSpec.from_env_kwargs(KW)
    assert X.shape == (8 * 150, spec.dim) and Y.shape == (8 * 150, 2)
    assert np.abs(Y).max() <= 1.0 and np.abs(Y).max() > 0.05  # the teacher moves
    mean, std = X.mean(0), X.std(0) + 1e-3
    torch.manual_seed(0)
    untrained = imitation.BCAgent(imitation.make_net(spec.dim, (64, 64)), spec, mean, std)
    before = imitation.mse(untrained, Xv, Yv)
    net, mean, std, losses = imitation.fit(X, Y, epochs=15, hidden=(64, 64), seed=0)
    trained = imitation.BCAgent(net, spec, mean, std)
    after = imitation.mse(trained, Xv, Yv)
    assert losses[-1] < losses[0]
    # measured on held-out episodes: at least halves the action error of the untrained net
    assert after < 0.5 * before, (before, after)


def test_agent_interface_and_roundtrip(data, tmp_path):
    import gymnasium as gym

    X, Y, _, _ = data
    spec = ObsSpec.from_env_kwargs(KW)
    net, mean, std, _ = imitation.fit(X, Y, epochs=1, hidden=(16,), seed=0)
    agent = imitation.BCAgent(net, spec, mean, std, {"hidden": [16], "env_kwargs": KW})
    path = agent.save(tmp_path / "bc.pt")
    assert path.stat().st_size < 2_000_000
    loaded = imitation.load_bc(path)
    env = gym.make("vservo/Parking-v0", **KW)
    obs, _ = env.reset(seed=20_000_000)
    a1, _ = agent.predict(obs, episode_start=True)
    a2, _ = loaded.predict(obs, episode_start=True)
    assert a1.shape == (2,) and a1.dtype == np.float32
    np.testing.assert_allclose(a1, a2, atol=1e-6)
    assert np.all(np.abs(a1) <= spec.scale + 1e-6)
    envs = gym.make_vec("vservo/Parking-v0", num_envs=3, vectorization_mode="vector_entry_point", **KW)
    bobs, _ = envs.reset(seed=20_000_000)
    ab, _ = loaded.predict(bobs, episode_start=np.ones(3, bool))
    assert ab.shape == (3, 2)
    np.testing.assert_allclose(ab[0], a2, atol=1e-6)  # env 0 of the batch = the single env, same seed
