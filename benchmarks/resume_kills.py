"""Real SIGKILLs of ``python -m baselines.train``, resumed until done, compared with an uninterrupted run.

For each case (PPO and SAC, with ``--save-freq`` < ``--eval-freq`` and >), the uninterrupted
run is trained once; then the same command is started, SIGKILLed at a random moment (a
quarter uniformly over the uninterrupted run's wall time, the others uniformly over its
training span once the process trains), restarted with ``--resume``, and so on until
``--kills`` kills have landed while it trained (kills during the startup -- imports, loading
-- or after training land too and are counted by phase), then resumed to the end.  A kill *lands* when the process was
alive before the signal (``proc.poll() is None``) and its return code is ``-SIGKILL`` after;
one that finds the process already gone is counted apart (not landed).  The finished run is
bit-identical when every tensor of its final model zip (policy and optimizers, SAC's
``log_ent_coef``), ``_n_updates``, ``evaluations.npz``, the rows of ``progress.csv``
(without the wall-clock columns ``time/fps`` and ``time/time_elapsed``; compared as dicts,
since SB3 orders new columns by a set) and the best model (weights and record) equal the
uninterrupted run's.

    nice .venv/bin/python benchmarks/resume_kills.py --kills 6 --out results/resume_kills.md
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PPO = """vservo/Parking-v1:
  policy: MirrorPolicy
  n_envs: 8
  n_steps: 32
  batch_size: 128
  n_epochs: 2
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.99)"
  learning_rate: lin_3e-4
  env_kwargs:
    scene: random
    max_episode_steps: 40
  eval_n_envs: 2
"""
SAC = """vservo/Parking-v1:
  policy: MlpPolicy
  n_envs: 2
  learning_starts: 100
  buffer_size: 5000
  batch_size: 32
  normalize: true
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.ReLU)"
  env_kwargs:
    scene: random
    max_episode_steps: 40
  eval_n_envs: 2
"""
#: name: (algo, config, total steps, eval every, save every)
CASES = {"PPO, save < eval": ("ppo", PPO, 6144, 1024, 512), "PPO, save > eval": ("ppo", PPO, 6144, 512, 1024),
         "SAC, save < eval": ("sac", SAC, 1200, 200, 100), "SAC, save > eval": ("sac", SAC, 1200, 100, 200)}


def _command(algo: str, cfg: Path, out: Path, total: int, ev: int, sv: int, seed: int) -> list[str]:
    return [sys.executable, "-m", "baselines.train", "--algo", algo, "--config", str(cfg), "--out", str(out), "--timesteps",
            str(total), "--eval-freq", str(ev), "--save-freq", str(sv), "--eval-episodes", "2", "--seed", str(seed)]


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}  # a killed process's output is all in its log
    with open(log, "ab") as f:
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT)


def differences(ref: Path, out: Path) -> list[str]:
    """The artefacts of ``out`` that differ from the uninterrupted run ``ref`` (empty: bit-identical), by the
    fuzzer's comparison (:func:`benchmarks.fuzz.kill_target.compare_runs`: weights, optimizers and update count
    of the final and the best model, the best record, ``evaluations.npz``, ``progress.csv`` without wall time)."""
    if str(ROOT) not in sys.path:  # run as a script: benchmarks/ itself is on the path, not the repository
        sys.path.insert(0, str(ROOT))
    from benchmarks.fuzz.kill_target import compare_runs

    found = compare_runs(ref, out)
    return [] if found is None else found.split("; ")


def _phase(log: str) -> str:
    """Where a killed process was, from its output: importing and loading, training, or
    after training (writing the final checkpoint and model)."""
    if "trained to " in log or "nothing to train" in log:
        return "after"
    return "training" if "env steps" in log else "startup"


def _until_training(proc: subprocess.Popen, log: Path, limit: float = 300.0) -> None:
    """Wait until the process's progress bar (training) has started, or it has exited."""
    t0 = time.perf_counter()
    while proc.poll() is None and time.perf_counter() - t0 < limit and "env steps" not in log.read_text(errors="replace"):
        time.sleep(0.05)


def _kill_moment(proc: subprocess.Popen, log: Path, wall: float, train_s: float, rng: np.random.Generator) -> float:
    """Wait for a random moment: a quarter of the kills uniformly over the whole run's wall
    time (startup included), the others uniformly over the training span once training began.
    Returns the seconds since the start."""
    t0 = time.perf_counter()
    if rng.random() >= 0.25:
        _until_training(proc, log)
        delay = float(rng.uniform(0.0, train_s))
    else:
        delay = float(rng.uniform(0.0, wall))
    try:
        proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        pass
    return time.perf_counter() - t0


def _chain(cmd: list[str], logs: Path, wall: tuple[float, float], kills: int, rng: np.random.Generator) -> dict[str, Any]:
    """Start, kill, resume until ``kills`` kills landed during training, then resume to the end (one log per
    process in ``logs``); returns the kills (moment, phase), the kills that did not land, the
    process starts and the steps each resume continued from.  A run that finishes before
    its kills landed ends the chain early."""
    c: dict[str, Any] = {"kills": [], "missed": 0, "starts": 0, "from": []}
    logs.mkdir()
    while True:
        log = logs / f"{c['starts']}.log"
        proc = _start(cmd + (["--resume"] if c["starts"] else []), log)
        c["starts"] += 1
        done = sum(p == "training" for _, p in c["kills"]) >= kills
        at = proc.wait() if done else _kill_moment(proc, log, *wall, rng)
        landed = False
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            landed = proc.wait() == -signal.SIGKILL
        text = log.read_text(errors="replace")
        c["from"] += [int(m) for m in re.findall(r"resumed from the checkpoint at step (\d+)", text)]
        c["from"] += [0] * text.count("no complete checkpoint")
        if landed:
            c["kills"].append((at, _phase(text)))
            continue
        if proc.returncode != 0:
            raise SystemExit(f"a run exited with {proc.returncode} (see {log})")
        if not done:
            c["missed"] += 1  # it had exited, or exited between the check and the signal
        return c


def run_case(name: str, work: Path, kills: int, rng: np.random.Generator, seed: int) -> dict[str, Any]:
    """The uninterrupted run, then chains of killed runs until ``kills`` kills landed during training
    (kills during the startup or after training land too and are counted, but not towards ``kills``)."""
    algo, config, total, ev, sv = CASES[name]
    work.mkdir(parents=True)
    cfg = work / f"{algo}.yml"
    cfg.write_text(config)
    t0 = time.perf_counter()
    if _start(_command(algo, cfg, work / "ref", total, ev, sv, seed), work / "ref.log").wait() != 0:
        raise SystemExit(f"{name}: the uninterrupted run failed (see {work / 'ref.log'})")
    m = re.search(r"trained to \d+ steps.* in (\d+) s", (work / "ref.log").read_text(errors="replace"))
    r: dict[str, Any] = {"case": name, "wall": time.perf_counter() - t0, "train_s": max(float(m.group(1)) if m else 1.0, 1.0),
                         "kills": [], "missed": 0, "starts": 0, "from": [], "runs": 0, "identical": 0, "diff": []}
    while (trained := sum(p == "training" for _, p in r["kills"])) < kills:
        out = work / f"run{r['runs']}"
        c = _chain(_command(algo, cfg, out, total, ev, sv, seed), work / f"logs{r['runs']}", (r["wall"], r["train_s"]), kills - trained, rng)
        for k in ("kills", "missed", "starts", "from"):
            r[k] += c[k]
        diff = differences(work / "ref", out)
        r["runs"] += 1
        r["identical"] += not diff
        r["diff"] += [d for d in diff if d not in r["diff"]]
    return r


def table(results: list[dict[str, Any]]) -> str:
    lines = ["| case | kills landed (startup / training / after) | kills not landed | process starts | uninterrupted wall / training (s) "
             "| resumed from (env steps) | killed runs bit-identical | differing |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        ph = [p for _, p in r["kills"]]
        lines.append(f"| {r['case']} | {len(ph)} ({ph.count('startup')} / {ph.count('training')} / {ph.count('after')}) | "
                     f"{r['missed']} | {r['starts']} | {r['wall']:.1f} / {r['train_s']:.0f} | {', '.join(map(str, sorted(r['from'])))} | "
                     f"{r['identical']} of {r['runs']} | {', '.join(r['diff']) or '-'} |")
    lines += ["", f"{sum(len(r['kills']) for r in results)} kills landed in all, {sum(r['missed'] for r in results)} did not land; "
              f"{sum(r['identical'] for r in results)} of {sum(r['runs'] for r in results)} killed-and-resumed runs "
              "bit-identical to their uninterrupted run."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=6, help="kills that must land during training per case (default 6)")
    ap.add_argument("--seed", type=int, default=0, help="training seed and kill-moment seed (default 0)")
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES), metavar="CASE", help=f"default: all of {list(CASES)}")
    ap.add_argument("--out", default=None, help="also write the table (markdown) to this file")
    a = ap.parse_args(argv)
    if a.kills < 1:
        ap.error(f"--kills must be >= 1, got {a.kills}")
    if a.out is not None and not Path(a.out).parent.is_dir():
        ap.error(f"--out {a.out!r}: its folder does not exist")
    rng = np.random.default_rng(a.seed)
    results = []
    with tempfile.TemporaryDirectory(prefix="resume_kills_") as tmp:
        for i, name in enumerate(a.cases):
            results.append(run_case(name, Path(tmp) / f"case{i}", a.kills, rng, a.seed))
            print(table(results[-1:]).splitlines()[-3], flush=True)
    text = table(results)
    print(text)
    if a.out:
        from vservo_gym.tools.atomic import write_text

        header = (f"# Resume after real SIGKILLs (`benchmarks/resume_kills.py --kills {a.kills} --seed {a.seed}`)\n\n"
                  "A quarter of the kills come at a moment drawn uniformly over the uninterrupted run's wall time "
                  "(process start included), the others uniformly over its training span once the process trains; "
                  "each case goes on until --kills kills landed during training. Phases, from each killed process's output: "
                  "startup (imports, loading), training, after (final checkpoint and model); resumed from 0: no complete "
                  "checkpoint yet, started afresh. Bit-identical: final weights and optimizers, `_n_updates`, "
                  "`evaluations.npz`, `progress.csv` rows without `time/fps` and `time/time_elapsed`, best model.\n\n")
        write_text(Path(a.out), header + text + "\n")
    return results


if __name__ == "__main__":
    main()
