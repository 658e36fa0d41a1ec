"""Train a PPO agent from pixels: SB3's ``CnnPolicy`` (NatureCNN) on the camera image and the
desired image of the benchmark (``observation="image"``, 6 channels, :mod:`vservo_gym.rl.pixels`).

    python -m baselines.pixels --timesteps 600000 --out runs/ppo_pixels [--ship]

Checkpoints (``ckpt_<steps>.zip``) every ``--checkpoint`` steps, an evaluation on the
validation seeds (``VALIDATION_SEED + k``) at each, the best by success rate kept as
``best.zip``; ``--ship`` copies the best into ``vservo_gym/rl/agents/ppo_pixels.zip`` with its
sidecar and updates ``SHA256SUMS``.  Training envs are seeded from ``TRAIN_SEED``.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any


from vservo_gym.envs.benchmark import BENCHMARK, TRAIN_SEED, VALIDATION_SEED
from vservo_gym.rl.pixels import PIXEL_ENV_ID, PIXEL_ENV_KWARGS, load_pixel_agent, pixel_vec_env, sidecar
from vservo_gym.tools.atomic import write_text
from vservo_gym.tools.outputs import check_folder


def evaluate_success(agent: Any, env_kwargs: dict[str, Any], episodes: int, seed: int) -> float:
    """Success rate of ``agent`` over ``episodes`` benchmark episodes seeded ``seed + k``."""
    from vservo_gym.tools.evaluation import evaluate

    res = evaluate(lambda envs: agent, BENCHMARK.kwargs(**env_kwargs), episodes, seed=seed,
                   num_envs=min(episodes, 32), progress=False)
    return float(res.summary()["success_rate"])


def train(timesteps: int, out: Path, n_envs: int = 16, size: int = 64, checkpoint: int = 100_000, eval_episodes: int = 50,
          seed: int = 0, ship: bool = False, radius: float | None = None) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    env_kwargs: dict[str, Any] = {**PIXEL_ENV_KWARGS, "image_size": (size, size)}
    if radius is not None:  # larger discs: a 3 cm disc 2.5 m away is under a pixel across at 64x64
        from vservo_gym.vision.pixels import ImageOptions

        env_kwargs["image_options"] = ImageOptions(radius=radius)
    venv = pixel_vec_env(n_envs, PIXEL_ENV_ID, **env_kwargs)
    venv.seed(TRAIN_SEED)
    model = PPO("CnnPolicy", venv, n_steps=128, batch_size=256, n_epochs=4, learning_rate=2.5e-4, gamma=0.99, gae_lambda=0.95,
                ent_coef=0.005, clip_range=0.2, seed=seed, device="cpu", verbose=0)
    out.mkdir(parents=True, exist_ok=True)
    history: list[dict[str, Any]] = []
    meta = sidecar(venv.obs_spec, env_kwargs, env_id=PIXEL_ENV_ID, name="ppo_pixels", n_envs=n_envs, seed=seed)  # the env it trains on
    t0 = time.perf_counter()

    class Checkpoints(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next = checkpoint

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next += checkpoint
                record(self.num_timesteps)
            return True

    def record(steps: int) -> None:
        path = out / f"ckpt_{steps}.zip"
        model.save(path)
        write_text(path.with_suffix(".json"), json.dumps(meta, indent=1) + "\n")
        agent = load_pixel_agent(path)
        rate = evaluate_success(agent, env_kwargs, eval_episodes, VALIDATION_SEED)
        history.append({"steps": steps, "success": rate, "wall_s": time.perf_counter() - t0})
        best = max(history, key=lambda h: h["success"])
        if best["steps"] == steps:
            shutil.copy(path, out / "best.zip")
            write_text(out / "best.json", json.dumps({**meta, "steps": steps, "validation_success": rate}, indent=1) + "\n")
        write_text(out / "history.json", json.dumps(history, indent=1) + "\n")
        print(f"[pixels] {steps} steps, {time.perf_counter() - t0:.0f} s: validation success {rate:.2f}", file=sys.stderr, flush=True)

    model.learn(timesteps, callback=Checkpoints())
    if not history or history[-1]["steps"] != model.num_timesteps:
        record(model.num_timesteps)
    if ship:
        from vservo_gym.rl.safe_io import write_checksums
        from vservo_gym.rl.zoo import AGENTS_DIR

        shutil.copy(out / "best.zip", AGENTS_DIR / "ppo_pixels.zip")
        shutil.copy(out / "best.json", AGENTS_DIR / "ppo_pixels.json")
        write_checksums(AGENTS_DIR)
    return {"history": history, "wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.pixels", description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=600_000, help="env steps (default: 600000)")
    p.add_argument("--out", default="runs/ppo_pixels", help="run folder (default: runs/ppo_pixels)")
    p.add_argument("--n-envs", type=int, default=16, help="parallel envs (default: 16)")
    p.add_argument("--size", type=int, default=64, help="image side in px (default: 64)")
    p.add_argument("--checkpoint", type=int, default=100_000, help="steps between checkpoints and evaluations (default: 100000)")
    p.add_argument("--eval-episodes", type=int, default=50, help="validation episodes per evaluation (default: 50)")
    p.add_argument("--seed", type=int, default=0, help="PPO seed (default: 0)")
    p.add_argument("--radius", type=float, default=None, help="disc radius in m (default: the renderer's 0.03)")
    p.add_argument("--ship", action="store_true", help="copy the best checkpoint into vservo_gym/rl/agents as ppo_pixels")
    a = p.parse_args(argv)
    if min(a.timesteps, a.n_envs, a.checkpoint, a.eval_episodes) < 1 or not 36 <= a.size <= 256:
        p.error("--timesteps, --n-envs, --checkpoint, --eval-episodes must be >= 1; --size in [36, 256]")
    try:
        check_folder(a.out, "--out", ("history.json",))
    except ValueError as exc:
        p.error(str(exc))
    res = train(a.timesteps, Path(a.out), a.n_envs, a.size, a.checkpoint, a.eval_episodes, a.seed, a.ship, a.radius)
    print(json.dumps(res["history"][-3:]), f"{res['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
