"""Bit-identity fingerprint of what the project produces: trajectories, images and agent actions.

A refactor that claims "no number changes" is checked by recording this fingerprint before
and comparing after (``--check``).  Per benchmark setting and policy it hashes every step's
observation, action, reward, done flag, pose and applied command of the measured episodes
(held-out seeds ``FINGERPRINT_SEED + k``, not the test seeds), plus rendered frames and pixel
observations of a few episodes.  The hashes are of the raw bytes: one bit of difference in
any array of any step shows.

    python benchmarks/fingerprint.py --out results/fingerprint.json          # record
    python benchmarks/fingerprint.py --check results/fingerprint.json        # compare

Episodes: 4 settings x (analytic, planner, pbvs, zero, agent) x ``--episodes`` (default 20) = 400,
each up to the 1000-step limit.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import vservo_gym
from vservo_gym.envs.benchmark import SETTINGS
from vservo_gym.tools import rollout

FINGERPRINT_SEED = 770_000  #: held out: far from the train, validation and test seeds
POLICIES = ("analytic", "planner", "pbvs", "zero")
AGENT = Path(__file__).resolve().parent.parent / "baselines" / "candidates" / "ppo_park.zip"


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = arrays[key]
        if isinstance(a, dict):
            h.update(_digest(a).encode())
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{key}:{a.dtype}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _policy(name: str, envs):
    if name == "agent":
        from vservo_gym.rl.zoo import load

        return load("ppo_park", AGENT)
    from vservo_gym.tools.evaluation import make_policy

    return make_policy(name, envs)


def trajectories(episodes: int) -> dict[str, str]:
    out = {}
    for setting, bench in SETTINGS.items():
        for name in (*POLICIES, "agent"):
            envs = gym.make_vec(vservo_gym.ENV_ID, num_envs=episodes, vectorization_mode="vector_entry_point",
                                **bench.kwargs()).unwrapped
            trace = rollout.Trace()
            rollout.run(_policy(name, envs), envs, [FINGERPRINT_SEED + k for k in range(episodes)], [trace])
            out[f"{setting}/{name}"] = _digest(trace.arrays())
            envs.close()
    return out


def images(episodes: int = 2, steps: int = 30) -> dict[str, str]:
    out = {}
    for obs_mode in ("image", "frontend"):
        env = gym.make(vservo_gym.ENV_ID, scene="random", observation=obs_mode, render_mode="rgb_array")
        frames = {}
        for k in range(episodes):
            obs, _ = env.reset(seed=FINGERPRINT_SEED + k)
            rows = [obs]
            for t in range(steps):
                obs, *_ = env.step(np.array([0.1, 0.05 * np.sin(t)], np.float32))
                rows.append(obs)
            frames[f"obs{k}"] = {key: np.array([r[key] for r in rows]) for key in rows[0]}
            frames[f"render{k}"] = env.render()
        out[f"images/{obs_mode}"] = _digest(frames)
        env.close()
    return out


def single_envs(episodes: int = 3) -> dict[str, str]:
    """The single env's own path (``step_one``) and the goal env, driven by the analytic policy."""
    from vservo_gym.tools.evaluation import make_policy

    out = {}
    for env_id in (vservo_gym.BENCHMARK_IDS["benchmark"], "vservo/ParkingGoal-v1"):
        env = gym.make(env_id)
        rows = []
        for k in range(episodes):
            policy = make_policy("analytic", env) if env_id != "vservo/ParkingGoal-v1" else None
            obs, info = env.reset(seed=FINGERPRINT_SEED + k)
            start = True
            for _ in range(300):
                if policy is None:
                    action = np.array([0.2, -0.1], np.float32)
                else:
                    action, _ = policy.predict(obs, episode_start=np.array(start), deterministic=True)
                start = False
                obs, reward, term, trunc, info = env.step(action)
                rows.append(np.concatenate([np.ravel(np.asarray(obs[key], float)) for key in sorted(obs)]
                                           + [np.asarray(info["pose"], float), [reward, term, trunc]]))
                if term or trunc:
                    break
        out[f"single/{env_id}"] = _digest({"rows": np.concatenate(rows)})
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", help="write the fingerprint here")
    g.add_argument("--check", help="compare with this recorded fingerprint")
    p.add_argument("--episodes", type=int, default=20, help="episodes per setting and policy")
    args = p.parse_args(argv)
    fp = {"episodes": args.episodes, **trajectories(args.episodes), **images(), **single_envs()}
    if args.out:
        from vservo_gym.tools.atomic import write_text

        write_text(args.out, json.dumps(fp, indent=1, sort_keys=True) + "\n")
        print(f"wrote {args.out}: {len(fp) - 1} hashes")
        return 0
    ref = json.loads(Path(args.check).read_text())
    differ = sorted(k for k in ref.keys() | fp.keys() if ref.get(k) != fp.get(k))
    for k in differ:
        print(f"DIFFERS {k}")
    print(f"{len(ref) - len(differ)} of {len(ref)} identical")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
