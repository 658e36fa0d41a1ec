"""The package as a new user gets it: the built wheel installed into a fresh venv in a folder
outside the repository, then what a user runs first (issue 9's "done when"):

1. a benchmark id in SB3 PPO on the vector adapter;
2. ``load`` of an agent file (0.6.0 ships none: ``baselines/candidates/ppo_park.zip``) + SB3's ``evaluate_policy``;
3. ``vservo-gym evaluate --policy ppo``;
4. ``rl_zoo3.train`` + ``rl_zoo3.enjoy`` on the shipped hyperparameter file;
5. ``vservo-gym compare`` on a local 2-worker Ray.

In the test the fresh venv gets the wheel with ``--no-deps`` and borrows the dependencies of
the test's own environment through a ``.pth`` path (no download: the suite stays offline and
short); the repository is on no path and the current folder is a temporary one, so the
package, its data files (agents, RL Zoo files) and its entry point must all come from the
wheel.  ``python tests/test_clean_install.py --pypi`` does the same with the dependencies
installed from PyPI (``torch==2.13.0`` first, then ``<wheel>[rl,ray,zoo]``): the full check,
minutes of downloads.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = "vservo/ParkingBenchmark-v1"

AGENT = ROOT / "baselines" / "candidates" / "ppo_park.zip"  # an agent file (0.6.0 ships none that parks 90 %)
SB3_PPO = """
import gymnasium as gym, vservo_gym
from stable_baselines3 import PPO
from vservo_gym.rl import SB3VecEnv
envs = gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=4, vectorization_mode="vector_entry_point")
model = PPO("MlpPolicy", SB3VecEnv(envs), n_steps=16, batch_size=64, device="cpu").learn(64)
print("trained", model.num_timesteps, "from", vservo_gym.__file__)
"""
LOAD_EVALUATE = """
import sys
import gymnasium as gym, vservo_gym
from stable_baselines3.common.evaluation import evaluate_policy
from vservo_gym.rl import agent_vec_env, load
agent = load("ppo_park", sys.argv[1])
envs = gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=2, vectorization_mode="vector_entry_point")
mean, std = evaluate_policy(agent.model, agent_vec_env(agent, envs), n_eval_episodes=2)
print("evaluated", agent.name, round(float(mean), 3))
"""


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 600) -> str:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if os.environ.get("VSERVO_CLEAN_INSTALL_TIMES"):
        print(f"{time.perf_counter() - t0:6.1f} s  {' '.join(Path(c).name if '/' in c else c for c in cmd[:4])}", file=sys.stderr)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{' '.join(cmd)} exited {proc.returncode}:\n{out[-4000:]}"
    return out


def build_wheel(out: Path) -> Path:
    """``pip wheel`` of a copy of the repository's files (tracked or not ignored), so that the
    build leaves nothing in the checkout (no build isolation: setuptools from this environment)."""
    import shutil

    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    src = out / "src"
    for rel in files.splitlines():
        if (ROOT / rel).is_file() and not rel.startswith(("results/", "notebooks/", "runs/")):
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(src)], out, os.environ.copy())
    (wheel,) = out.glob("vservo_gym-*.whl")
    return wheel


def make_venv(where: Path, wheel: Path, pypi: bool) -> tuple[Path, dict[str, str]]:
    """A fresh venv with the wheel: dependencies from PyPI (``pypi``) or borrowed from this environment."""
    _run([sys.executable, "-m", "venv", str(where)], where.parent, os.environ.copy())
    py = where / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(PATH=f"{where / 'bin'}{os.pathsep}{env.get('PATH', '')}", MPLBACKEND="Agg", RAY_USAGE_STATS_ENABLED="0")
    if pypi:
        _run([str(py), "-m", "pip", "install", "-q", "torch==2.13.0"], where, env, timeout=3600)
        _run([str(py), "-m", "pip", "install", "-q", f"{wheel}[rl,ray,zoo]"], where, env, timeout=3600)
    else:
        _run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], where, env)
        site = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], where, env).strip()
        # a plain path line: the borrowed folder's own .pth files (this checkout's editable install) are not run
        Path(site, "zz_borrowed_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return py, env


def user_session(py: Path, env: dict[str, str], work: Path) -> dict[str, str]:
    """The five first steps, run in ``work``; their outputs by name."""
    cli = str(py.parent / "vservo-gym")
    hp = _run([str(py), "-c", "from vservo_gym.rl.zoo_compat import HYPERPARAMS_DIR as d; print(d / 'ppo.yml')"], work, env).strip()
    zoo = ["--algo", "ppo", "--env", ENV, "--gym-packages", "vservo_gym", "-f", "logs", "--device", "cpu", "--num-threads", "1"]
    out = {
        "where": _run([str(py), "-c", "import vservo_gym; print(vservo_gym.__file__)"], work, env),
        "sb3_ppo": _run([str(py), "-c", SB3_PPO], work, env),
        "load_evaluate": _run([str(py), "-c", LOAD_EVALUATE, str(AGENT)], work, env),
        "evaluate": _run([cli, "evaluate", "--policy", str(AGENT), "--episodes", "2", "--no-progress", "--json", "ppo.json"], work, env),
        "zoo_train": _run([str(py), "-m", "rl_zoo3.train", *zoo, "--conf-file", hp, "-n", "256", "--eval-freq", "-1", "--seed", "0",
                           "--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64"], work, env),
        "zoo_enjoy": _run([str(py), "-m", "rl_zoo3.enjoy", *zoo, "--exp-id", "1", "--no-render", "-n", "200", "--deterministic"], work, env),
        "compare_ray": _run([cli, "compare", "--ray", "local", "--workers", "2", "--grid", "small", "--episodes", "1", "--max-steps", "60",
                             "--policies", "analytic,ppo_park", "--agents-dir", str(AGENT.parent), "--boot", "50", "--no-plots",
                             "--no-progress", "--out", "cmp"], work, env),
    }
    return out


def check(out: dict[str, str], work: Path, site_root: Path) -> None:
    import csv
    import json

    assert Path(out["where"].strip()).is_relative_to(site_root) and not Path(out["where"].strip()).is_relative_to(ROOT)
    assert "trained 64" in out["sb3_ppo"] and "evaluated ppo" in out["load_evaluate"]
    res = json.loads((work / "ppo.json").read_text())
    assert res["policy"] == str(AGENT) and len(res["episodes"]) == 2
    assert (work / "logs" / "ppo" / "vservo-ParkingBenchmark-v1_1" / "vservo-ParkingBenchmark-v1.zip").is_file()
    assert "Loading running average" in out["zoo_enjoy"]
    with open(work / "cmp" / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} == {"analytic", "ppo_park"} and len(rows) == 4  # 2 policies x the small grid's 2 cells


@pytest.mark.slow
@pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in ("stable_baselines3", "ray", "rl_zoo3")),
                    reason="needs the rl, ray and zoo extras in the test environment")
def test_wheel_in_a_fresh_venv_outside_the_repo(tmp_path):
    wheel = build_wheel(tmp_path)
    py, env = make_venv(tmp_path / "venv", wheel, pypi=False)
    work = tmp_path / "user"
    work.mkdir()
    check(user_session(py, env, work), work, tmp_path / "venv")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="the clean-install check, with the dependencies from PyPI (--pypi) or borrowed")
    p.add_argument("--pypi", action="store_true", help="install the dependencies from PyPI into the fresh venv (minutes)")
    p.add_argument("--keep", action="store_true", help="keep the temporary folder and print it")
    a = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="vservo_clean_"))
    wheel = build_wheel(tmp)
    py, env = make_venv(tmp / "venv", wheel, pypi=a.pypi)
    work = tmp / "user"
    work.mkdir()
    out = user_session(py, env, work)
    check(out, work, tmp / "venv")
    print(f"clean install ({'PyPI' if a.pypi else 'borrowed'} dependencies): all {len(out) - 1} steps passed in {work}")
    if not a.keep:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
