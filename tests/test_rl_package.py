"""The RL pieces work from the installed package alone (issue 9): ``vservo_gym.rl`` loads the
shipped agents and adapts the native vector env to SB3 outside the repository."""
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parents[1]

# run from a temp dir without the repository on the path: only the installed vservo_gym
_OUTSIDE = r'''
import json, sys
import numpy as np
try:
    import baselines
    sys.exit("baselines is importable: " + str(baselines.__path__))
except ModuleNotFoundError:
    pass
import torch
torch.set_num_threads(1)
import gymnasium as gym
import vservo_gym
from vservo_gym.rl.zoo import load
out = {"vservo_gym": vservo_gym.__file__}

agent = load("ppo_park", sys.argv[1])
env = gym.make("vservo/ParkingBenchmark-v1")
obs, _ = env.reset(seed=20_000_000)
action, _ = agent.predict(obs, episode_start=True)
out["action"] = np.asarray(action).tolist()

from stable_baselines3 import PPO
from vservo_gym.rl import SB3VecEnv
envs = gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=4, vectorization_mode="vector_entry_point")
model = PPO("MlpPolicy", SB3VecEnv(envs), n_steps=64, batch_size=128, n_epochs=1, seed=0, device="cpu").learn(512)
out["ppo_steps"] = int(model.num_timesteps)

# the agent's model on the adapter (agent_vec_env: its ObsSpec, its frozen VecNormalize statistics)
from stable_baselines3.common.evaluation import evaluate_policy
from vservo_gym.rl import agent_vec_env
make = lambda: gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=4, vectorization_mode="vector_entry_point",
                            autoreset_mode="same_step")
venv, raw = agent_vec_env(agent, make()), make()
venv.seed(7)
flat, (obs, _) = venv.reset(), raw.reset(seed=7)
gap, start = 0.0, np.ones(4, bool)
for _ in range(60):  # model on the adapter == Agent.predict on the raw observation, step by step
    a_model = agent.model.predict(flat, deterministic=True)[0]
    a_agent = agent.predict(obs, episode_start=start)[0]
    gap = max(gap, float(np.abs(agent.spec.to_command(a_model) - a_agent).max()))
    flat, _, done, _ = venv.step(a_model)
    obs, _, term, trunc, _ = raw.step(a_agent)
    start = term | trunc
    assert (start == done).all()
out["action_gap"] = gap
rewards, lengths = evaluate_policy(agent.model, agent_vec_env(agent, make()), n_eval_episodes=4, return_episode_rewards=True)
out["eval_episodes"] = len(rewards)
out["eval_lengths"] = [int(n) for n in lengths]
print(json.dumps(out))
'''


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("outside")
    env = dict(os.environ)
    keep = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and Path(p).resolve() != ROOT]
    env["PYTHONPATH"] = os.pathsep.join(keep)
    agent = str(ROOT / "baselines" / "candidates" / "ppo_park.zip")  # 0.6.0 ships no agent
    r = subprocess.run([sys.executable, "-c", _OUTSIDE, agent], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_shipped_agent_loads_and_predicts_without_the_repository(outside):
    assert outside["vservo_gym"].endswith(os.path.join("vservo_gym", "__init__.py"))  # the install; `import baselines` failed there
    a = np.asarray(outside["action"])
    assert a.shape == (2,) and np.isfinite(a).all()


def test_sb3_ppo_trains_on_the_adapter_over_a_benchmark_vector_env(outside):
    assert outside["ppo_steps"] == 512


def test_evaluate_policy_of_a_loaded_agent_matches_its_predict(outside):
    assert outside["action_gap"] < 1e-5
    assert outside["eval_episodes"] == 4 and all(1 <= n <= 1000 for n in outside["eval_lengths"])


# --------------------------------------------------------------------------- in process
def test_adapter_checks_its_inputs_and_switches_to_same_step_autoreset():
    import gymnasium as gym

    from vservo_gym.rl import ObsSpec, SB3VecEnv

    envs = gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=2, vectorization_mode="vector_entry_point")
    assert envs.unwrapped.autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP
    venv = SB3VecEnv(envs)
    assert envs.unwrapped.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP
    assert venv.reset().shape == (2, venv.obs_spec.dim) and venv.obs_spec.n_features == 4
    with pytest.raises(ValueError, match="n_features"):
        SB3VecEnv(envs, ObsSpec(n_features=3))
    with pytest.raises(TypeError, match="ParkingVectorEnv"):
        SB3VecEnv(gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=2, vectorization_mode="sync"))
    with pytest.raises(TypeError, match="env kwargs"):
        SB3VecEnv(envs, scene="random")


def test_vector_env_autoreset_mode_can_be_set_and_needs_a_reset():
    import gymnasium as gym
    from gymnasium.error import ResetNeeded

    envs = gym.make_vec("vservo/Parking-v1", num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=2)
    envs.reset(seed=0)
    envs.unwrapped.autoreset_mode = "same_step"
    with pytest.raises(ResetNeeded):
        envs.step(np.zeros((2, 2), np.float32))
    envs.reset(seed=0)
    envs.step(np.zeros((2, 2), np.float32))
    *_, trunc, info = envs.step(np.zeros((2, 2), np.float32))
    assert trunc.all() and "final_obs" in info
    with pytest.raises(ValueError, match="autoreset_mode"):
        envs.unwrapped.autoreset_mode = "disabled"


@pytest.mark.parametrize("module", ["vservo_gym.rl.sb3", "baselines.common"])
def test_safe_loader_maps_both_mirror_policy_modules(tmp_path, module):
    from vservo_gym.rl import MirrorPolicy, zoo

    d = tmp_path / "agent"
    d.mkdir()
    src = ROOT / "baselines" / "candidates"
    shutil.copy(src / "ppo_park.json", d / "ppo_park.json")
    with zipfile.ZipFile(src / "ppo_park.zip") as zin, zipfile.ZipFile(d / "ppo_park.zip", "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "data":
                meta = json.loads(data)
                meta["policy_class"]["__module__"] = module
                data = json.dumps(meta).encode()
            zout.writestr(name, data)
    assert isinstance(zoo.load("ppo_park", d).model.policy, MirrorPolicy)


def test_baselines_holds_no_re_export_shims():
    """issue 18: the pure re-export modules of baselines/ are gone; what is left is training code."""
    import vservo_gym.rl as rl
    from baselines import common
    from vservo_gym.rl import sb3, zoo

    for shim in ("compare", "compare_ray", "distributed", "motion", "stats", "safe_io", "report", "zoo"):
        assert not (ROOT / "baselines" / f"{shim}.py").exists(), shim
    assert not {"ObsSpec", "CommandTracker", "MotionTracker", "ParkingRLWrapper", "MirrorPolicy"} & set(common.__all__)
    assert issubclass(common.SB3VecEnv, sb3.SB3VecEnv)
    assert zoo.load is rl.load and zoo.AGENTS_DIR == rl.AGENTS_DIR == ROOT / "vservo_gym" / "rl" / "agents"
    assert rl.shipped_agents() == [] and rl.AGENTS_DIR.is_dir()  # 0.6.0 ships no agent: none parks 90 % on v1
