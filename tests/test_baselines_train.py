"""Fast tests of the RL baselines (``baselines/``): the SB3 VecEnv adapter, learning on an
easy setting, ``--resume`` and the shipped agent.  Skipped without stable_baselines3."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")
torch.set_num_threads(1)

import gymnasium as gym  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

import vservo_gym  # noqa: E402,F401
from baselines.common import EVAL_SEED, DomainRandomization, SB3VecEnv, make_vec_env  # noqa: E402
from vservo_gym.rl.obs import ObsSpec  # noqa: E402
from vservo_gym.sim.scenes import RandomSceneSpec  # noqa: E402

SHORT = {"scene": "random", "max_episode_steps": 40}


def test_adapter_contract_and_matches_dummy():
    B = 4
    native = make_vec_env(B, SHORT, seed=7, native=True)
    dummy = make_vec_env(B, SHORT, seed=7, native=False)
    assert isinstance(native.venv, SB3VecEnv)
    spec = ObsSpec.from_env_kwargs(SHORT)
    assert native.observation_space.shape == (spec.dim,) == dummy.observation_space.shape
    assert native.action_space.shape == (2,) and native.num_envs == B
    on, od = native.reset(), dummy.reset()
    assert on.shape == (B, spec.dim) and on.dtype == np.float32
    np.testing.assert_allclose(on, od, atol=1e-6)
    rng = np.random.default_rng(0)
    n_done = n_trunc = 0
    for _ in range(90):
        act = rng.uniform(-1, 1, (B, 2)).astype(np.float32)
        on, rn, dn, inf_n = native.step(act)
        od, rd, dd, inf_d = dummy.step(act)
        assert on.shape == (B, spec.dim) and rn.shape == (B,) and dn.shape == (B,) and len(inf_n) == B
        np.testing.assert_allclose(on, od, atol=1e-5)
        np.testing.assert_allclose(rn, rd, atol=1e-5)
        np.testing.assert_array_equal(dn, dd)
        for i in np.flatnonzero(dn):
            n_done += 1
            assert "terminal_observation" in inf_n[i] and inf_n[i]["terminal_observation"].shape == (spec.dim,)
            np.testing.assert_allclose(inf_n[i]["terminal_observation"], inf_d[i]["terminal_observation"], atol=1e-5)
            assert inf_n[i]["TimeLimit.truncated"] == inf_d[i]["TimeLimit.truncated"]
            assert inf_n[i]["is_success"] == inf_d[i]["is_success"]
            assert "episode" in inf_n[i]  # VecMonitor on top
            n_trunc += inf_n[i]["TimeLimit.truncated"]
    assert n_done >= B and n_trunc >= 1


def test_domain_randomization_sets_sim_config():
    env = DomainRandomization(gym.make("vservo/Parking-v1", scene="random"), {"noise_px": (0.5, 1.5), "dropout": (0.0, 0.2)})
    seen = set()
    for s in range(3):
        env.reset(seed=s)
        cfg = env.unwrapped.sim.cfg
        assert cfg is env.unwrapped.config and 0.5 <= cfg.noise_px <= 1.5 and 0 <= cfg.dropout <= 0.2
        seen.add(cfg.noise_px)
    assert len(seen) == 3
    with pytest.raises(ValueError):
        DomainRandomization(gym.make("vservo/Parking-v1"), {"n_features": (3, 5)})


EASY = {
    "scene": "random",
    "random_spec": RandomSceneSpec(start_x=(-0.6, -0.3), start_y=(-0.15, 0.15), start_h=(-0.15, 0.15)),
    "position_tol": 0.1,
    "heading_tol": 0.15,
    "success_rule": "reached",  # v0's rule: 8 k steps teach reaching an easy goal, not stopping at it
    "max_episode_steps": 100,
}


def _mean_return(model) -> float:
    env = make_vec_env(10, EASY, seed=EVAL_SEED)
    r, _ = evaluate_policy(model, env, n_eval_episodes=40, return_episode_rewards=True)
    return float(np.mean(r))


@pytest.mark.slow
def test_short_ppo_improves_over_random():
    class Random:
        rng = np.random.default_rng(0)

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return self.rng.uniform(-1, 1, (len(obs), 2)).astype(np.float32), None

    model = PPO("MlpPolicy", make_vec_env(16, EASY, seed=0), n_steps=64, batch_size=256, n_epochs=5, learning_rate=1e-3,
                gamma=0.98, seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]})
    # baselines: uniform random actions (about -6.4) and the same network untrained (about -0.1)
    base = max(_mean_return(Random()), _mean_return(model))
    model.learn(8192)
    trained = _mean_return(model)
    assert trained > base + 2.0, (base, trained)


def _tiny_config(tmp_path: Path, algo: str) -> Path:
    body = {
        "ppo": "  n_envs: 8\n  n_steps: 64\n  batch_size: 256\n  n_epochs: 2\n  normalize: true\n",
        "sac": "  n_envs: 2\n  learning_starts: 100\n  buffer_size: 10000\n  batch_size: 64\n  normalize: true\n"
               "  policy_kwargs: \"dict(net_arch=[32, 32])\"\n",
    }[algo]
    p = tmp_path / f"{algo}.yml"
    p.write_text("vservo/Parking-v1:\n  n_timesteps: 1024\n  policy: MlpPolicy\n" + body
                 + "  env_kwargs:\n    scene: random\n    max_episode_steps: 50\n  eval_n_envs: 2\n")
    return p


@pytest.mark.slow
@pytest.mark.parametrize("algo,first,total,freq", [("ppo", 1024, 2048, 512), ("sac", 300, 500, 200)])
def test_resume_continues_step_count(tmp_path, algo, first, total, freq):
    from baselines import train
    from vservo_gym.rl.zoo import load

    cfg, out = _tiny_config(tmp_path, algo), tmp_path / "run"
    common = ["--algo", algo, "--config", str(cfg), "--out", str(out), "--save-freq", str(freq),
              "--eval-freq", str(freq), "--eval-episodes", "2"]
    m1 = train.train(train.parse_args(common + ["--timesteps", str(first)]))
    before = m1.num_timesteps
    ckpts = sorted((out / "checkpoints").glob("model_*_steps.zip"))
    assert ckpts and list((out / "checkpoints").glob("model_vecnormalize_*_steps.json"))
    last_ckpt = max(int(p.stem.split("_")[1]) for p in ckpts)
    m2 = train.train(train.parse_args(common + ["--timesteps", str(total), "--resume"]))
    assert m2.num_timesteps > before and m2.num_timesteps >= total
    # no reset: the counter went on from the checkpoint (not from 0 + total)
    assert m2.num_timesteps < last_ckpt + total
    if algo == "sac":
        assert m2.replay_buffer.size() > 0 and m2.replay_buffer.size() >= last_ckpt // 2 - 1
    agent = load(algo, out / "final.zip")
    obs, _ = gym.make("vservo/Parking-v1", scene="random").reset(seed=1)
    a, _ = agent.predict(obs, episode_start=True)
    assert a.shape == (2,)


def test_shipped_ppo_agent_loads_and_runs():
    from vservo_gym.rl.zoo import evaluate, load

    from pathlib import Path

    agent = load("ppo_park", Path(__file__).resolve().parents[1] / "baselines" / "candidates" / "ppo_park.zip")
    env = gym.make("vservo/Parking-v1", **agent.env_kwargs)
    obs, _ = env.reset(seed=EVAL_SEED)
    a, state = agent.predict(obs, episode_start=True)
    assert a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
    envs = gym.make_vec("vservo/Parking-v1", num_envs=3, vectorization_mode="vector_entry_point", **agent.env_kwargs)
    bobs, _ = envs.reset(seed=EVAL_SEED)
    ab, _ = agent.predict(bobs, episode_start=np.ones(3, bool))
    assert ab.shape == (3, 2)
    agent.reset()
    a1, _ = agent.predict(obs, episode_start=True)
    np.testing.assert_allclose(a1, ab[0], atol=1e-6)  # batched row 0 == single env with the same seed
    res = evaluate(agent, n_episodes=4, n_envs=4)
    # the shipped agent parks all 4 evaluation episodes (5 cm / 2 deg), and the rate is their mean
    assert res["n_episodes"] == 4 and res["is_success"] == [True] * 4 and res["success_rate"] == 1.0
    assert max(res["position_error"]) < 0.05 and max(res["heading_error_deg"]) < 2.0


def test_obs_spec_log_diff_and_sidecar_roundtrip(tmp_path):
    from vservo_gym.rl.zoo import Agent, save_sidecar

    spec = ObsSpec.from_env_kwargs({"scene": "random", "n_features": 3}, log_diff=0.01)
    assert spec.dim == 9 * 3 + 2
    env = gym.make("vservo/Parking-v1", scene="random", n_features=3)
    obs, _ = env.reset(seed=0)
    flat = spec.flatten({k: v[None] for k, v in obs.items()})
    assert flat.shape == (1, spec.dim) and np.isfinite(flat).all()
    e = flat[0, 15:21]
    np.testing.assert_allclose(flat[0, 21:27], np.sign(e) * np.log1p(np.abs(e) / 0.01), rtol=1e-5, atol=1e-6)
    p = save_sidecar(tmp_path / "x.zip", "ppo", "vservo/Parking-v1", {"scene": "random", "n_features": 3}, spec)
    import json

    meta = json.loads(p.read_text())
    assert ObsSpec(**meta["obs_spec"]) == spec

    class Const:  # a model stub: predict returns a fixed normalized action
        def predict(self, x, deterministic=True):
            return np.tile([0.5, -2.0], (len(x), 1)), None

    agent = Agent(Const(), spec, None, meta)
    a, _ = agent.predict(obs, episode_start=True)
    np.testing.assert_allclose(a, [0.5 * spec.v_max, -1.0 * spec.w_max])  # clipped to [-1, 1], env units


def test_reward_shaping_swaps_potential_only():
    """``reward_shaping`` (training env only): same observations and dones; the reward is the
    env's with its potential difference replaced by :func:`parking_potential`'s (episode
    ends included, via the final pose), minus ``step_cost``."""
    from baselines.common import parking_potential

    B, cost = 4, 0.01
    plain = SB3VecEnv(B, None, **SHORT)
    shaped = SB3VecEnv(B, None, reward_shaping={"k": 0.5, "r0": 0.1, "step_cost": cost}, **SHORT)
    plain.seed(3), shaped.seed(3)
    plain.reset(), shaped.reset()
    hw = plain.venv.unwrapped.config.heading_weight
    prev = shaped._pose.copy()
    rng = np.random.default_rng(1)
    n_done = 0
    for _ in range(60):
        act = rng.uniform(-1, 1, (B, 2)).astype(np.float32)
        plain.step_async(act), shaped.step_async(act)
        op, rp, dp, _ = plain.step_wait()
        os_, rs, ds, _ = shaped.step_wait()
        np.testing.assert_array_equal(op, os_)
        np.testing.assert_array_equal(dp, ds)
        end = shaped._pose.copy()  # pose after the step (done envs: already reset, not compared)
        n_done += int(dp.sum())
        keep = ~dp

        def phi(p):
            return np.hypot(p[:, 0], p[:, 1]) + hw * np.abs(np.arctan2(np.sin(p[:, 2]), np.cos(p[:, 2])))

        want = rp + (phi(end) - phi(prev)) - (parking_potential(end) - parking_potential(prev)) - cost
        np.testing.assert_allclose(rs[keep], want[keep], atol=1e-5)
        prev = shaped._pose.copy()
    assert n_done >= 1
    # turning towards the goal line lowers the parking potential (not the env's d + 0.5|h|)
    assert parking_potential(np.array([[-0.5, 0.2, -0.38]]))[0] < parking_potential(np.array([[-0.5, 0.2, 0.0]]))[0]


def test_mirror_policy_is_equivariant_and_roundtrips(tmp_path):
    """``policy: MirrorPolicy``: the action mean of the mirrored observation is the mirrored
    action mean (``w`` negated), the value is invariant, and save/load keeps the policy."""
    from baselines.common import make_train_env
    from vservo_gym.rl.sb3 import MirrorPolicy
    from baselines.train import build_model

    block = {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1, "policy": "MirrorPolicy",
             "env_kwargs": dict(SHORT), "normalize": True, "obs_log_diff": 0.01}
    spec = ObsSpec.from_config(block)
    sign = spec.mirror_sign()
    assert sign.shape == (spec.dim,) and sign[-1] == -1 and sign[-2] == 1 and sign[1] == 1 and sign[0] == -1
    model = build_model("ppo", block, make_train_env(block, 0), 0, None)
    assert isinstance(model.policy, MirrorPolicy)
    model.learn(128)
    o = torch.randn(6, spec.dim)
    with torch.no_grad():
        a = model.policy.get_distribution(o).distribution.mean
        am = model.policy.get_distribution(o * torch.as_tensor(sign)).distribution.mean
        v, vm = model.policy.predict_values(o), model.policy.predict_values(o * torch.as_tensor(sign))
    np.testing.assert_allclose(am.numpy(), a.numpy() * np.array([1.0, -1.0]), atol=1e-6)
    np.testing.assert_allclose(vm.numpy(), v.numpy(), atol=1e-6)
    model.save(str(tmp_path / "m.zip"))
    back = PPO.load(str(tmp_path / "m.zip"), device="cpu")
    assert isinstance(back.policy, MirrorPolicy)
    np.testing.assert_allclose(back.predict(o.numpy(), deterministic=True)[0], model.predict(o.numpy(), deterministic=True)[0], atol=1e-6)


def test_zoo_evaluate_counts_timeouts_as_a_failure_kind_and_successes_as_none():
    from vservo_gym.rl.zoo import evaluate

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((np.asarray(obs["features"]).shape[0], 2), np.float32), state

    res = evaluate(Zero(), n_episodes=3, n_envs=3, env_kwargs={"scene": "random", "max_episode_steps": 5})
    assert res["failures"] == {"timeout": 3} and res["success_rate"] == 0.0


def test_domain_randomization_of_real_fields_runs_in_the_native_vector_env():
    """Issue 18 item 2: DR of real-valued fields uses the vector env's per-env parameter rows
    (randomize=), not single envs in a DummyVecEnv; integer fields still take the fallback."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from vservo_gym.rl.sb3 import SB3VecEnv

    dr = {"noise_px": (0.5, 1.5), "dropout": (0.0, 0.2)}
    venv = make_vec_env(4, {"scene": "random"}, seed=3, domain_randomization=dr)
    assert isinstance(venv.venv, SB3VecEnv)
    venv.reset()
    sim = venv.venv.venv.unwrapped.sim
    noise = sim.drawn["noise_px"].copy()
    assert len(set(noise.tolist())) == 4 and ((noise >= 0.5) & (noise <= 1.5)).all()
    assert [sim.env_config(i).noise_px for i in range(4)] == noise.tolist()  # the rows run with the draws
    again = make_vec_env(4, {"scene": "random"}, seed=3, domain_randomization=dr)
    again.reset()
    assert again.venv.venv.unwrapped.sim.drawn["noise_px"].tolist() == noise.tolist()  # same seed, same draws
    fallback = make_vec_env(2, {"scene": "random"}, seed=3, domain_randomization={"lost_steps": (5, 15)})
    assert isinstance(fallback.venv, DummyVecEnv)


def test_frontend_observation_keeps_each_envs_own_dropout():
    """The pixel front-end drops what the kernel dropped, per env (a per-env dropout used to be
    read from the shared config: an env with its own dropout kept the dropped features)."""
    envs = gym.make_vec("vservo/Parking-v1", num_envs=2, vectorization_mode="vector_entry_point", scene="random",
                        observation="frontend", dropout=0.0).unwrapped
    envs.set_env_config([1], dropout=0.6)
    envs.reset(seed=5)
    vis = []
    for _ in range(5):
        obs, *_ = envs.step(np.zeros((2, 2), np.float32))
        vis.append(obs["visible"].copy())
    vis = np.array(vis)
    in_fov = envs.unwrapped.sim.in_fov
    assert vis[:, 0].all() and in_fov[0].all()  # env 0: no dropout, every point in view measured
    assert (~vis[:, 1].astype(bool)).sum() >= 3  # env 1 loses features at 60 % (P(< 3 of 20) ~ 1e-5)
