"""The agent loader, moved to :mod:`vservo_gym.rl.zoo` (the installed package: ``from
vservo_gym.rl.zoo import load; agent = load(name, path)``) and re-exported here, plus its CLI.

``python -m baselines.zoo ppo --episodes 200`` evaluates an agent (:func:`evaluate`) on the
benchmark's test seeds (from 20,000,000; :mod:`vservo_gym.envs.benchmark`).
"""
from __future__ import annotations

import argparse
import json

from vservo_gym.envs.benchmark import TEST_SEED
from vservo_gym.rl.zoo import AGENTS_DIR, Agent, _resolve, evaluate, load, save_sidecar, shipped_agents

__all__ = ["Agent", "load", "save_sidecar", "evaluate", "AGENTS_DIR", "shipped_agents"]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m baselines.zoo", description="Evaluate an agent on held-out seeds of vservo/Parking-v1")
    p.add_argument("name", nargs="?", default="ppo", help="a shipped agent (vservo_gym/rl/agents/<name>.zip; default: ppo)")
    p.add_argument("--path", default=None, help="a .zip (with its .json) instead of a shipped agent")
    p.add_argument("--episodes", type=int, default=200, help="episodes, one per seed (default: 200)")
    p.add_argument("--seed", type=int, default=TEST_SEED, help="seed of episode 0 (default: the benchmark's test seeds)")
    p.add_argument("--env-kwargs", default=None, help="JSON dict overriding the agent's env kwargs")
    p.add_argument("--trust", action="store_true", help="load with SB3's unpickling loader (only for files you trust)")
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    if a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    try:
        env_kwargs = json.loads(a.env_kwargs) if a.env_kwargs else None
        if env_kwargs is not None and not isinstance(env_kwargs, dict):
            raise ValueError("--env-kwargs must be a JSON object")
        agent = load(a.name, a.path, trust=a.trust)
    except (FileNotFoundError, ValueError) as exc:
        p.error(str(exc))
    res = evaluate(agent, a.episodes, a.seed, env_kwargs)
    summary = {"agent": agent.name, "path": str(_resolve(a.name, a.path)[0]), "algo": agent.algo}
    summary.update({k: v for k, v in res.items() if not isinstance(v, list) or k == "seeds"})
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
