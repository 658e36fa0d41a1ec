"""Target ``kill``: SIGKILLs of ``vservo-gym evaluate --json`` and of a tiny ``baselines.train`` run resumed until it
finishes; runs in the parent process (it starts its own subprocesses)."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .harness import ORDER, ROOT, exc_text, record


_TRAIN_CFG = """vservo/Parking-v1:
  n_timesteps: 2048
  policy: MirrorPolicy
  n_envs: 8
  n_steps: 32
  batch_size: 128
  n_epochs: 1
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.99)"
  env_kwargs: {scene: random, max_episode_steps: 40}
  eval_n_envs: 2
"""


def _popen(cmd: list[str], log: Path) -> subprocess.Popen:
    with open(log, "wb") as f:
        return subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=f, stderr=subprocess.STDOUT)


def _wait_or_kill(p: subprocess.Popen, delay: float) -> bool:
    """Wait ``delay`` s, then SIGKILL ``p``; True when it was killed (False: it ended first)."""
    try:
        p.wait(timeout=max(delay, 0.01))
        return False
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        return True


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
    t0 = time.time()
    rc = _popen(cmd, tmp / "eval0.log").wait(600)
    T = time.time() - t0
    ok = rc == 0 and _json_ok(out, 64)
    log = (tmp / "eval0.log").read_text()[-200:]
    add("ok" if ok else "crash" if rc else "silent_bad", "evaluate (no kill)", f"ran {T:.1f} s", f"rc {rc}" + ("" if ok else f": {log}"))
    if not ok:
        return
    ref = out.read_text()
    for k in range(n):
        pre = k % 2 == 1
        out.write_text(ref) if pre else out.unlink(missing_ok=True)
        frac = rng.uniform(0.85, 1.1) if k % 3 == 2 else rng.uniform(0.05, 0.95)
        p = _popen(cmd, tmp / "eval.log")
        killed = _wait_or_kill(p, frac * T)
        state = "absent" if not out.exists() else "valid" if _json_ok(out, 64) else "damaged"
        bad = state == "damaged" or (pre and state == "absent")
        cat = "crash" if not killed and p.returncode else "silent_bad" if bad else "ok"
        left = len(list(tmp.glob(".eval.json.*")))
        what = f"at {frac:.2f} x {T:.1f} s" + (" over an earlier result" if pre else "") + ("" if killed else " (it ended first)")
        add(cat, "evaluate SIGKILL", what, f"--json {state}; {left} temporary file(s) left")


def _train_problems(out: Path, total: int | None) -> str | None:
    """Damaged artefacts of a run (``total`` None: after a kill, a prefix of the grid is fine)."""
    probs = []
    try:
        if (out / "evaluations.npz").exists():
            with np.load(out / "evaluations.npz", allow_pickle=False) as z:
                ts, means = z["timesteps"].tolist(), z["results"].mean(axis=1)
            grid = list(range(256, (total if total else 256 * len(ts)) + 1, 256))
            probs += [] if ts == grid else [f"evaluations timesteps {ts} != grid {grid}"]
            if total:
                best = json.loads((out / "best" / "best_model.json").read_text())["best_mean_reward"]
                probs += [] if math.isclose(best, float(means.max()), rel_tol=1e-9) else [f"best_mean_reward {best} != max mean {means.max()}"]
        elif total:
            probs.append("no evaluations.npz")
    except Exception as e:
        probs.append(f"unreadable artefact: {exc_text(e)}")
    pkl = [p.name for p in out.rglob("*.pkl")]
    return "; ".join(probs + ([f"pickles written: {pkl}"] if pkl else [])) or None


def _kill_train(rng, n: int, tmp: Path, add) -> None:
    cfg, out = tmp / "ppo.yml", tmp / "run"
    cfg.write_text(_TRAIN_CFG)
    cmd = [sys.executable, "-m", "baselines.train", "--algo", "ppo", "--config", str(cfg), "--out", str(out), "--timesteps", "2048",
           "--eval-freq", "256", "--save-freq", "512", "--eval-episodes", "2"]
    kills, conf = 0, out / "config.json"
    for attempt in range(n + 4):
        t0, log = time.time(), tmp / f"train{attempt}.log"
        p = _popen(cmd + (["--resume"] if attempt else []), log)
        delay = 600.0
        if kills < n:
            while p.poll() is None and time.time() - t0 < 300 and not (conf.exists() and conf.stat().st_mtime >= t0 - 0.01):
                time.sleep(0.05)
            delay = float(rng.uniform(0.0, 2.5))
        if _wait_or_kill(p, delay):
            kills += 1
            prob = _train_problems(out, None)
            add("silent_bad" if prob else "ok", "train SIGKILL", f"kill {kills}: {delay:.2f} s after training started",
                prob or "artefacts readable, evaluations a prefix of the grid, no pickles")
            continue
        if p.returncode:
            add("crash", "train --resume", f"attempt {attempt} after {kills} kills", f"rc {p.returncode}: {log.read_text()[-240:]}")
            return
        prob = _train_problems(out, 2048)
        add("silent_bad" if prob else "ok", "train finished", f"after {kills} kills", prob or "evaluations on the grid, best == max, no pickles")
        return
    add("crash", "train --resume", "never finished", "")


def run_kill(seed: int, scale: float) -> dict:
    rng, recs = np.random.default_rng([seed, ORDER.index("kill")]), []
    tmp = Path(tempfile.mkdtemp(prefix="vservo-fuzz-kill-"))
    add = lambda cat, where, value, detail: recs.append(record(cat, where, value, detail))  # noqa: E731
    try:
        _kill_evaluate(rng, max(1, round(10 * scale)), tmp, add)
        _kill_train(rng, max(1, round(4 * scale)), tmp, add)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"records": recs, "error": None}
