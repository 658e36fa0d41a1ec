"""Target ``cli``: long commands given a bad output or option (``vservo-gym evaluate``, ``demo``, ``compare``, run as ``python -m vservo_gym.cli``)
must fail with one line before their work; also a policy given an observation without a key.

Each command gets a workload that would take much longer than the start-up (``STARTUP_S``): a failure after that is
silent bad ("the work ran before the check"), a traceback or a message that does not name the option is unclear, an
exit status 0 is silent bad.  ``moviepy`` is hidden by a stub package on ``PYTHONPATH`` for the ``--video`` case."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import harness
from .harness import exc_text, record

STARTUP_S = 25.0  # imports and compiled kernels of a cold start on a loaded machine; the workloads take minutes
_EVAL = ["-m", "vservo_gym.cli", "evaluate", "--policy", "analytic", "--scene", "random", "--episodes", "5000", "--no-progress"]
_CMP = ["-m", "vservo_gym.cli", "compare", "--grid", "small", "--episodes", "2000", "--no-plots", "--no-progress"]
#: label -> (argv after the interpreter, words one of which the one-line error must name)
CASES = {"evaluate --json /proc/nope/x.json": (_EVAL + ["--json", "/proc/nope/x.json"], ["--json", "/proc/nope"]),
         "evaluate --json <a folder>": (_EVAL + ["--json", "{tmp}"], ["--json", "folder"]),
         "compare --out /proc/c": (_CMP + ["--out", "/proc/c", "--policies", "analytic"], ["--out", "/proc/c"]),
         "compare --policies nosuch": (_CMP + ["--out", "{tmp}/c", "--policies", "nosuch"], ["--policies", "nosuch"]),
         "demo --out /proc/x": (["-m", "vservo_gym.cli", "demo", "--out", "/proc/x", "--steps", "1000"], ["--out", "/proc/x"]),
         "demo --video (no moviepy)": (["-m", "vservo_gym.cli", "demo", "--video", "--out", "{tmp}/v", "--steps", "1000"],
                                       ["video", "moviepy"]),
         "demo --policy planner --observation image": (["-m", "vservo_gym.cli", "demo", "--policy", "planner", "--observation", "image",
                                                        "--out", "{tmp}/d", "--steps", "1000"], ["planner", "--observation", "image"]),
         "evaluate --policy ppo_motion.zip --scene paper": (["-m", "vservo_gym.cli", "evaluate", "--policy", "{agent}", "--scene", "paper",
                                                             "--episodes", "2000", "--no-progress"], ["--scene", "n_features", "features"])}


def gen_cli(rng, scale) -> list:
    return list(CASES) + ["predict without 'visible'"]


def setup_cli() -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="vservo-fuzz-cli-"))
    stub = tmp / "stub" / "moviepy"
    stub.mkdir(parents=True)
    (stub / "__init__.py").write_text("raise ImportError('No module named moviepy (hidden by the fuzzer)')\n")
    return {"tmp": tmp}


def _agent_zip(tmp: Path) -> str:
    """``ppo_motion``: its name where the package ships it (0.5.0), else a copy's path."""
    from .agent_target import agent_source

    src, d = agent_source(), tmp / "agent"
    if src.name == "agents":
        return "ppo_motion"
    d.mkdir(exist_ok=True)
    for ext in (".zip", ".json"):
        (d / f"ppo_motion{ext}").write_bytes((src / f"ppo_motion{ext}").read_bytes())
    return str(d / "ppo_motion.zip")


def _predict_case() -> dict:
    import numpy as np

    from vservo_gym.policies import AnalyticPolicy

    at, label = "policy.predict", "AnalyticPolicy.predict(obs without 'visible')"
    obs = {"features": np.full((3, 2), 0.1, np.float32), "desired": np.zeros((3, 2), np.float32)}
    try:
        AnalyticPolicy(dt=0.1).predict(obs, episode_start=True)
    except Exception as e:
        clear = isinstance(e, (ValueError, TypeError)) and "visible" in str(e) and len(str(e)) > len("'visible'") + 2
        return record("clear" if clear else "unclear", at, label, exc_text(e))
    return record("silent_bad", at, label, "an observation without 'visible' accepted")


def run_cli(label, ctx):
    if label.startswith("predict"):
        return _predict_case()
    tmp = ctx["tmp"]
    argv, names = CASES[label]
    argv = [a.replace("{tmp}", str(tmp)).replace("{agent}", _agent_zip(tmp) if a == "{agent}" else a) for a in argv]
    paths = [str(harness.pkg_root()), str(harness.ROOT)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(([str(tmp / "stub")] if "--video" in argv else []) + paths)}
    t0 = time.time()
    try:
        p = subprocess.run([sys.executable, *argv], cwd=tmp, env=env, capture_output=True, text=True, timeout=2 * STARTUP_S)
    except subprocess.TimeoutExpired:
        return record("silent_bad", f"cli {label.split()[0]}", label, f"no error in {2 * STARTUP_S:.0f} s: the work ran before the check")
    wall, err = time.time() - t0, (p.stderr or "").strip()
    last = err.splitlines()[-1] if err else ""
    at = f"cli {label.split()[0]}"
    if p.returncode == 0:
        return record("silent_bad", at, label, f"exit status 0 after {wall:.0f} s: {(p.stdout or '').strip()[-120:]}")
    if wall > STARTUP_S:
        tb = " with a traceback" if "Traceback" in err else ""
        return record("silent_bad", at, label, f"failed only after {wall:.0f} s (the work ran first){tb}: {last[:200]}")
    if "Traceback" in err:
        return record("unclear", at, label, f"traceback after {wall:.0f} s: {last[:200]}")
    clear = any(n.lower() in last.lower() for n in names)
    return record("clear" if clear else "unclear", at, label, f"{wall:.0f} s: {last[:220]}")
