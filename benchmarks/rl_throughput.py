"""Throughput of PPO training: the shipped recipe on our env beside SB3 PPO on CartPole.

    python benchmarks/rl_throughput.py [--n-envs 64] [--steps 65536] [--rounds 2]
                                       [--config baselines/configs/ppo_park.yml] [--threads 1] [--dummy]

What a user feels: env steps per second of ``model.learn``.  In one process, back to back,
each pair ``--rounds`` times (medians and the median ratio are reported):

* **ours**: PPO with ``--config``'s hyperparameters and training env, as ``python -m
  baselines.train`` builds them (:func:`baselines.common.make_train_env`: the native vector env
  behind :class:`~baselines.common.SB3VecEnv`, the agent's inputs, ``VecNormalize``), its
  ``policy`` (``MirrorPolicy``: the actor-critic run on the observation and its mirror image);
* **CartPole**: SB3 PPO on ``CartPole-v1`` (SB3's ``make_vec_env``: a ``DummyVecEnv``) with the
  same ``n_envs``, ``n_steps``, ``batch_size``, ``n_epochs``, network (``net_arch``) and
  ``VecNormalize``, ``MlpPolicy``;
* **ours, MlpPolicy**: ours with SB3's ``MlpPolicy`` instead of the config's ``MirrorPolicy`` (the
  same network, run once per step instead of twice): how much of the gap is the mirror pass;
* ``--dummy`` adds ours on a ``DummyVecEnv`` of single envs (the slow path, for scale).

Torch and the env get the same thread count, ``--threads`` (as ``baselines.train --threads``
does).  Target: ours >= 0.8x CartPole.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.common import TRAIN_SEED, make_train_env  # noqa: E402
from baselines.train import build_model, load_config  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "baselines" / "configs" / "ppo_park.yml"


def _learn(model, steps: int) -> dict[str, float]:
    t = time.perf_counter()
    model.learn(steps)
    wall = time.perf_counter() - t
    model.get_env().close()
    return {"steps": model.num_timesteps, "wall": wall, "sps": model.num_timesteps / wall}


def ours(block: dict, env_id: str, steps: int, threads: int, native: bool = True) -> dict[str, float]:
    env = make_train_env(dict(block, native_vec_env=native), TRAIN_SEED, env_id, num_threads=threads if native else None)
    return _learn(build_model("ppo", block, env, TRAIN_SEED, None), steps)


def cartpole(block: dict, steps: int) -> dict[str, float]:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines.common import _normalize_kwargs

    env = make_vec_env("CartPole-v1", n_envs=int(block["n_envs"]), seed=TRAIN_SEED)
    kw = _normalize_kwargs(block.get("normalize", False))
    if kw is not None:
        env = VecNormalize(env, **kw)
    same = {k: v for k, v in block.items() if k not in ("policy", "env_kwargs", "curriculum", "policy_kwargs")}
    net = _policy_kwargs(block).get("net_arch")
    same["policy_kwargs"] = {"net_arch": net} if net is not None else {}
    return _learn(build_model("ppo", dict(same, policy="MlpPolicy"), env, TRAIN_SEED, None), steps)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n-envs", type=int, default=None, help="default: the config's n_envs")
    p.add_argument("--steps", type=int, default=65536, help="env steps per training run")
    p.add_argument("--rounds", type=int, default=2, help="pairs of runs (medians are reported)")
    p.add_argument("--config", default=str(CONFIG))
    p.add_argument("--threads", type=int, default=1, help="torch threads and the env's num_threads (default: 1)")
    p.add_argument("--dummy", action="store_true", help="also ours on a DummyVecEnv of single envs")
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    env_id, block = load_config(a.config)
    if a.n_envs:
        block["n_envs"] = a.n_envs
    ours(block, env_id, 2 * int(block["n_envs"]) * int(block["n_steps"]), a.threads)  # warm up: kernels loaded, torch started
    runs: dict[str, list[dict[str, float]]] = {"ours": [], "mlp": [], "cartpole": [], "dummy": []}
    mlp = dict(block, policy="MlpPolicy")
    for _ in range(a.rounds):
        runs["cartpole"].append(cartpole(block, a.steps))
        runs["ours"].append(ours(block, env_id, a.steps, a.threads))
        runs["mlp"].append(ours(mlp, env_id, a.steps, a.threads))
        if a.dummy:
            runs["dummy"].append(ours(block, env_id, a.steps, a.threads, native=False))
    ratio = float(np.median([o["sps"] / c["sps"] for o, c in zip(runs["ours"], runs["cartpole"])]))
    print(f"PPO training throughput: {Path(a.config).name} ({env_id}), n_envs={block['n_envs']}, n_steps={block['n_steps']}, "
          f"batch_size={block.get('batch_size')}, n_epochs={block.get('n_epochs')}, {a.steps} steps per run, "
          f"{a.threads} torch/env thread(s), medians of {a.rounds}")
    print("| training | env steps/s | ratio |")
    print("|---|---|---|")
    names = {"cartpole": "SB3 PPO, CartPole-v1 (DummyVecEnv, MlpPolicy)", "ours": f"PPO, {env_id} native ({block.get('policy')})",
             "mlp": f"PPO, {env_id} native (MlpPolicy)",
             "dummy": f"PPO, {env_id} DummyVecEnv ({block.get('policy')})"}
    for k, rs in runs.items():
        if rs:
            sps = float(np.median([r["sps"] for r in rs]))
            rel = "" if k == "cartpole" else f"{sps / float(np.median([r['sps'] for r in runs['cartpole']])):.2f}x CartPole"
            print(f"| {names[k]} | {sps:,.0f} | {rel} |")
    print(f"target ours >= 0.8x CartPole: {ratio:.2f}x, {'met' if ratio >= 0.8 else 'MISSED'}")
    return 0


def _policy_kwargs(block: dict) -> dict:
    from baselines.train import _hyperparams

    return dict(_hyperparams({"policy_kwargs": block.get("policy_kwargs")}).get("policy_kwargs") or {})


if __name__ == "__main__":
    sys.exit(main())
