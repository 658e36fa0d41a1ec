"""A training run's state on disk: atomic checkpoints and a resume that continues the run.

A checkpoint at step ``N`` (``checkpoints/``) is the model ``model_N_steps.zip``, the
VecNormalize statistics ``model_vecnormalize_N_steps.json``, the replay buffer
``model_replay_buffer_N_steps.npz`` (off-policy), the run state ``model_runstate_N_steps.npz``
(:mod:`baselines.run_state`: env, generators, logger), the rows of ``progress.csv`` so far
``progress_N.csv``, a copy of the best model so far
``best_model_at_T.zip`` (+ ``.json``), and, written **last**, the manifest
``checkpoint_N.json``: the SHA-256 of each of those files, the evaluation history and the
best score at step ``N``.  Every file is written atomically (:mod:`vservo_gym.tools.atomic`),
so a kill leaves either a whole checkpoint or one without a manifest, which
:func:`latest_complete` skips (and says so).  Nothing in a checkpoint is a pickle.

:class:`RunRecorder` evaluates on the held-out seeds, keeps ``best/best_model.zip`` the
best evaluation seen, writes ``evaluations.npz`` and the checkpoints, all on the grid of
env steps (``eval_every``, ``save_every``), so a resumed run evaluates and saves where the
uninterrupted one would.  A checkpoint is taken at a rollout's start (after the previous
rollout was trained on), so with the run state a resumed run is bit-identical to an
uninterrupted one.  :func:`restore_run` rewinds the run folder to a checkpoint: the
evaluation history, the best model and ``progress.csv`` go back to that step; the steps
after it are trained again identically, so the evaluations, the best model (a better one
found after the checkpoint is found again) and the rows after it are those of the
uninterrupted run.
"""
from __future__ import annotations

import csv
import io
import json
import re
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from vservo_gym.tools.atomic import write_bytes, write_text

from vservo_gym.rl.safe_io import sha256

__all__ = ["EvalHistory", "RunRecorder", "model_bytes", "has_checkpoints", "latest_complete", "remove_temporaries", "restore_run", "resumable_csv"]

_MANIFEST = re.compile(r"checkpoint_(\d+)\.json")


@dataclass
class EvalHistory:
    """Evaluations so far (SB3's ``evaluations.npz`` fields) and the best mean return."""

    timesteps: list[int] = field(default_factory=list)
    results: list[list[float]] = field(default_factory=list)
    ep_lengths: list[list[int]] = field(default_factory=list)
    successes: list[list[bool]] = field(default_factory=list)
    best_mean_reward: float = float("-inf")
    best_timestep: int | None = None

    def add(self, step: int, rewards: list[float], lengths: list[int], successes: list[bool]) -> bool:
        """Record one evaluation; ``True`` when it is the best so far."""
        self.timesteps.append(int(step))
        self.results.append([float(r) for r in rewards])
        self.ep_lengths.append([int(n) for n in lengths])
        self.successes.append([bool(s) for s in successes])
        mean = float(np.mean(rewards))
        if mean > self.best_mean_reward:
            self.best_mean_reward, self.best_timestep = mean, int(step)
            return True
        return False

    def npz_bytes(self) -> bytes:
        buf, n = io.BytesIO(), len(self.timesteps)
        width = len(self.results[0]) if n else 0  # no evaluation yet: (0, 0) arrays (a reshape of size 0 with -1 fails)
        np.savez(buf, timesteps=np.asarray(self.timesteps, np.int64), results=np.asarray(self.results, np.float64).reshape(n, width),
                 ep_lengths=np.asarray(self.ep_lengths, np.int64).reshape(n, width),
                 successes=np.asarray(self.successes, bool).reshape(n, width))
        return buf.getvalue()

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["best_mean_reward"] = None if self.best_timestep is None else self.best_mean_reward
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "EvalHistory":
        h = cls(**{**d, "best_mean_reward": float("-inf") if d.get("best_mean_reward") is None else float(d["best_mean_reward"])})
        if not len(h.timesteps) == len(h.results) == len(h.ep_lengths) == len(h.successes):
            raise ValueError("evaluation history: its fields have different lengths")
        return h


def model_bytes(model: Any) -> bytes:
    """An SB3 model's zip in memory (written by the caller atomically, never in place)."""
    buf = io.BytesIO()
    model.save(buf)
    return buf.getvalue()


class RunRecorder:
    """Evaluation, best model and checkpoints of a run (see the module docstring).

    :param out: the run folder.
    :param evaluate: ``evaluate(model) -> (rewards, lengths, successes)`` on the held-out episodes.
    :param save_model_files: ``save(model, zip_path, extra_meta)`` writes a model zip and its sidecar.
    :param eval_every, save_every: env steps between evaluations / checkpoints.
    :param history: the evaluations so far (a resumed run's).
    """

    def __init__(self, out: Path, evaluate: Callable, save_model_files: Callable, eval_every: int, save_every: int,
                 history: EvalHistory | None = None, log: Callable[[str], None] = print) -> None:
        self.out, self.evaluate, self.save_model_files = Path(out), evaluate, save_model_files
        self.eval_every, self.save_every = max(int(eval_every), 1), max(int(save_every), 1)
        self.history = history or EvalHistory()
        self.log = log
        self.last_eval = self.last_save = None

    def callback(self):
        """The SB3 callback that calls :meth:`on_step` after each vector step."""
        from stable_baselines3.common.callbacks import BaseCallback

        rec = self

        class _Callback(BaseCallback):
            def _on_training_start(self) -> None:
                steps = self.model.num_timesteps
                rec.last_eval, rec.last_save = steps // rec.eval_every, steps // rec.save_every

            def _on_step(self) -> bool:
                rec.on_step(self.model, self.logger)
                return True

            def _on_rollout_start(self) -> None:
                rec.on_rollout_start(self.model)

        return _Callback()

    def on_step(self, model: Any, logger: Any = None) -> None:
        """Evaluate where the grid of ``eval_every`` steps is crossed."""
        steps = model.num_timesteps
        if steps // self.eval_every > self.last_eval:
            self.last_eval = steps // self.eval_every
            self.run_evaluation(model, logger)

    def on_rollout_start(self, model: Any) -> None:
        """Checkpoint at the first rollout start past each ``save_every`` step: there the
        learn loop is between two rollouts, the last one trained on (PPO's update, SAC's
        gradient steps done) and its transitions stored, so a resume continues exactly."""
        if model.num_timesteps // self.save_every > self.last_save:
            self.last_save = model.num_timesteps // self.save_every
            self.save_checkpoint(model)

    def run_evaluation(self, model: Any, logger: Any = None) -> None:
        rewards, lengths, successes = self.evaluate(model)
        step = model.num_timesteps
        best = self.history.add(step, rewards, lengths, successes)
        write_bytes(self.out / "evaluations.npz", self.history.npz_bytes())
        sr = float(np.mean(successes)) if len(successes) else float("nan")
        if logger is not None:
            logger.record("eval/mean_reward", float(np.mean(rewards)))
            logger.record("eval/mean_ep_length", float(np.mean(lengths)))
            logger.record("eval/success_rate", sr)
        if best:
            self.save_model_files(model, self.out / "best" / "best_model.zip",
                                  {"best_mean_reward": self.history.best_mean_reward, "eval_timestep": step})
        self.log(f"[eval] step {step}: return {np.mean(rewards):.2f}  success {sr:.3f}{'  (new best)' if best else ''}")

    def save_checkpoint(self, model: Any) -> Path:
        """Write the checkpoint at ``model.num_timesteps``, manifest last; returns the manifest."""
        from stable_baselines3.common.vec_env import VecNormalize

        from .run_state import capture
        from vservo_gym.rl.safe_io import save_replay_buffer, vecnormalize_state

        N, ck = model.num_timesteps, self.out / "checkpoints"
        files = {f"model_{N}_steps.zip": model_bytes(model), f"model_runstate_{N}_steps.npz": capture(model)}
        progress = self.out / "progress.csv"
        if progress.is_file():  # the rows dumped so far (SB3 flushes each): a resume restores exactly these
            files[f"progress_{N}.csv"] = progress.read_bytes()
        vn = model.get_vec_normalize_env()
        if isinstance(vn, VecNormalize):
            files[f"model_vecnormalize_{N}_steps.json"] = json.dumps(vecnormalize_state(vn)).encode()
        if getattr(model, "replay_buffer", None) is not None:
            files[f"model_replay_buffer_{N}_steps.npz"] = save_replay_buffer(model.replay_buffer)
        for name, data in files.items():
            write_bytes(ck / name, data)
        names = list(files)
        T = self.history.best_timestep
        if T is not None:  # the best model as of this checkpoint (a resume may have to go back to it)
            for ext in (".zip", ".json"):
                snap = ck / f"best_model_at_{T}{ext}"
                if not snap.is_file():
                    write_bytes(snap, (self.out / "best" / f"best_model{ext}").read_bytes())
                names.append(snap.name)
        manifest = {"num_timesteps": N, "files": {n: sha256(ck / n) for n in names}, "history": self.history.to_json(),
                    "run_state": f"model_runstate_{N}_steps.npz", "progress": f"progress_{N}.csv" if f"progress_{N}.csv" in files else None}
        return write_text(ck / f"checkpoint_{N}.json", json.dumps(manifest, indent=1))


def _check_manifest(ck: Path, path: Path) -> dict[str, Any]:
    m = json.loads(path.read_text())
    for name, digest in m["files"].items():
        if not (ck / name).is_file():
            raise ValueError(f"{name} is missing")
        if sha256(ck / name) != digest:
            raise ValueError(f"{name} does not match its checksum")
    EvalHistory.from_json(m["history"])
    return m


def has_checkpoints(out: str | Path) -> bool:
    """Whether the run folder ``out`` holds a checkpoint manifest (an earlier run to resume, or to refuse)."""
    return any((Path(out) / "checkpoints").glob("checkpoint_*.json"))


def latest_complete(out: Path, log: Callable[[str], None] = print) -> dict[str, Any] | None:
    """The manifest of the newest checkpoint whose files are all present and intact
    (incomplete ones are reported through ``log`` and skipped), or ``None``."""
    ck = Path(out) / "checkpoints"
    found = sorted(((int(m.group(1)), p) for p in ck.glob("checkpoint_*.json") if (m := _MANIFEST.fullmatch(p.name))), reverse=True)
    models = {int(m.group(1)) for p in ck.glob("model_*_steps.zip") if (m := re.fullmatch(r"model_(\d+)_steps\.zip", p.name))}
    for steps in sorted(models - {s for s, _ in found}, reverse=True):
        if steps > (found[0][0] if found else -1):
            log(f"--resume: skipping the checkpoint at step {steps}: it has no manifest (the save was interrupted)")
    for steps, path in found:
        try:
            return _check_manifest(ck, path)
        except (ValueError, KeyError, TypeError, json.JSONDecodeError) as exc:
            log(f"--resume: skipping the checkpoint at step {steps}: {exc}")
    return None


def remove_temporaries(out: Path) -> list[Path]:
    """Delete the atomic writer's temporaries (``.<name>.<random>.tmp``) that a killed run left
    anywhere in its folder (the run folder, ``best/``, ``checkpoints/``): a resumed run is the
    folder's only writer, so none of them is live."""
    gone = [p for p in Path(out).rglob(".*.tmp") if p.is_file()]
    for p in gone:
        p.unlink()
    return gone


def restore_run(out: Path, manifest: dict[str, Any]) -> EvalHistory:
    """Rewind ``out`` to the checkpoint of ``manifest``: evaluations, best model and
    ``progress.csv`` rows after its step are dropped; returns its evaluation history."""
    out, N = Path(out), int(manifest["num_timesteps"])
    history = EvalHistory.from_json(manifest["history"])
    remove_temporaries(out)
    for p in (out / "checkpoints").glob("best_model_at_*"):  # bests of the steps trained again: found again, saved anew
        if (m := re.fullmatch(r"best_model_at_(\d+)\.(zip|json)", p.name)) and int(m.group(1)) > N:
            p.unlink()
    if history.timesteps:
        write_bytes(out / "evaluations.npz", history.npz_bytes())
    else:  # as the uninterrupted run at this step: no evaluation yet
        (out / "evaluations.npz").unlink(missing_ok=True)
    best = out / "best"
    if history.best_timestep is None:
        shutil.rmtree(best, ignore_errors=True)
    else:
        for ext in (".zip", ".json"):
            write_bytes(best / f"best_model{ext}", (out / "checkpoints" / f"best_model_at_{history.best_timestep}{ext}").read_bytes())
    progress = out / "progress.csv"
    if manifest.get("progress"):  # the CSV as it was at the checkpoint, whatever was dumped after it
        write_bytes(progress, (out / "checkpoints" / manifest["progress"]).read_bytes())
    elif progress.is_file():  # a checkpoint without the copy: the rows up to its step
        with open(progress, newline="") as f:
            rows = list(csv.reader(f))
        if rows:
            col = rows[0].index("time/total_timesteps") if "time/total_timesteps" in rows[0] else None
            keep = [r for r in rows[1:] if len(r) == len(rows[0]) and col is not None and _step(r[col]) <= N]
            text = io.StringIO()
            csv.writer(text, lineterminator="\n").writerows([rows[0], *keep])
            write_text(progress, text.getvalue())
    return history


def _step(cell: str) -> float:
    try:  # a row cut short by a kill has no valid step: dropped
        return float(cell)
    except ValueError:
        return float("inf")


def resumable_csv(path: Path):
    """SB3's CSV logger that continues an existing ``progress.csv`` (its header and rows
    kept) instead of truncating it."""
    from stable_baselines3.common.logger import CSVOutputFormat

    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return CSVOutputFormat(str(path))
    fmt = CSVOutputFormat.__new__(CSVOutputFormat)
    fmt.file = open(path, "r+")  # noqa: SIM115  (closed by the logger)
    header = fmt.file.readline().rstrip("\n")
    fmt.keys = header.split(",") if header else []
    fmt.separator, fmt.quotechar = ",", '"'
    fmt.file.seek(0, 2)
    return fmt
