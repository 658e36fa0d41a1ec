"""State loaders refuse NaN, wrong types and out-of-range values, naming the field
(issue 19, defect 8): VecNormalize statistics, replay buffers, BC normalization."""
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import gymnasium as gym  # noqa: E402
import torch  # noqa: E402

from vservo_gym.rl.safe_io import (load_replay_buffer, save_replay_buffer, vecnormalize_from_state,  # noqa: E402
                                   vecnormalize_state)

NAN = float("nan")


@pytest.fixture(scope="module")
def venv():
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: gym.make("Pendulum-v1")])


@pytest.fixture()
def state(venv):
    from stable_baselines3.common.vec_env import VecNormalize

    vn = VecNormalize(venv)
    vn.reset()
    for _ in range(5):
        vn.step(np.zeros((1, 1), np.float32))
    return json.loads(json.dumps(vecnormalize_state(vn)))


def test_a_good_state_round_trips(venv, state):
    back = vecnormalize_from_state(venv, state)
    np.testing.assert_array_equal(back.obs_rms.mean, state["obs_rms"]["mean"])
    assert back.ret_rms.count == state["ret_rms"]["count"] and back.gamma == state["gamma"]


@pytest.mark.parametrize("edit, field", [
    (lambda s: s["obs_rms"].update(count=NAN), "obs_rms.count"),
    (lambda s: s["obs_rms"].update(count=0.0), "obs_rms.count"),
    (lambda s: s["ret_rms"].update(count=-3.0), "ret_rms.count"),
    (lambda s: s["ret_rms"].update(count="5"), "ret_rms.count"),
    (lambda s: s["obs_rms"].update(mean=[NAN, 0.0, 0.0]), "obs_rms.mean"),
    (lambda s: s["obs_rms"].update(var=[1.0, -1.0, 1.0]), "obs_rms.var"),
    (lambda s: s["obs_rms"].update(var=["a", 1.0, 1.0]), "obs_rms.var"),
    (lambda s: s.update(clip_obs=NAN), "clip_obs"),
    (lambda s: s.update(clip_obs=0.0), "clip_obs"),
    (lambda s: s.update(clip_reward=NAN), "clip_reward"),
    (lambda s: s.update(clip_reward=-1.0), "clip_reward"),
    (lambda s: s.update(gamma=NAN), "gamma"),
    (lambda s: s.update(gamma=0.0), "gamma"),
    (lambda s: s.update(gamma=1.5), "gamma"),
    (lambda s: s.update(epsilon=-1.0), "epsilon"),
    (lambda s: s.update(epsilon=0.0), "epsilon"),
    (lambda s: s.update(epsilon=NAN), "epsilon"),
    (lambda s: s.update(norm_obs="yes"), "norm_obs"),
    (lambda s: s.update(norm_reward=1), "norm_reward"),
    (lambda s: s.update(norm_obs_keys=[1]), "norm_obs_keys"),
    (lambda s: s.update(norm_obs_keys="obs"), "norm_obs_keys"),
    (lambda s: s.pop("gamma"), "gamma"),
    (lambda s: s.update(ret_rms=[1.0]), "ret_rms"),
])
def test_bad_vecnormalize_states_are_refused_naming_the_field(venv, state, edit, field):
    edit(state)
    with pytest.raises(ValueError, match=f"VecNormalize state.*{field}") as exc:
        vn = vecnormalize_from_state(venv, state)
        obs = vn.normalize_obs(np.ones((1, 3), np.float32))  # what a loader that accepted it would give
        assert np.isfinite(obs).all()
    assert "\n" not in str(exc.value)


# --------------------------------------------------------------------------- replay buffers
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), buffer_size=50, learning_starts=1000, seed=0, device="cpu")
    model.learn(20)
    path = tmp_path_factory.mktemp("rb") / "buffer.npz"
    path.write_bytes(save_replay_buffer(model.replay_buffer))
    return model, path


def _fresh(model):
    from stable_baselines3.common.buffers import ReplayBuffer

    return ReplayBuffer(50, model.observation_space, model.action_space, device="cpu")


def test_a_replay_buffer_round_trips(saved):
    model, path = saved
    buf = _fresh(model)
    load_replay_buffer(buf, path)
    assert buf.pos == 20 and buf.full is False
    np.testing.assert_array_equal(buf.observations, model.replay_buffer.observations)


@pytest.mark.parametrize("key, value, message", [
    ("pos", np.asarray(-1), r"pos must be an int in \[0, 50\)"),
    ("pos", np.asarray(50), r"pos must be an int in \[0, 50\)"),
    ("pos", np.asarray(7.5), r"pos must be an int"),
    ("full", np.asarray(2), "full must be a bool"),
    ("observations", "nan", "observations holds 1 non-finite"),
    ("rewards", "inf", "rewards holds 1 non-finite"),
    ("actions", "str", "actions is <U"),
])
def test_bad_replay_buffers_are_refused_before_the_buffer_changes(tmp_path, saved, key, value, message):
    model, path = saved
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    if isinstance(value, str):
        a = arrays[key].astype(np.float64 if value != "str" else str)
        if value != "str":
            a.flat[3] = np.nan if value == "nan" else np.inf
        arrays[key] = a.astype(arrays[key].dtype) if value != "str" else a
    else:
        arrays[key] = value
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    buf = _fresh(model)
    with pytest.raises(ValueError, match=message) as exc:
        load_replay_buffer(buf, bad)
    assert str(bad) in str(exc.value) and "\n" not in str(exc.value)
    assert buf.pos == 0 and not buf.observations.any(), "the buffer was filled before the file was checked"


# --------------------------------------------------------------------------- BC files
@pytest.mark.parametrize("field, index, value", [("std", 0, np.inf), ("std", 1, np.nan), ("std", 2, 0.0), ("std", 0, -1.0),
                                                 ("mean", 0, np.nan), ("mean", 1, np.inf)])
def test_bc_files_with_bad_normalization_are_refused(tmp_path, field, index, value):
    from vservo_gym.rl.bc import BCAgent, load_bc, make_net
    from vservo_gym.rl.obs import ObsSpec

    spec = ObsSpec(4, log_diff=0.01, motion=True)
    good = BCAgent(make_net(spec.dim, (8,)), spec, np.zeros(spec.dim), np.ones(spec.dim), {"hidden": [8]}).save(tmp_path / "good.pt")
    d = torch.load(good, weights_only=True)
    d[field][index] = value
    torch.save(d, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="normalization must hold") as exc:
        load_bc(tmp_path / "bad.pt")
    assert str(tmp_path / "bad.pt") in str(exc.value)
