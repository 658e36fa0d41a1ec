"""Train an SB3 agent on ``vservo/Parking-v1`` (or ``ParkingGoal-v1`` with HER).

    python -m baselines.train --algo ppo --config baselines/configs/ppo.yml \\
        [--env vservo/Parking-v1] [--timesteps N] [--seed S] [--out runs/ppo] [--resume] \\
        [--eval-freq STEPS] [--eval-episodes 100] [--save-freq STEPS] [--ship NAME]

Config files follow the RL Zoo's format: the env id is the top key; under it
``n_timesteps``, ``policy``, ``n_envs``, ``normalize`` (bool or VecNormalize kwargs as a
dict or ``"dict(...)"`` string), ``env_kwargs``, the algorithm's hyperparameters
(``learning_rate: lin_3e-4`` is a linear schedule; ``policy_kwargs``/``replay_buffer_kwargs``
may be ``"dict(...)"`` strings), plus our keys ``native_vec_env`` (default true: the
:class:`~baselines.common.SB3VecEnv` adapter), ``command_obs`` (default true: the last
applied command is an input), ``obs_log_diff`` (> 0: also log-scaled image errors), ``motion_obs`` (the paper's
motion estimate as 4 inputs, :class:`~vservo_gym.rl.motion.MotionTracker`),
``policy: MirrorPolicy`` (mirror-equivariant actor-critic, :class:`~vservo_gym.rl.sb3.MirrorPolicy`),
``reward_shaping`` (training env only: ``{k, r0, step_cost}``, see
:func:`~vservo_gym.sim.reward.parking_potential`), ``log_std_min`` (floor on the policy's log std),
``domain_randomization`` (``{field: [low, high]}`` drawn per
episode; uses ``DummyVecEnv``) and ``curriculum`` (``[[fraction_of_budget, {position_tol:
..., heading_tol: ...}], ...]``: tolerances applied to the *training* env from that fraction
on; evaluation always uses the env's defaults unless ``env_kwargs`` set them).

Outputs in ``--out``: ``checkpoints/`` (:mod:`baselines.checkpoints`: model, VecNormalize
statistics as JSON, replay buffer as ``.npz``, the best model so far, and a manifest written
last), ``best/best_model.zip`` (+ ``.json``: the best evaluation seen), ``final.zip`` +
``final.json`` (+ ``final_vecnormalize.json``), ``evaluations.npz``, ``progress.csv`` and
TensorBoard logs under ``tb/`` when tensorboard is installed.  Every file is written
atomically.  ``--resume`` continues from the newest *complete* checkpoint (it says which,
and why it skipped newer ones) exactly as if the run had never stopped: a checkpoint is
taken between two rollouts (after the update) and holds the model and its optimizers, the
replay buffer, the normalization statistics and the run state (:mod:`baselines.run_state`:
the training env's state, the random generators, the logger's pending values), so a run
killed at any moment and resumed with the same arguments ends bit-identical to the
uninterrupted one (weights, ``_n_updates``, ``evaluations.npz``, ``progress.csv`` up to its
wall-clock columns, best model; ``benchmarks/resume_kills.py``).  The evaluation history,
best model and ``progress.csv`` are rewound to the checkpoint and found again; evaluations
and checkpoints stay on the same grid of env steps.  Loading a checkpoint runs no code from it
(:mod:`vservo_gym.rl.safe_io`).  ``--ship NAME`` copies the final agent to
``vservo_gym/rl/agents/NAME.zip`` + ``NAME.json`` and updates ``SHA256SUMS``.  Training seeds
are ``seed + i``; validation (checkpoint selection) runs episode ``k`` on the held-out seed
10,000,000 + k at every evaluation, with the runner and agent wrapper of the reported numbers
(:mod:`baselines.validation`).
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import re
import time
from pathlib import Path
from typing import Any

import numba
import numpy as np
import yaml

from vservo_gym import PARKING_IDS
from vservo_gym.tools.argtypes import int_at_least
from vservo_gym.tools.atomic import write_bytes, write_text
from vservo_gym.tools.outputs import check_folder

from vservo_gym.rl.obs import ObsSpec
from vservo_gym.rl.safe_io import parse_literal
from vservo_gym.rl.zoo import AGENTS_DIR, save_sidecar

from .common import EVAL_SEED, make_train_env
from .validation import ValidationEnvs, live_agent, validate

__all__ = ["load_config", "build_model", "train", "main"]

_OWN_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "native_vec_env", "command_obs", "obs_log_diff",
             "domain_randomization", "curriculum", "eval_n_envs", "reward_shaping", "log_std_min", "motion_obs",
             "action_deadband", "init_from", "init_log_std", "state_obs")


def _schedule(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("lin_"):
        v0 = float(value[4:])
        return lambda progress: progress * v0
    return float(value) if isinstance(value, str) and re.fullmatch(r"[-+0-9.eE]+", value) else value


def load_config(path: str | Path, env_id: str | None = None) -> tuple[str, dict[str, Any]]:
    """``(env_id, block)`` from an RL-Zoo-style YAML (the first env id unless ``env_id``)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict) or not data or not all(isinstance(v, dict) for v in data.values()):
        raise ValueError(f"{path}: expected 'env id: {{hyperparameters}}' blocks (the RL Zoo's format)")
    if env_id is None:
        env_id = next(iter(data))
    if env_id not in data:
        raise KeyError(f"{env_id!r} not in {path}; it has {list(data)}")
    block = dict(data[env_id])
    block["normalize"] = parse_literal(block.get("normalize", False))
    return env_id, block


def _algo_class(algo: str):
    import stable_baselines3 as sb3

    return getattr(sb3, algo.upper())


def _hyperparams(block: dict[str, Any]) -> dict[str, Any]:
    hp = {k: v for k, v in block.items() if k not in _OWN_KEYS}
    for k in ("policy_kwargs", "replay_buffer_kwargs", "train_freq"):
        if k in hp:
            hp[k] = parse_literal(hp[k])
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
    """``DummyVecEnv`` of ``ParkingGoal-v1`` (HER needs dict obs and ``compute_reward``)."""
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


def make_envs(env_id: str, block: dict[str, Any], seed: int, num_threads: int | None = None):
    """(train_env, eval_env) for a config block; for the parking env ``eval_env`` is a
    :class:`~baselines.validation.ValidationEnvs` (validated like the reported numbers);
    ``num_threads``: the training vector env's (as torch's)."""
    if env_id in PARKING_IDS:
        validation = ValidationEnvs(env_id, ObsSpec.from_config(block), dict(block.get("env_kwargs") or {}),
                                    int(block.get("eval_n_envs", 20)))
        return make_train_env(block, seed, env_id, num_threads), validation
    return _goal_envs(env_id, block, int(block.get("n_envs", 1)), seed), _goal_envs(env_id, block, int(block.get("eval_n_envs", 10)), EVAL_SEED)


def build_model(algo: str, block: dict[str, Any], env: Any, seed: int, tb_log: str | None):
    cls = _algo_class(algo)
    policy, hp = block.get("policy", "MlpPolicy"), _hyperparams(block)
    if policy == "MirrorPolicy":  # mirror-equivariant actor-critic (vservo_gym.rl.sb3.MirrorPolicy)
        from vservo_gym.rl.sb3 import MirrorPolicy

        policy = MirrorPolicy
        hp["policy_kwargs"] = {**dict(hp.get("policy_kwargs") or {}), "mirror_sign": ObsSpec.from_config(block).mirror_sign().tolist()}
    return cls(policy, env, seed=seed, tensorboard_log=tb_log, device="cpu", verbose=0, **hp)


# --------------------------------------------------------------------------- callbacks
def _callbacks(block: dict[str, Any], total: int, recorder: Any):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from tqdm import tqdm

    class TqdmCallback(BaseCallback):
        """Progress bar over env steps (SB3's ``progress_bar=True`` needs ``rich``)."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=min(self.model.num_timesteps, total), desc="env steps", unit="step",
                            dynamic_ncols=True, mininterval=5.0)

        def _on_step(self) -> bool:  # the last rollout may run past the budget: the bar stops at it
            self.bar.update(min(self.model.num_timesteps, total) - self.bar.n)  # redraws at most every mininterval
            return True

        def _on_training_end(self) -> None:
            self.bar.n = min(self.model.num_timesteps, total)
            self.bar.close()

    class CurriculumCallback(BaseCallback):
        """Apply ``curriculum`` tolerance stages to the training env's simulator config."""

        def __init__(self, stages: list[tuple[float, dict[str, Any]]]) -> None:
            super().__init__()
            self.stages = sorted((float(f), dict(kw)) for f, kw in stages)
            self.applied = -1

        def _on_training_start(self) -> None:
            if self.model.num_timesteps > 0:  # a resumed run: its env has the config's tolerances, not the stage's
                self._on_step()

        def _on_step(self) -> bool:
            frac = self.model.num_timesteps / max(total, 1)
            idx = max((i for i, (f, _) in enumerate(self.stages) if frac >= f), default=-1)
            if idx != self.applied and idx >= 0:
                self.applied = idx
                self._apply(self.stages[idx][1])
            return True

        def _apply(self, kw: dict[str, Any]) -> None:
            from stable_baselines3.common.vec_env import VecEnvWrapper

            from vservo_gym.rl.sb3 import SB3VecEnv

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

    cbs = [TqdmCallback(), recorder.callback()]
    if block.get("curriculum"):
        cbs.append(CurriculumCallback(block["curriculum"]))
    if block.get("log_std_min") is not None:
        cbs.append(LogStdFloor(float(block["log_std_min"])))
    return CallbackList(cbs)


def _write_sidecar(zip_path: Path, algo: str, env_id: str, block: dict[str, Any], model: Any, **extra: Any) -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    from vservo_gym.tools.atomic import write_text

    if env_id not in PARKING_IDS:  # goal-env agents take the flat goal obs directly; zoo.load is for the base env
        meta = {"algo": algo, "env_id": env_id, "env_kwargs": dict(block.get("env_kwargs") or {}), "num_timesteps": int(model.num_timesteps), **extra}
        write_text(Path(zip_path).with_suffix(".json"), json.dumps(meta, indent=1, default=str))
        return
    vn = model.get_vec_normalize_env()
    save_sidecar(zip_path, algo, env_id, dict(block.get("env_kwargs") or {}), ObsSpec.from_config(block),
                 vn if isinstance(vn, VecNormalize) else None, policy_kwargs=getattr(model, "policy_kwargs", None),
                 num_timesteps=int(model.num_timesteps), **extra)


def _save_model(algo: str, env_id: str, block: dict[str, Any]):
    """``save(model, zip_path, extra)``: the model zip and its sidecar, both atomically."""
    from .checkpoints import model_bytes

    def save(model: Any, zip_path: Path, extra: dict[str, Any] | None = None) -> None:
        write_bytes(zip_path, model_bytes(model))
        _write_sidecar(zip_path, algo, env_id, block, model, **(extra or {}))

    return save


def _evaluator(eval_env: Any, n_episodes: int):
    """``evaluate(model) -> (returns, lengths, successes)`` on the held-out seeds ``EVAL_SEED + k``
    (every evaluation sees the same episodes).  The parking env: the runner and agent wrapper of
    the reported numbers (:func:`baselines.validation.validate`).  The goal env (HER) has neither
    a native vector env nor an agent wrapper: SB3's ``evaluate_policy`` on its ``DummyVecEnv``."""
    if isinstance(eval_env, ValidationEnvs):
        return lambda model: validate(live_agent(model, eval_env.spec), eval_env, n_episodes, EVAL_SEED)
    from stable_baselines3.common.evaluation import evaluate_policy

    def evaluate(model: Any) -> tuple[list[float], list[int], list[bool]]:
        eval_env.seed(EVAL_SEED)
        successes: list[bool] = []

        def on_step(local: dict[str, Any], _globals: dict[str, Any]) -> None:
            if local["done"] and "is_success" in local["info"]:
                successes.append(bool(local["info"]["is_success"]))

        rewards, lengths = evaluate_policy(model, eval_env, n_eval_episodes=n_episodes, deterministic=True,
                                           return_episode_rewards=True, callback=on_step)
        return list(rewards), list(lengths), successes

    return evaluate


def _rebuild(algo: str, block: dict[str, Any]) -> dict[str, Any]:
    """What :func:`vservo_gym.rl.safe_io.load_model` needs to rebuild a checkpoint of this config."""
    hp = _hyperparams(block)
    if block.get("policy") == "MirrorPolicy":
        from vservo_gym.rl.sb3 import MirrorPolicy

        hp["policy_class"] = MirrorPolicy
        hp["policy_kwargs"] = {**dict(hp.get("policy_kwargs") or {}), "mirror_sign": ObsSpec.from_config(block).mirror_sign().tolist()}
    return hp


def _resume(out: Path, algo: str, block: dict[str, Any], train_env: Any, tb_log: str | None):
    """``(model, train_env, history, run_state)`` from the newest complete checkpoint, or
    ``None``; ``run_state``: the checkpoint's :mod:`baselines.run_state` file (``None`` for a
    checkpoint of an older version: its envs restart, so the resume is not exact)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from .checkpoints import latest_complete, restore_run
    from vservo_gym.rl.safe_io import load_model, load_replay_buffer, vecnormalize_from_state

    manifest = latest_complete(out)
    if manifest is None:
        return None
    N, ck = int(manifest["num_timesteps"]), out / "checkpoints"
    vn_path = ck / f"model_vecnormalize_{N}_steps.json"
    if isinstance(train_env, VecNormalize):
        if not vn_path.is_file():
            raise ValueError(f"{ck}: the checkpoint at step {N} has no VecNormalize statistics, but the config normalizes")
        train_env = vecnormalize_from_state(train_env.venv, json.loads(vn_path.read_text()), training=True)
    model = load_model(_algo_class(algo), ck / f"model_{N}_steps.zip", env=train_env, rebuild=_rebuild(algo, block))
    model.tensorboard_log = tb_log
    rb = ck / f"model_replay_buffer_{N}_steps.npz"
    state = ck / manifest["run_state"] if manifest.get("run_state") else None
    if getattr(model, "replay_buffer", None) is not None and rb.is_file():
        load_replay_buffer(model.replay_buffer, rb)
        if state is None and hasattr(model.replay_buffer, "truncate_last_trajectory"):  # HER, envs restart: the episode is cut
            import warnings

            with warnings.catch_warnings():  # SB3 warns that it does what we want here (the envs restart)
                warnings.simplefilter("ignore")
                model.replay_buffer.truncate_last_trajectory()
    history = restore_run(out, manifest)
    print(f"resumed from the checkpoint at step {N} ({ck / f'checkpoint_{N}.json'}); "
          f"{len(history.timesteps)} evaluations kept, best {history.best_mean_reward:.3f} at step {history.best_timestep}"
          + ("" if state else "; a checkpoint without run state: the envs restart (not an exact continuation)"))
    return model, train_env, history, state


def _init_from(model: Any, name: str, block: dict[str, Any]) -> None:
    """Start from an agent's weights and observation statistics (``init_from``: a shipped name or
    a ``.zip`` path, relative paths from the repository root;
    fine-tuning; ``init_log_std``: the policy's log std to start from instead of the agent's): the
    agent must have the config's inputs (its ``ObsSpec`` up to the dead band)
    and network; loaded without unpickling (:func:`vservo_gym.rl.zoo.load_agent`)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from vservo_gym.rl.zoo import load_agent

    path = Path(name)
    if not path.is_absolute() and path.suffix == ".zip" and not path.is_file():
        path = Path(__file__).resolve().parents[1] / path  # a path of the config, relative to the repository
    agent = load_agent(str(path) if path.suffix == ".zip" else name)
    spec = ObsSpec.from_config(block)
    extend = spec.state and not agent.spec.state  # the state entries come last: the agent's inputs are a prefix
    if agent.spec.state and not spec.state:
        raise ValueError(f"init_from {name!r}: the agent reads the state entries (state_obs), the config does not")
    if dataclasses.replace(agent.spec, deadband=spec.deadband, state=spec.state) != spec:
        raise ValueError(f"init_from {name!r}: its inputs {agent.spec} differ from the config's {spec}")
    if extend:
        from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

        if not isinstance(model, OnPolicyAlgorithm):  # an off-policy critic reads [obs, action]: no prefix to extend
            raise ValueError(f"init_from {name!r}: adding the state entries to an agent's inputs needs PPO or A2C, not {type(model).__name__}")
    model.policy.load_state_dict(_with_inputs(agent.model.policy.state_dict(), model.policy.state_dict(), agent.spec.dim, spec.dim)
                                 if extend else agent.model.policy.state_dict())
    if block.get("init_log_std") is not None and hasattr(model.policy, "log_std"):
        import torch

        with torch.no_grad():  # a fine-tuning run explores less than the agent ended with
            model.policy.log_std.fill_(float(block["init_log_std"]))
    vn = model.get_vec_normalize_env()
    if isinstance(vn, VecNormalize) and agent.obs_rms is not None:
        n = len(agent.obs_rms["mean"])  # extended: the new entries keep mean 0, var 1 (they are of order 1)
        vn.obs_rms.mean[:n] = np.asarray(agent.obs_rms["mean"], np.float64)
        vn.obs_rms.var[:n] = np.asarray(agent.obs_rms["var"], np.float64)
        vn.obs_rms.count = 1e6  # the agent's statistics, not a few first samples, set the scale
    _tqdm_write(f"[init] weights and observation statistics of {name!r} ({agent.meta.get('num_timesteps', '?')} steps)")


def _with_inputs(old: dict[str, Any], new: dict[str, Any], old_dim: int, new_dim: int) -> dict[str, Any]:
    """``old``'s weights in ``new``'s shapes, for a network whose ``old_dim`` inputs gain
    ``new_dim - old_dim`` more at the end: each weight matrix that reads the observation (``old_dim``
    columns) keeps its columns and reads the new entries with weight 0 (the policy is unchanged
    until training uses them); the observation's mirror signs are the new network's.  Any other
    difference is left for ``load_state_dict`` to refuse."""
    out = dict(old)
    for k, w in new.items():
        o = old.get(k)
        if o is None or o.shape == w.shape:
            continue
        if o.dim() == 2 and o.shape == (w.shape[0], old_dim) and w.shape[1] == new_dim:
            out[k] = w.new_zeros(w.shape)
            out[k][:, :old_dim] = o
        elif o.dim() == 1 and o.shape == (old_dim,) and w.shape == (new_dim,):  # a per-input buffer (mirror signs)
            out[k] = w
    return out


# --------------------------------------------------------------------------- main
def train(args: argparse.Namespace) -> Any:
    """Build (or resume) and train; returns the model.  See the module docstring."""
    import torch
    from stable_baselines3.common.logger import make_output_format

    from .checkpoints import RunRecorder, has_checkpoints, remove_temporaries, resumable_csv
    from .run_state import restore, run_logger
    from vservo_gym.rl.safe_io import write_checksums

    torch.set_num_threads(args.threads)
    env_id, block = load_config(args.config, args.env)
    if args.n_envs:
        block["n_envs"] = args.n_envs
    total = int(args.timesteps or block.get("n_timesteps", 1_000_000))
    out = Path(args.out or f"runs/{args.algo}")
    if not args.resume and has_checkpoints(out):
        raise SystemExit(f"{out} holds checkpoints of an earlier run: pass --resume to continue it, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    # torch and the env on the same threads: training alternates between them, and a parallel env
    # build beside torch's threads would make them wait on each other (vservo_gym.sim.threads)
    train_env, eval_env = make_envs(env_id, block, args.seed, num_threads=min(args.threads, int(numba.config.NUMBA_NUM_THREADS)))
    tb_log = str(out / "tb") if importlib.util.find_spec("tensorboard") else None

    resumed = _resume(out, args.algo, block, train_env, tb_log) if args.resume else None
    if args.resume and resumed is None:
        remove_temporaries(out)  # of a first attempt killed before its first checkpoint
        print(f"--resume: no complete checkpoint in {out / 'checkpoints'}, starting fresh")
    state = None
    if resumed is not None:
        model, train_env, history, state = resumed
    else:
        model, history = build_model(args.algo, block, train_env, args.seed, tb_log), None
        if block.get("init_from"):
            _init_from(model, str(block["init_from"]), block)
    formats = [resumable_csv(out / "progress.csv") if resumed else make_output_format("csv", str(out)), make_output_format("log", str(out))]
    if tb_log:
        formats.append(make_output_format("tensorboard", tb_log))
    model.set_logger(run_logger(str(out), formats, model))
    if state is not None:  # last: loading the model re-seeded the generators and the env
        restore(model, state.read_bytes(), str(state))
    write_text(out / "config.json", json.dumps({"env_id": env_id, "block": block, "args": vars(args)}, indent=1, default=str))

    save = _save_model(args.algo, env_id, block)
    recorder = RunRecorder(out, _evaluator(eval_env, args.eval_episodes), save, args.eval_freq, args.save_freq, history,
                           log=_tqdm_write)
    remaining = max(total - model.num_timesteps, 0)
    t0 = time.perf_counter()
    if remaining:
        model.learn(remaining, callback=_callbacks(block, total, recorder), reset_num_timesteps=resumed is None, log_interval=1)
        recorder.save_checkpoint(model)  # the end is a checkpoint too: a later --resume with more steps continues here
    else:
        print(f"the run in {out} is at {model.num_timesteps} >= {total} steps: nothing to train")
    wall = time.perf_counter() - t0
    save(model, out / "final.zip")
    vn = model.get_vec_normalize_env()
    if vn is not None:
        from vservo_gym.rl.safe_io import vecnormalize_state

        write_text(out / "final_vecnormalize.json", json.dumps(vecnormalize_state(vn)))
    extra = f" ({total} asked; the algorithm collects whole rollouts)" if model.num_timesteps > total else ""
    print(f"trained to {model.num_timesteps} steps{extra} in {wall:.0f} s -> {out / 'final.zip'}")
    if args.ship:
        for ext in (".zip", ".json"):
            write_bytes(AGENTS_DIR / f"{args.ship}{ext}", (out / f"final{ext}").read_bytes())
        write_checksums(AGENTS_DIR)
        print(f"shipped as {AGENTS_DIR / args.ship}.zip (checksums in {AGENTS_DIR / 'SHA256SUMS'})")
    return model


def _tqdm_write(msg: str) -> None:
    from tqdm import tqdm

    tqdm.write(msg)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m baselines.train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", default="ppo", choices=["ppo", "sac", "td3", "a2c", "ddpg"], help="SB3 algorithm (default: ppo)")
    p.add_argument("--config", default=None, help="YAML hyperparameters (default: baselines/configs/ppo_park_ft.yml for ppo, "
                                                  "else baselines/configs/<algo>.yml)")
    p.add_argument("--env", default=None, help="env id (a top key of the config; default its first)")
    p.add_argument("--timesteps", type=int_at_least(1), default=None, help="total env steps (default n_timesteps of the config)")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="training envs are seeded seed + i (default: 0)")
    p.add_argument("--n-envs", type=int_at_least(1), default=None, help="override n_envs")
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>)")
    p.add_argument("--resume", action="store_true", help="continue from the newest complete checkpoint in --out")
    p.add_argument("--eval-freq", type=int_at_least(1), default=100_000, help="evaluate every this many env steps (default: 100000)")
    p.add_argument("--eval-episodes", type=int_at_least(1), default=100, help="held-out episodes per evaluation (default: 100)")
    p.add_argument("--save-freq", type=int_at_least(1), default=200_000, help="checkpoint every this many env steps (default: 200000)")
    p.add_argument("--threads", type=int_at_least(1), default=1, help="torch threads, and the training vector env's (default: 1)")
    p.add_argument("--ship", default=None, help="copy the final agent to vservo_gym/rl/agents/<NAME>.zip")
    a = p.parse_args(argv)
    if a.config is None:
        # v1's parking recipe for PPO; the other algorithms' configs are their v0 recipes
        a.config = str(Path(__file__).resolve().parent / "configs" / ("ppo_park_ft.yml" if a.algo == "ppo" else f"{a.algo}.yml"))
    if not Path(a.config).is_file():
        p.error(f"--config {a.config!r}: no such file")
    if a.ship is not None and not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", a.ship):
        p.error(f"--ship {a.ship!r}: use letters, digits, '_', '-', '.' (a file name in vservo_gym/rl/agents/)")
    try:  # the run folder, probed before any env is built
        check_folder(a.out or f"runs/{a.algo}", "--out", ("progress.csv",))
    except ValueError as exc:
        p.error(str(exc))
    try:
        load_config(a.config, a.env)
    except (ValueError, KeyError) as exc:
        p.error(f"--config: {exc}")
    return a


def main(argv: list[str] | None = None) -> None:
    train(parse_args(argv))


if __name__ == "__main__":
    main()
