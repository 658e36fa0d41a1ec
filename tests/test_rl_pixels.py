"""Agents from pixels (vservo_gym.rl.pixels): the 6-channel observation, SB3's CnnPolicy on the
native vector env, the safe round trip of a trained agent, and the demo's camera view."""
from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from vservo_gym.rl.pixels import PixelSpec, load_pixel_agent, pixel_vec_env, sidecar  # noqa: E402


def test_pixel_spec_stacks_image_and_desired_channels_first():
    spec = PixelSpec(n_features=4, width=40, height=36)
    rng = np.random.default_rng(0)
    obs = {"image": rng.integers(0, 255, (36, 40, 3), dtype=np.uint8), "desired_image": rng.integers(0, 255, (36, 40, 3), dtype=np.uint8)}
    x = spec.flatten(obs)
    assert x.shape == (6, 36, 40) and x.dtype == np.uint8 and spec.space().contains(x)
    np.testing.assert_array_equal(x[:3], np.moveaxis(obs["image"], -1, 0))
    np.testing.assert_array_equal(x[3:], np.moveaxis(obs["desired_image"], -1, 0))
    with pytest.raises(ValueError, match="width"):
        PixelSpec(n_features=4, width=4)


def test_cnn_ppo_trains_on_the_vector_env_and_round_trips_without_unpickling(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    venv = pixel_vec_env(2, image_size=(48, 48))
    assert venv.observation_space.shape == (6, 48, 48)
    obs = venv.reset()
    assert obs.shape == (2, 6, 48, 48) and obs.dtype == np.uint8
    model = PPO("CnnPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu", seed=0,
                policy_kwargs={"features_extractor_kwargs": {"features_dim": 32}}).learn(32)
    path = tmp_path / "mine.zip"
    model.save(path)
    from vservo_gym.vision.pixels import ImageOptions

    (tmp_path / "mine.json").write_text(json.dumps(sidecar(venv.obs_spec, {"observation": "image", "image_size": (48, 48),
                                                                           "image_options": ImageOptions(radius=0.08)})))
    import pickle

    monkeypatch.setattr(pickle, "loads", lambda *a, **k: pytest.fail("the loader unpickled"))
    agent = load_pixel_agent(path)
    assert agent.env_kwargs["image_options"] == ImageOptions(radius=0.08)  # rebuilt from JSON, validated
    raw = venv.venv.reset(seed=3)[0]
    act, _ = agent.predict(raw)
    ref, _ = model.predict(venv.obs_spec.flatten(raw), deterministic=True)
    np.testing.assert_allclose(act, np.clip(ref, -1, 1) * venv.obs_spec.scale, atol=1e-6)
    single, _ = agent.predict({k: v[0] for k, v in raw.items()})
    np.testing.assert_allclose(single, act[0], atol=1e-6)


def test_load_pixel_agent_names_a_bad_sidecar(tmp_path):
    (tmp_path / "x.zip").write_bytes(b"not a zip")
    (tmp_path / "x.json").write_text("{\"obs_spec\": {\"n_features\": 1}}")
    with pytest.raises(ValueError, match="x.json"):
        load_pixel_agent(tmp_path / "x.zip")
    with pytest.raises(FileNotFoundError):
        load_pixel_agent(tmp_path / "missing.zip")


def test_demo_writes_the_camera_view_the_policy_sees_as_a_gif(tmp_path):
    from PIL import Image

    from vservo_gym.tools import demo

    assert demo.main(["--policy", "random", "--observation", "frontend", "--steps", "20", "--every", "5", "--gif", "--out", str(tmp_path)]) == 0
    gif = Image.open(tmp_path / "paper_random_seed0.gif")
    assert gif.n_frames == 5 and gif.size == (340, 210)  # steps 0, 5, 10, 15, 20 at half the 680x420 camera
