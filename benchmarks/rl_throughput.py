"""Throughput of PPO training on the native vector env vs SB3's DummyVecEnv.

    python benchmarks/rl_throughput.py [--n-envs 64] [--steps 65536] [--config baselines/configs/ppo.yml]

Trains PPO with the hyperparameters of ``--config`` (same ``n_envs``, same number of steps,
same seed, 1 torch thread) twice in this process: on :class:`baselines.common.SB3VecEnv`
(one compiled simulator) and on ``DummyVecEnv`` of ``n_envs`` single
``vservo/Parking-v1`` envs (each wrapped in :class:`vservo_gym.rl.obs.ParkingRLWrapper`).
The env's share of training time is the time spent in the VecEnv's ``reset``/``step_wait``
(measured by a wrapper directly around the raw VecEnv, i.e. the simulator plus observation
flattening and the SB3 info dicts, but not VecMonitor/VecNormalize) over the wall time of
``model.learn``.  Prints a table with ratios.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper, VecMonitor, VecNormalize  # noqa: E402

from baselines.common import TRAIN_SEED, SB3VecEnv, _normalize_kwargs, single_env_fn  # noqa: E402
from vservo_gym.rl.obs import ObsSpec  # noqa: E402
from baselines.train import build_model, load_config  # noqa: E402


class TimedVecEnv(VecEnvWrapper):
    """Accumulates the wall time of ``reset`` and ``step_wait`` of the wrapped VecEnv."""

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self.seconds = 0.0
        self.calls = 0

    def reset(self):
        t = time.perf_counter()
        out = self.venv.reset()
        self.seconds += time.perf_counter() - t
        return out

    def step_wait(self):
        t = time.perf_counter()
        out = self.venv.step_wait()
        self.seconds += time.perf_counter() - t
        self.calls += 1
        return out


def run(mode: str, block: dict, n_envs: int, steps: int, seed: int = TRAIN_SEED) -> dict[str, float]:
    """Train PPO for ``steps`` env steps on ``mode`` (``native`` or ``dummy``); timings."""
    env_kwargs = dict(block.get("env_kwargs") or {})
    spec = ObsSpec.from_config(block)
    if mode == "native":
        raw = SB3VecEnv(n_envs, spec, **env_kwargs)
    else:
        raw = DummyVecEnv([single_env_fn("vservo/Parking-v1", env_kwargs, spec) for _ in range(n_envs)])
    raw.seed(seed)
    timed = TimedVecEnv(raw)
    env = VecMonitor(timed)
    kw = _normalize_kwargs(block.get("normalize", False))
    if kw is not None:
        env = VecNormalize(env, **kw)
    blk = dict(block, n_envs=n_envs)
    model = build_model("ppo", blk, env, seed, None)
    t = time.perf_counter()
    model.learn(steps)
    wall = time.perf_counter() - t
    done = model.num_timesteps
    env.close()
    return {"steps": done, "wall": wall, "env": timed.seconds, "sps": done / wall, "env_sps": done / max(timed.seconds, 1e-9)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=65536)
    p.add_argument("--config", default=str(Path(__file__).resolve().parents[1] / "baselines" / "configs" / "ppo.yml"))
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    _, block = load_config(a.config, "vservo/Parking-v1")
    res = {m: run(m, block, a.n_envs, a.steps) for m in ("native", "dummy")}
    print(f"PPO training throughput: n_envs={a.n_envs}, {a.steps} steps, 1 torch thread, config {Path(a.config).name}")
    hdr = f"{'vec env':<28}{'steps':>8}{'wall s':>9}{'steps/s':>10}{'env s':>8}{'env share':>11}{'env steps/s':>13}"
    print(hdr)
    print("-" * len(hdr))
    names = {"native": "SB3VecEnv (native numpy)", "dummy": "DummyVecEnv (single envs)"}
    for m, r in res.items():
        print(f"{names[m]:<28}{r['steps']:>8d}{r['wall']:>9.2f}{r['sps']:>10.0f}{r['env']:>8.2f}{r['env'] / r['wall']:>10.1%}{r['env_sps']:>13.0f}")
    n, d = res["native"], res["dummy"]
    print(f"speedup native/dummy: training {n['sps'] / d['sps']:.1f}x, env steps {n['env_sps'] / d['env_sps']:.1f}x")
    target = "met" if n["env"] / n["wall"] < 0.10 else "NOT met"
    print(f"env share of training time (native): {n['env'] / n['wall']:.1%} (target < 10%: {target})")
    _ = np  # keep numpy imported for users extending the table


if __name__ == "__main__":
    main()
