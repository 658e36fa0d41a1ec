"""Train an SB3 agent on ``vservo/Parking-v0`` (or ``ParkingGoal-v0`` with HER).

    python -m baselines.train --algo ppo --config baselines/configs/ppo.yml \\
        [--env vservo/Parking-v0] [--timesteps N] [--seed S] [--out runs/ppo] [--resume] \\
        [--eval-freq STEPS] [--eval-episodes 100] [--save-freq STEPS] [--ship NAME]

Config files follow the RL Zoo's format: the env id is the top key; under it
``n_timesteps``, ``policy``, ``n_envs``, ``normalize`` (bool or VecNormalize kwargs as a
dict or ``"dict(...)"`` string), ``env_kwargs``, the algorithm's hyperparameters
(``learning_rate: lin_3e-4`` is a linear schedule; ``policy_kwargs``/``replay_buffer_kwargs``
may be ``"dict(...)"`` strings), plus our keys ``native_vec_env`` (default true: the
:class:`~baselines.common.SB3VecEnv` adapter), ``command_obs`` (default true: the last
applied command is an input), ``obs_log_diff`` (> 0: also log-scaled image errors), ``motion_obs`` (the paper's
motion estimate as 4 inputs, :class:`~baselines.common.MotionTracker`),
``policy: MirrorPolicy`` (mirror-equivariant actor-critic, :class:`~baselines.common.MirrorPolicy`),
``reward_shaping`` (training env only: ``{k, r0, step_cost}``, see
:func:`~baselines.common.parking_potential`), ``log_std_min`` (floor on the policy's log std),
``domain_randomization`` (``{field: [low, high]}`` drawn per
episode; uses ``DummyVecEnv``) and ``curriculum`` (``[[fraction_of_budget, {position_tol:
..., heading_tol: ...}], ...]``: tolerances applied to the *training* env from that fraction
on; evaluation always uses the env's defaults unless ``env_kwargs`` set them).

Outputs in ``--out``: ``checkpoints/`` (model, VecNormalize stats, replay buffer for
off-policy algorithms), ``best/best_model.zip`` (+ ``.json``), ``final.zip`` + ``final.json``
(+ ``final_vecnormalize.pkl``), ``evaluations.npz``, ``progress.csv`` and TensorBoard logs
under ``tb/`` when tensorboard is installed.  ``--resume`` restarts from the newest
checkpoint: model, replay buffer, VecNormalize statistics and the step counter
(``reset_num_timesteps=False``).  ``--ship NAME`` copies the final agent to
``baselines/agents/NAME.zip`` + ``NAME.json``.  Training seeds are ``seed + i``;
evaluation uses held-out seeds from 10,000,000 (re-seeded at each evaluation, so every
evaluation sees the same episodes).
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import re
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .common import EVAL_SEED, ObsSpec, make_eval_env, make_train_env
from .zoo import AGENTS_DIR, save_sidecar

__all__ = ["load_config", "build_model", "train", "main"]

_OWN_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "native_vec_env", "command_obs", "obs_log_diff",
             "domain_randomization", "curriculum", "eval_n_envs", "reward_shaping", "log_std_min", "motion_obs")


def _literal(value: Any) -> Any:
    """``"dict(a=1, b=[2, 3])"`` -> dict (the RL Zoo's string form), other values unchanged."""
    if isinstance(value, str) and value.strip().startswith("dict("):
        import torch.nn as nn

        return eval(value, {"__builtins__": {}}, {"dict": dict, "nn": nn, "list": list, "tuple": tuple})  # noqa: S307
    return value


def _schedule(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("lin_"):
        v0 = float(value[4:])
        return lambda progress: progress * v0
    return float(value) if isinstance(value, str) and re.fullmatch(r"[-+0-9.eE]+", value) else value


def load_config(path: str | Path, env_id: str | None = None) -> tuple[str, dict[str, Any]]:
    """``(env_id, block)`` from an RL-Zoo-style YAML (the first env id unless ``env_id``)."""
    data = yaml.safe_load(Path(path).read_text())
    if env_id is None:
        env_id = next(iter(data))
    if env_id not in data:
        raise KeyError(f"{env_id!r} not in {path}; it has {list(data)}")
    block = dict(data[env_id])
    block["normalize"] = _literal(block.get("normalize", False))
    return env_id, block


def _algo_class(algo: str):
    import stable_baselines3 as sb3

    return getattr(sb3, algo.upper())


def _hyperparams(block: dict[str, Any]) -> dict[str, Any]:
    hp = {k: v for k, v in block.items() if k not in _OWN_KEYS}
    for k in ("policy_kwargs", "replay_buffer_kwargs", "train_freq"):
        if k in hp:
            hp[k] = _literal(hp[k])
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    for k in ("learning_rate", "clip_range"):
        if k in hp:
            hp[k] = _schedule(hp[k])
    if hp.get("replay_buffer_class") == "HerReplayBuffer":
        from stable_baselines3 import HerReplayBuffer

        hp["replay_buffer_class"] = HerReplayBuffer
    if "action_noise" in hp:  # "normal_0.1"
        hp["action_noise"] = _action_noise(hp["action_noise"])
    return hp


def _action_noise(spec: str):
    from stable_baselines3.common.noise import NormalActionNoise

    kind, sigma = str(spec).split("_")
    if kind != "normal":
        raise ValueError(f"action_noise {spec!r}: only 'normal_<sigma>' is supported")
    return NormalActionNoise(np.zeros(2), float(sigma) * np.ones(2))


def _goal_envs(env_id: str, block: dict[str, Any], n_envs: int, seed: int):
    """``DummyVecEnv`` of ``ParkingGoal-v0`` (HER needs dict obs and ``compute_reward``)."""
    import gymnasium as gym
    from gymnasium.wrappers import RescaleAction
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    def make() -> gym.Env:
        env = gym.make(env_id, **dict(block.get("env_kwargs") or {}))
        lo, hi = env.action_space.low, env.action_space.high
        if not (np.allclose(lo, -1) and np.allclose(hi, 1)):
            env = RescaleAction(env, -1.0, 1.0)
        return env

    venv = DummyVecEnv([make for _ in range(n_envs)])
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("is_success",))


def make_envs(env_id: str, block: dict[str, Any], seed: int):
    """(train_env, eval_env) for a config block."""
    if env_id == "vservo/Parking-v0":
        return make_train_env(block, seed, env_id), make_eval_env(block, int(block.get("eval_n_envs", 20)), EVAL_SEED, env_id)
    return _goal_envs(env_id, block, int(block.get("n_envs", 1)), seed), _goal_envs(env_id, block, int(block.get("eval_n_envs", 10)), EVAL_SEED)


def build_model(algo: str, block: dict[str, Any], env: Any, seed: int, tb_log: str | None):
    cls = _algo_class(algo)
    policy, hp = block.get("policy", "MlpPolicy"), _hyperparams(block)
    if policy == "MirrorPolicy":  # mirror-equivariant actor-critic (baselines.common.MirrorPolicy)
        from .common import MirrorPolicy

        policy = MirrorPolicy
        hp["policy_kwargs"] = {**dict(hp.get("policy_kwargs") or {}), "mirror_sign": ObsSpec.from_config(block).mirror_sign().tolist()}
    return cls(policy, env, seed=seed, tensorboard_log=tb_log, device="cpu", verbose=0, **hp)


# --------------------------------------------------------------------------- callbacks
def _callbacks(out: Path, block: dict[str, Any], env_id: str, eval_env: Any, total: int, args: argparse.Namespace, n_envs: int):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
    from tqdm import tqdm

    class TqdmCallback(BaseCallback):
        """Progress bar over env steps (SB3's ``progress_bar=True`` needs ``rich``)."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=self.model.num_timesteps, unit="step", dynamic_ncols=True, mininterval=5.0)

        def _on_step(self) -> bool:
            self.bar.update(self.model.num_timesteps - self.bar.n)  # redraws at most every mininterval
            return True

        def _on_training_end(self) -> None:
            self.bar.n = self.model.num_timesteps
            self.bar.close()

    class CurriculumCallback(BaseCallback):
        """Apply ``curriculum`` tolerance stages to the training env's simulator config."""

        def __init__(self, stages: list[tuple[float, dict[str, Any]]]) -> None:
            super().__init__()
            self.stages = sorted((float(f), dict(kw)) for f, kw in stages)
            self.applied = -1

        def _on_step(self) -> bool:
            frac = self.model.num_timesteps / max(total, 1)
            idx = max((i for i, (f, _) in enumerate(self.stages) if frac >= f), default=-1)
            if idx != self.applied and idx >= 0:
                self.applied = idx
                self._apply(self.stages[idx][1])
            return True

        def _apply(self, kw: dict[str, Any]) -> None:
            from stable_baselines3.common.vec_env import VecEnvWrapper

            from .common import SB3VecEnv

            venv = self.training_env
            while isinstance(venv, VecEnvWrapper):
                venv = venv.venv
            targets = [venv.venv.unwrapped] if isinstance(venv, SB3VecEnv) else [e.unwrapped for e in venv.envs]
            for t in targets:
                cfg = dataclasses.replace(t.config, **kw)
                t.config = cfg
            tqdm.write(f"[curriculum] step {self.model.num_timesteps}: {kw}")

    class LogStdFloor(BaseCallback):
        """Clamp a Gaussian policy's state-independent ``log_std`` from below before each
        rollout (keeps PPO exploring; evaluation is deterministic)."""

        def __init__(self, floor: float) -> None:
            super().__init__()
            self.floor = floor

        def _on_rollout_start(self) -> None:
            import torch

            log_std = getattr(self.model.policy, "log_std", None)
            if isinstance(log_std, torch.nn.Parameter):
                with torch.no_grad():
                    log_std.clamp_(min=self.floor)

        def _on_step(self) -> bool:
            return True

    class ReseedEval(EvalCallback):
        """EvalCallback that re-seeds the held-out env before each evaluation and writes
        the best model's sidecar json."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(EVAL_SEED)
            best = self.best_mean_reward
            ok = super()._on_step()
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                sr = float(np.mean(self._is_success_buffer)) if self._is_success_buffer else float("nan")
                tqdm.write(f"[eval] step {self.num_timesteps}: return {self.last_mean_reward:.2f}  success {sr:.3f}")
                self.logger.record("eval/success_rate", sr)
                if self.best_mean_reward > best and self.best_model_save_path is not None:
                    _write_sidecar(Path(self.best_model_save_path) / "best_model.zip", args.algo, env_id, block, self.model)
            return ok

    save_freq = max(args.save_freq // n_envs, 1)
    eval_freq = max(args.eval_freq // n_envs, 1)
    cbs = [
        TqdmCallback(),
        CheckpointCallback(save_freq, str(out / "checkpoints"), "model", save_replay_buffer=True, save_vecnormalize=True),
        ReseedEval(eval_env, n_eval_episodes=args.eval_episodes, eval_freq=eval_freq, log_path=str(out),
                   best_model_save_path=str(out / "best"), deterministic=True, verbose=0),
    ]
    if block.get("curriculum"):
        cbs.append(CurriculumCallback(block["curriculum"]))
    if block.get("log_std_min") is not None:
        cbs.append(LogStdFloor(float(block["log_std_min"])))
    return CallbackList(cbs)


def _write_sidecar(zip_path: Path, algo: str, env_id: str, block: dict[str, Any], model: Any) -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    if env_id != "vservo/Parking-v0":
        return  # goal-env agents take the flat goal obs directly; zoo.load is for Parking-v0
    env_kwargs = dict(block.get("env_kwargs") or {})
    spec = ObsSpec.from_config(block)
    vn = model.get_vec_normalize_env()
    save_sidecar(zip_path, algo, env_id, env_kwargs, spec, vn if isinstance(vn, VecNormalize) else None,
                 num_timesteps=int(model.num_timesteps))


def _latest_checkpoint(out: Path) -> tuple[Path, int] | None:
    best = None
    for p in (out / "checkpoints").glob("model_*_steps.zip"):
        m = re.fullmatch(r"model_(\d+)_steps\.zip", p.name)
        if m and (best is None or int(m.group(1)) > best[1]):
            best = (p, int(m.group(1)))
    return best


# --------------------------------------------------------------------------- main
def train(args: argparse.Namespace) -> Any:
    """Build (or resume) and train; returns the model.  See the module docstring."""
    import torch
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(args.threads)
    env_id, block = load_config(args.config, args.env)
    if args.n_envs:
        block["n_envs"] = args.n_envs
    total = int(args.timesteps or block.get("n_timesteps", 1_000_000))
    out = Path(args.out or f"runs/{args.algo}")
    out.mkdir(parents=True, exist_ok=True)
    n_envs = int(block.get("n_envs", 1))
    train_env, eval_env = make_envs(env_id, block, args.seed)
    tb_log = str(out / "tb") if importlib.util.find_spec("tensorboard") else None

    ckpt = _latest_checkpoint(out) if args.resume else None
    if args.resume and ckpt is None:
        print(f"--resume: no checkpoint in {out / 'checkpoints'}, starting fresh")
    if ckpt is not None:
        path, steps = ckpt
        vn_path = out / "checkpoints" / f"model_vecnormalize_{steps}_steps.pkl"
        if isinstance(train_env, VecNormalize) and vn_path.is_file():
            train_env = VecNormalize.load(str(vn_path), train_env.venv)
            train_env.training = True
        model = _algo_class(args.algo).load(str(path), env=train_env, device="cpu", tensorboard_log=tb_log)
        rb = out / "checkpoints" / f"model_replay_buffer_{steps}_steps.pkl"
        if hasattr(model, "load_replay_buffer") and rb.is_file():
            model.load_replay_buffer(str(rb))
        print(f"resumed from {path} at num_timesteps={model.num_timesteps}")
    else:
        model = build_model(args.algo, block, train_env, args.seed, tb_log)
    fmts = ["csv", "log"] + (["tensorboard"] if tb_log else [])
    model.set_logger(configure(str(out), fmts))
    (out / "config.json").write_text(json.dumps({"env_id": env_id, "block": block, "args": vars(args)}, indent=1, default=str))

    remaining = max(total - model.num_timesteps, 0)
    t0 = time.perf_counter()
    if remaining:
        model.learn(remaining, callback=_callbacks(out, block, env_id, eval_env, total, args, n_envs),
                    reset_num_timesteps=ckpt is None, log_interval=1)
    wall = time.perf_counter() - t0
    model.save(str(out / "final.zip"))
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(out / "final_vecnormalize.pkl"))
    _write_sidecar(out / "final.zip", args.algo, env_id, block, model)
    print(f"trained {model.num_timesteps} steps in {wall:.0f} s -> {out / 'final.zip'}")
    if args.ship:
        AGENTS_DIR.mkdir(exist_ok=True)
        shutil.copy(out / "final.zip", AGENTS_DIR / f"{args.ship}.zip")
        if (out / "final.json").is_file():
            shutil.copy(out / "final.json", AGENTS_DIR / f"{args.ship}.json")
        print(f"shipped as {AGENTS_DIR / args.ship}.zip")
    return model


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", default="ppo", choices=["ppo", "sac", "td3", "a2c", "ddpg"])
    p.add_argument("--config", default=None, help="YAML hyperparameters (default baselines/configs/<algo>.yml)")
    p.add_argument("--env", default=None, help="env id (a top key of the config; default its first)")
    p.add_argument("--timesteps", type=int, default=None, help="total env steps (default n_timesteps of the config)")
    p.add_argument("--seed", type=int, default=0, help="training envs are seeded seed + i")
    p.add_argument("--n-envs", type=int, default=None, help="override n_envs")
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>)")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    p.add_argument("--eval-freq", type=int, default=100_000, help="evaluate every this many env steps")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--save-freq", type=int, default=200_000, help="checkpoint every this many env steps")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--ship", default=None, help="copy the final agent to baselines/agents/<NAME>.zip")
    a = p.parse_args(argv)
    if a.config is None:
        a.config = str(Path(__file__).resolve().parent / "configs" / f"{a.algo}.yml")
    return a


def main(argv: list[str] | None = None) -> None:
    train(parse_args(argv))


if __name__ == "__main__":
    main()
