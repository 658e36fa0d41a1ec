"""Target ``kill``: SIGKILLs of ``vservo-gym evaluate --json`` and of tiny ``baselines.train`` runs (PPO and SAC, save
and eval periods in both orders) resumed until they finish and compared with an uninterrupted run of the same seed;
runs in the parent process (it starts its own subprocesses).

A kill *lands* when the process is alive right before the signal (``poll() is None``) and its return code is
``-SIGKILL`` after; the moments are drawn inside the measured time of an unkilled warm run.  Kills that did not land
(the process ended first) are recorded as ``not_landed``: neither survived nor failed."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from . import harness
from .harness import ORDER, ROOT, exc_text, record

_PPO = """{env}:
  n_timesteps: 4096
  policy: MirrorPolicy
  n_envs: 8
  n_steps: 32
  batch_size: 128
  n_epochs: 1
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.99)"
  env_kwargs: {{scene: random, max_episode_steps: 40}}
  eval_n_envs: 2
"""
_SAC = """{env}:
  n_timesteps: 2048
  policy: MlpPolicy
  n_envs: 4
  normalize: "dict(norm_obs=True, norm_reward=False)"
  buffer_size: 4096
  batch_size: 32
  learning_starts: 128
  train_freq: 4
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[16, 16])"
  env_kwargs: {{scene: random, max_episode_steps: 40}}
  eval_n_envs: 2
"""
#: (algo, config, total steps, eval period, save period): both orders of the two periods
RUNS = (("ppo", _PPO, 4096, 256, 512), ("ppo", _PPO, 4096, 512, 256), ("sac", _SAC, 2048, 256, 512), ("sac", _SAC, 2048, 512, 256))
WALL = ("time/fps", "time/time_elapsed")  # wall-time columns of progress.csv, not compared


def _popen(cmd: list[str], log: Path, cwd: Path) -> subprocess.Popen:
    path = os.pathsep.join(dict.fromkeys([str(harness.pkg_root()), str(ROOT)]))  # the checkout under test first
    with open(log, "wb") as f:
        return subprocess.Popen(cmd, cwd=cwd, env={**os.environ, "PYTHONPATH": path}, stdout=f, stderr=subprocess.STDOUT)


def kill_at(p: subprocess.Popen, delay: float) -> bool:
    """SIGKILL ``p`` ``delay`` s from now; True when the kill landed (alive right before, ``-SIGKILL`` after)."""
    try:
        p.wait(timeout=max(delay, 0.0))
        return False
    except subprocess.TimeoutExpired:
        pass
    if p.poll() is not None:
        return False
    p.send_signal(signal.SIGKILL)
    p.wait()
    return p.returncode == -signal.SIGKILL


def kill_when(p: subprocess.Popen, appeared, limit: float) -> bool:
    """SIGKILL ``p`` as soon as ``appeared()`` is true (a targeted moment: a temporary file, a new checkpoint), or
    after ``limit`` s; True when the kill landed."""
    t0 = time.time()
    while p.poll() is None and not appeared() and time.time() - t0 < limit:
        time.sleep(0.002)
    return kill_at(p, 0.0)


def _json_ok(path: Path, n: int) -> bool:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(d, dict) and "summary" in d and len(d.get("episodes", [])) == n


def _kill_evaluate(rng, n: int, tmp: Path, add) -> None:
    out = tmp / "eval.json"
    cmd = [sys.executable, "-m", "vservo_gym.tools.cli", "evaluate", "--policy", "analytic", "--scene", "random", "--episodes", "64",
           "--num-envs", "64", "--max-steps", "300", "--json", str(out), "--no-progress"]
    for warm in range(2):  # the first run fills the compile cache; the second (warm) one is timed
        t0 = time.time()
        rc = _popen(cmd, tmp / "eval0.log", tmp).wait(600)
        T = time.time() - t0
    ok = rc == 0 and _json_ok(out, 64)
    log = (tmp / "eval0.log").read_text()[-200:]
    add("ok" if ok else "crash" if rc else "silent_bad", "evaluate (no kill)", f"warm run {T:.1f} s", f"rc {rc}" + ("" if ok else f": {log}"))
    if not ok:
        return
    ref = out.read_text()
    for k in range(n + 2):
        pre, targeted = k % 2 == 1, k >= n  # the last two: the moment the temporary --json file appears
        for _draw in range(3):  # re-draw a moment when the process ended first
            out.write_text(ref) if pre else out.unlink(missing_ok=True)
            frac = float(rng.uniform(0.05, 0.95))
            p = _popen(cmd, tmp / "eval.log", tmp)
            if kill_when(p, lambda: any(tmp.glob(".eval.json.*")), 2 * T) if targeted else kill_at(p, frac * T):
                break
        what = ("when the temporary file appeared" if targeted else f"at {frac:.2f} x {T:.1f} s") + (" over an earlier result" if pre else "")
        if p.returncode != -signal.SIGKILL:
            add("not_landed", "evaluate SIGKILL", what, f"the process ended first 3 times (rc {p.returncode})")
            continue
        state = "absent" if not out.exists() else "valid" if _json_ok(out, 64) else "damaged"
        left = len(list(tmp.glob(".eval.json.*")))
        bad = state == "damaged" or (pre and state == "absent")
        add("silent_bad" if bad else "ok", "evaluate SIGKILL", what, f"--json {state}; {left} temporary file(s) present")
    # a killed writer cannot delete its temporary file: the next run must (they are stray files otherwise)
    rc = _popen(cmd, tmp / "eval1.log", tmp).wait(600)
    left = sorted(q.name for q in tmp.glob(".eval.json.*"))
    add("crash" if rc else "silent_bad" if left else "ok", "evaluate after the kills", "one more run, not killed",
        f"rc {rc}; " + (f"{len(left)} stray temporary file(s) of killed runs remain: {left[:3]}" if left else "no temporary files left"))


# --------------------------------------------------------------------------- training
def _zip_state(path: Path) -> dict:
    """Every ``.pth`` state dict of a model zip (weights and optimizers) and its ``_n_updates``, as flat
    ``{"entry/key/...": leaf}`` (an optimizer's state is nested)."""
    import torch

    def flat(obj, key: str, out: dict) -> dict:
        if isinstance(obj, dict):
            for k, v in obj.items():
                flat(v, f"{key}/{k}", out)
        elif isinstance(obj, (list, tuple)):
            for i, v in enumerate(obj):
                flat(v, f"{key}/{i}", out)
        else:
            out[key] = obj
        return out

    out: dict = {}
    with zipfile.ZipFile(path) as z:
        for name in z.namelist():
            if name.endswith(".pth"):
                flat(torch.load(io.BytesIO(z.read(name)), weights_only=True, map_location="cpu"), name, out)
        if "data" in z.namelist():
            out["data/_n_updates"] = json.loads(z.read("data")).get("_n_updates")
    return out


def _state_diff(a: dict, b: dict) -> str | None:
    """``None`` when the two :func:`_zip_state` are bit-identical, else how many leaves differ and by how much."""
    import torch

    def same(x, y) -> bool:
        if isinstance(x, torch.Tensor):
            return isinstance(y, torch.Tensor) and x.dtype == y.dtype and torch.equal(x, y)
        return x == y
    diff = sorted(k for k in set(a) | set(b) if k not in a or k not in b or not same(a[k], b[k]))
    if not diff:
        return None
    dmax = max((float((a[k].double() - b[k].double()).abs().max()) for k in diff
                if isinstance(a.get(k), torch.Tensor) and isinstance(b.get(k), torch.Tensor) and a[k].shape == b[k].shape),
               default=math.nan)
    return f"differ in {len(diff)} tensors or counters (first {diff[0]}; max |d| {dmax:.3g})"


def _progress_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in WALL} for row in csv.DictReader(f)]


def compare_runs(ref: Path, run: Path) -> str | None:
    """How the resumed run in ``run`` differs from the uninterrupted one in ``ref`` (None: bit-identical weights,
    optimizers and update count of ``final.zip``, ``evaluations.npz``, the best model (its reward, step and weights) and ``progress.csv`` without
    its wall-time columns)."""
    probs = []
    try:
        final = _state_diff(_zip_state(ref / "final.zip"), _zip_state(run / "final.zip"))
        probs += [f"final weights, optimizers or update count {final}"] if final else []
        with np.load(ref / "evaluations.npz") as za, np.load(run / "evaluations.npz") as zb:
            bad = [k for k in sorted(set(za.files) | set(zb.files)) if k not in za.files or k not in zb.files or not np.array_equal(za[k], zb[k])]
            probs += [f"evaluations.npz differs in {bad} ({len(zb['timesteps'])} vs {len(za['timesteps'])} evaluations)"] if bad else []
        best = [json.loads((d / "best" / "best_model.json").read_text()) for d in (ref, run)]
        ba, bb = ((b.get("best_mean_reward"), b.get("eval_timestep")) for b in best)
        probs += [] if ba == bb else [f"best model {bb[0]} at step {bb[1]}, uninterrupted {ba[0]} at step {ba[1]}"]
        best_diff = _state_diff(_zip_state(ref / "best" / "best_model.zip"), _zip_state(run / "best" / "best_model.zip"))
        probs += [f"best/best_model.zip weights {best_diff}"] if best_diff else []
        ra, rb = _progress_rows(ref / "progress.csv"), _progress_rows(run / "progress.csv")
        if ra != rb:
            first = next((i for i, (x, y) in enumerate(zip(ra, rb)) if x != y), min(len(ra), len(rb)))
            probs.append(f"progress.csv: {len(rb)} rows vs {len(ra)}, first difference at row {first}")
    except Exception as e:
        probs.append(f"unreadable artefact: {exc_text(e)}")
    pkl = [p.name for p in run.rglob("*.pkl")]
    return "; ".join(probs + ([f"pickles written: {pkl}"] if pkl else [])) or None


def _newest_step(out: Path) -> int:
    steps = [int(p.stem.split("_")[1]) for p in out.glob("checkpoints/model_*_steps.zip") if p.stem.split("_")[1].isdigit()]
    return max(steps, default=0)


def _train_started(p: subprocess.Popen, conf: Path, t0: float) -> float:
    """Wait until the run wrote its config (imports done, training begins); the time it took."""
    while p.poll() is None and time.time() - t0 < 300 and not (conf.exists() and conf.stat().st_mtime >= t0 - 0.01):
        time.sleep(0.02)
    return time.time() - t0


def _kill_train(rng, n: int, tmp: Path, run_spec: tuple, add) -> None:
    algo, text, total, ev, sv = run_spec
    tag = f"{algo} eval {ev} {'<' if ev < sv else '>'} save {sv}"
    cfg = tmp / f"{algo}.yml"
    cfg.write_text(text.format(env=harness.ENV_ID))
    base = [sys.executable, "-m", "baselines.train", "--algo", algo, "--config", str(cfg), "--timesteps", str(total),
            "--eval-freq", str(ev), "--save-freq", str(sv), "--eval-episodes", "2"]
    ref, out = tmp / f"ref_{algo}_{ev}_{sv}", tmp / f"run_{algo}_{ev}_{sv}"
    t0 = time.time()
    p = _popen(base + ["--out", str(ref)], tmp / "ref.log", tmp)
    start = _train_started(p, ref / "config.json", t0)
    p.wait(600)
    if p.returncode:
        add("crash", f"train {tag} (no kill)", "uninterrupted run", f"rc {p.returncode}: {(tmp / 'ref.log').read_text()[-240:]}")
        return
    # the training part of the warm run: from its config to its last checkpoint (not the final save and exit)
    last = max((q.stat().st_mtime for q in (ref / "checkpoints").iterdir()), default=time.time())
    T = max(last - (t0 + start), 0.2)
    kills, redraws = 0, 0
    for attempt in range(n + 8):
        t0, log = time.time(), tmp / f"train{attempt}.log"
        left = 1 - _newest_step(out) / total
        p = _popen(base + ["--out", str(out)] + (["--resume"] if out.exists() else []), log, tmp)
        if kills < n:
            _train_started(p, out / "config.json", t0)
            delay = float(rng.uniform(0.0, T * max(left, 0.05)))
            before = set((out / "checkpoints").glob("checkpoint_*.json"))
            # the first kill: when the first new checkpoint's manifest appears (before its first evaluation when
            # save < eval; between the manifest and the CSV row); the others at random moments
            if kill_when(p, lambda: set((out / "checkpoints").glob("checkpoint_*.json")) - before, 2 * T) if kills == 0 else kill_at(p, delay):
                kills += 1
                moment = "at the first new checkpoint manifest" if kills == 1 else f"{delay:.2f} s into training"
                add("ok", f"train {tag} SIGKILL", f"kill {kills}: {moment} (checkpoint {_newest_step(out)})", "landed")
                continue
            if p.returncode == 0:
                add("not_landed", f"train {tag} SIGKILL", f"{delay:.2f} s into training", "the run ended first")
                if kills == 0 and redraws < 3:  # re-draw: the same run again from scratch
                    redraws += 1
                    shutil.rmtree(out, ignore_errors=True)
                    continue
        p.wait(600)
        if p.returncode:
            add("crash", f"train {tag} --resume", f"attempt {attempt} after {kills} kills", f"rc {p.returncode}: {log.read_text()[-240:]}")
            return
        prob = compare_runs(ref, out)
        add("silent_bad" if prob else "ok", f"train {tag} resumed", f"after {kills} kills", prob or "bit-identical to the uninterrupted run")
        return
    add("crash", f"train {tag} --resume", "never finished", "")


def run_kill(seed: int, scale: float) -> dict:
    rng, recs = np.random.default_rng([seed, ORDER.index("kill")]), []
    tmp = Path(tempfile.mkdtemp(prefix="vservo-fuzz-kill-"))
    add = lambda cat, where, value, detail: recs.append(record(cat, where, value, detail))  # noqa: E731
    try:
        _kill_evaluate(rng, max(1, round(10 * scale)), tmp, add)
        for spec in RUNS:
            _kill_train(rng, max(1, round(3 * scale)), tmp, spec, add)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"records": recs, "error": None}
