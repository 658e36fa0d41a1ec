"""RL Zoo (rl_zoo3) as a real client: the shipped hyperparameter files run unchanged through
``rl_zoo3.train``, ``rl_zoo3.enjoy`` and ``rl_zoo3.train -optimize`` (tiny budgets, subprocesses),
plus in-process checks of the wrapper, the curriculum callback and the mirror policy they use."""
from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")
if importlib.util.find_spec("rl_zoo3") is None:  # not imported here: rl_zoo3 patches gymnasium's TimeLimit process-wide
    pytest.skip("rl_zoo3 is not installed", allow_module_level=True)

import gymnasium as gym  # noqa: E402
import yaml  # noqa: E402

import vservo_gym  # noqa: E402
from vservo_gym.rl.obs import ObsSpec, ParkingRLWrapper  # noqa: E402
from vservo_gym.rl.zoo_compat import HYPERPARAMS_DIR, ObsSpecBox, ToleranceCurriculum, ZooObsWrapper  # noqa: E402

ENV = "vservo/ParkingBenchmark-v1"
ZOO_NAME = "vservo-ParkingBenchmark-v1"  # RL Zoo's folder name for the id
ZOO_KEYS = {"n_timesteps", "policy", "n_envs", "normalize", "env_wrapper", "callback", "policy_kwargs", "env_kwargs"}
ALGO_KEYS = {
    "ppo": {"n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "learning_rate", "ent_coef", "clip_range", "max_grad_norm"},
    "sac": {"learning_rate", "buffer_size", "batch_size", "learning_starts", "gamma", "tau", "train_freq", "gradient_steps", "ent_coef"},
}
TINY = ["--device", "cpu", "--num-threads", "1", "--seed", "0", "--gym-packages", "vservo_gym"]


def _zoo(module: str, *args: str, cwd: Path, timeout: float = 240) -> str:
    proc = subprocess.run([sys.executable, "-m", f"rl_zoo3.{module}", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"rl_zoo3.{module} exited {proc.returncode}:\n{out[-4000:]}"
    return out


def _train(algo: str, log: Path, *extra: str) -> str:
    return _zoo("train", "--algo", algo, "--env", ENV, "--conf-file", str(HYPERPARAMS_DIR / f"{algo}.yml"), "-f", str(log),
                "--eval-freq", "-1", *TINY, *extra, cwd=log.parent)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """One tiny PPO run of the shipped ppo.yml: (log folder, its output)."""
    log = tmp_path_factory.mktemp("zoo") / "logs"
    out = _train("ppo", log, "-n", "512", "--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64")
    return log, out


# ------------------------------------------------------------------ the shipped files
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_shipped_files_use_standard_rl_zoo_keys_for_every_benchmark_id(algo):
    data = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())
    assert set(vservo_gym.BENCHMARK_IDS.values()) <= set(data)
    for env_id, block in data.items():
        assert set(block) <= ZOO_KEYS | ALGO_KEYS[algo], f"{env_id}: non-RL-Zoo keys {set(block) - ZOO_KEYS - ALGO_KEYS[algo]}"
        assert "env_kwargs" not in block or env_id == "vservo/Parking-v1"  # benchmark ids are defined by their id
        wrapper = block["env_wrapper"][0]["vservo_gym.rl.zoo_compat.ZooObsWrapper"]
        assert wrapper == {"command": True, "log_diff": 0.01, "motion": True}  # ppo_motion.yml / sac_motion.yml
        assert block["normalize"].startswith("dict(norm_obs=True")


# ------------------------------------------------------------------ the package's RL Zoo names
def test_zoo_wrapper_is_the_parking_rl_wrapper_on_the_env_config():
    spec = ObsSpec.from_parking_config(gym.make(ENV).unwrapped.config, log_diff=0.01, motion=True)
    zoo, ref = ZooObsWrapper(gym.make(ENV), log_diff=0.01, motion=True), ParkingRLWrapper(gym.make(ENV), spec)
    assert isinstance(zoo.observation_space, ObsSpecBox) and zoo.observation_space.obs_spec == spec
    assert zoo.observation_space == spec.space() and zoo.observation_space.shape == (42,)
    (a, _), (b, _) = zoo.reset(seed=3), ref.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    for action in ([0.5, 0.2], [1.0, -1.0], [-0.3, 0.0]):
        a, ra, *_ = zoo.step(action)
        b, rb, *_ = ref.step(action)
        np.testing.assert_array_equal(a, b)
        assert ra == rb


def test_tolerance_curriculum_sets_the_training_envs_config_by_budget_fraction():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(ENV, n_envs=2, seed=0, wrapper_class=ZooObsWrapper)
    seen = []

    class Spy(ToleranceCurriculum):
        def _update(self) -> None:
            super()._update()
            seen.append((self.model.num_timesteps, venv.envs[0].unwrapped.config.position_tol, venv.envs[1].unwrapped.config.heading_tol))

    cb = Spy([[0.5, {"position_tol": 0.1, "heading_tol": 0.05}], [0.0, {"position_tol": 0.3, "heading_tol": 0.2}]])
    PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu").learn(128, callback=cb)
    assert seen[0] == (0, 0.3, 0.2)
    assert all(p == 0.3 for t, p, _ in seen if t < 64) and all((p, h) == (0.1, 0.05) for t, p, h in seen if t >= 64)
    with pytest.raises(ValueError, match="fraction"):
        ToleranceCurriculum([[1.5, {"position_tol": 0.1}]])


def test_mirror_policy_reads_its_mirror_sign_from_the_wrapper_space():
    from stable_baselines3 import PPO

    from vservo_gym.rl.sb3 import MirrorPolicy

    env = ZooObsWrapper(gym.make(ENV), log_diff=0.01, motion=True)
    model = PPO(MirrorPolicy, env, n_steps=16, batch_size=16, device="cpu")
    np.testing.assert_array_equal(model.policy.obs_sign.numpy(), env.obs_spec.mirror_sign())
    with pytest.raises(ValueError, match="mirror_sign"):
        PPO(MirrorPolicy, ParkingRLWrapper(gym.make(ENV), env.obs_spec), device="cpu")


# ------------------------------------------------------------------ rl_zoo3 itself
def test_rl_zoo_train_runs_the_shipped_ppo_file(ppo_run):
    from stable_baselines3 import PPO

    from vservo_gym.rl.sb3 import MirrorPolicy

    log, out = ppo_run
    run = log / "ppo" / f"{ZOO_NAME}_1"
    model = PPO.load(run / f"{ZOO_NAME}.zip", device="cpu")
    assert model.num_timesteps >= 512 and isinstance(model.policy, MirrorPolicy)
    assert model.observation_space.shape == (42,) and model.n_envs == 2
    assert (run / ZOO_NAME / "vecnormalize.pkl").is_file()  # normalize: true on the flat Box
    config = yaml.load((run / ZOO_NAME / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert "vservo_gym.rl.zoo_compat.ToleranceCurriculum" in str(dict(config)["callback"])


def test_rl_zoo_enjoy_replays_the_trained_agent(ppo_run):
    log, _ = ppo_run
    out = _zoo("enjoy", "--algo", "ppo", "--env", ENV, "--gym-packages", "vservo_gym", "-f", str(log), "--exp-id", "1",
               "--no-render", "-n", "1100", "--deterministic", "--device", "cpu", "--num-threads", "1", cwd=log.parent)
    assert "Loading running average" in out  # the run's VecNormalize statistics
    episodes = re.search(r"^(\d+) Episodes$", out, re.M)
    assert episodes and int(episodes.group(1)) >= 1, out[-2000:]  # 1100 steps: at least one episode (1000-step limit)
    lengths = [int(n) for n in re.findall(r"^Episode Length (\d+)$", out, re.M)]
    assert lengths and all(1 <= n <= vservo_gym.MAX_EPISODE_STEPS for n in lengths)
    assert re.search(r"^Success rate: [\d.]+%$", out, re.M)


def test_rl_zoo_train_runs_the_shipped_sac_file(tmp_path):
    from stable_baselines3 import SAC

    log = tmp_path / "logs"
    _train("sac", log, "-n", "200", "--hyperparams", "n_envs:1", "learning_starts:100", "batch_size:32", "gradient_steps:1")
    model = SAC.load(log / "sac" / f"{ZOO_NAME}_1" / f"{ZOO_NAME}.zip", device="cpu")
    assert model.num_timesteps >= 200 and model.observation_space.shape == (42,)


def test_rl_zoo_optimize_runs_a_tiny_study(tmp_path):
    pytest.importorskip("pandas")  # the study's report
    log = tmp_path / "logs"
    # seed 15: the random sampler's first 2 PPO draws have rollouts of 64 and 128 steps (cheap trials)
    out = _zoo("train", "--algo", "ppo", "--env", ENV, "--conf-file", str(HYPERPARAMS_DIR / "ppo.yml"), "-f", str(log),
               "--device", "cpu", "--num-threads", "1", "--seed", "15", "--gym-packages", "vservo_gym",
               "-n", "512", "--hyperparams", "n_envs:1", "--eval-env-kwargs", "max_episode_steps:200",
               "-optimize", "--n-trials", "2", "--n-jobs", "1", "--sampler", "random", "--pruner", "none",
               "--n-evaluations", "1", "--eval-episodes", "2", "--no-optim-plots", cwd=tmp_path)
    assert "Number of finished trials:  2" in out
    reports = list((log / "ppo").glob(f"report_{ZOO_NAME}_2-trials-512-random-none_*.csv"))
    assert len(reports) == 1
    import pandas as pd

    trials = pd.read_csv(reports[0])
    assert len(trials) == 2 and set(trials["state"]) == {"COMPLETE"} and trials["value"].notna().all()
    assert {"params_learning_rate", "params_n_steps_pow", "params_net_arch"} <= set(trials.columns)


def test_readme_rl_zoo_commands_name_the_shipped_files():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    commands = re.findall(r"^python -m rl_zoo3\.(\w+) .*?(?=^python|^```)", text, re.M | re.S)
    assert commands == ["train", "enjoy", "train"]
    confs = re.findall(r"--conf-file (\S+)", text)
    assert confs and all((Path(__file__).resolve().parents[1] / c).resolve() == HYPERPARAMS_DIR / "ppo.yml" for c in confs)
    assert "--no-render" in text and "-optimize" in text and "--gym-packages vservo_gym" in text
