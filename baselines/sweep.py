"""Multi-seed training: one :mod:`baselines.train` run per seed, locally or on Ray.

    python -m baselines.sweep --config baselines/configs/ppo.yml --seeds 0 1 2 --timesteps N \\
        --out runs/sweep [--algo ppo] [--ray ADDRESS|local [--workers N]] [-- TRAIN OPTIONS]

Seed ``s`` trains in ``OUT/seed_<s>`` by ``baselines.train.train(parse_args([...]))`` with
one torch thread; options after ``--`` go to every run (e.g. ``--eval-episodes 20
--n-envs 8``; not ``--seed``/``--out``).  Without ``--eval-freq`` there, each run evaluates
every ``min(100000, timesteps)`` steps, so it has at least its final evaluation.  The runs
are the tasks of :func:`vservo_gym.rl.distributed.map_tasks`: a plain loop by default, Ray tasks
with ``--ray`` (each run is the same given its seed either way); a run whose Ray worker dies
is run again (:data:`RETRIES`), resuming its newest checkpoint, and a sweep on folders that
hold an earlier run's checkpoints is refused unless ``-- --resume`` continues it.  Then ``OUT/summary.csv``,
``OUT/summary.md`` and ``OUT/summary.json`` (written atomically): per seed the final and the
best evaluation of ``evaluations.npz`` (mean return, success rate, the step), and the mean
across seeds with a 95 % Student-t interval.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vservo_gym.rl.distributed import DistributedError, add_ray_arguments, cli_check, map_tasks
from vservo_gym.tools.atomic import write_text
from vservo_gym.tools.outputs import check_folder

from .checkpoints import has_checkpoints

__all__ = ["seed_argv", "train_seed", "mean_ci", "summarize", "run_sweep", "main"]

#: the per-seed columns of the summary (``final_*``: the last evaluation, ``best_*``: the best mean return)
COLUMNS = ("seed", "final_step", "final_mean_return", "final_success_rate", "best_step", "best_mean_return",
           "best_success_rate", "num_timesteps", "wall_s")
_FORBIDDEN = ("--seed", "--out", "--config", "--algo", "--timesteps")


def seed_argv(seed: int, config: str, algo: str, timesteps: int | None, out: str | Path, extra: Sequence[str] = ()) -> list[str]:
    """The ``baselines.train`` command line of one seed (``--threads 1``; ``extra`` last)."""
    argv = ["--algo", algo, "--config", str(config), "--seed", str(int(seed)), "--out", str(Path(out) / f"seed_{int(seed)}"),
            "--threads", "1"]
    if timesteps is not None:
        argv += ["--timesteps", str(int(timesteps))]
    if timesteps is not None and "--eval-freq" not in extra:
        argv += ["--eval-freq", str(min(100_000, int(timesteps)))]
    return argv + list(extra)


#: reruns of a seed whose Ray worker died (each resumes from the run's newest checkpoint)
RETRIES = 2


def check_runs(argvs: Sequence[list[str]]) -> None:
    """Before any run starts: each seed's options, and no earlier run's checkpoints in its folder
    (``ValueError``, one line) unless the sweep continues with ``-- --resume``."""
    from baselines import train

    for a in argvs:
        args = train.parse_args(a)
        if not args.resume and has_checkpoints(args.out):
            raise ValueError(f"--out: {args.out} holds checkpoints of an earlier run: pass -- --resume to continue the sweep, "
                             "or choose another --out")


def train_seed(argv: list[str]) -> dict[str, Any]:
    """Train one run (a Ray task: top level, picklable argument) and read its evaluations."""
    import torch

    from baselines import train

    torch.set_num_threads(1)
    args = train.parse_args(argv)
    if not args.resume and has_checkpoints(args.out):  # a retry after a dead worker: continue (exact) instead of refusing
        args = train.parse_args([*argv, "--resume"])
    t0 = time.perf_counter()
    model = train.train(args)
    row: dict[str, Any] = {"seed": int(args.seed), "num_timesteps": int(model.num_timesteps), "wall_s": time.perf_counter() - t0}
    return {**row, **_evaluations(Path(args.out) / "evaluations.npz")}


def _evaluations(path: Path) -> dict[str, Any]:
    nan = float("nan")
    out: dict[str, Any] = {f"{w}_{k}": nan for w in ("final", "best") for k in ("step", "mean_return", "success_rate")}
    if not path.is_file():
        return out
    with np.load(path) as z:
        steps, results, succ = z["timesteps"], z["results"], z["successes"]
    if not len(steps):
        return out
    means = results.mean(axis=1)
    rates = succ.mean(axis=1) if succ.size else np.full(len(steps), nan)
    for w, i in (("final", len(steps) - 1), ("best", int(np.argmax(means)))):
        out[f"{w}_step"], out[f"{w}_mean_return"], out[f"{w}_success_rate"] = int(steps[i]), float(means[i]), float(rates[i])
    return out


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean across seeds and its Student-t interval (NaN bounds for one seed).

    >>> [round(v, 3) for v in mean_ci([1.0, 2.0, 3.0])]
    [2.0, -0.484, 4.484]
    """
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and not math.isnan(v)], float)
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(x.mean())
    if x.size == 1:
        return m, float("nan"), float("nan")
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def summarize(rows: Sequence[dict[str, Any]], out: str | Path, settings: dict[str, Any]) -> list[Path]:
    """``summary.csv`` (one row per seed, then ``mean``/``ci_low``/``ci_high``), ``summary.md`` and
    ``summary.json`` in ``out``, each written atomically."""
    out = Path(out)
    stats_cols = [c for c in COLUMNS if c.startswith(("final_mean", "final_success", "best_mean", "best_success"))]
    agg = {c: mean_ci([r[c] for r in rows]) for c in stats_cols}
    lines = [",".join(COLUMNS)] + [",".join(_fmt(r[c]) for c in COLUMNS) for r in rows]
    for k, name in enumerate(("mean", "ci_low", "ci_high")):
        lines.append(",".join([name] + [_fmt(agg[c][k]) if c in agg else "" for c in COLUMNS[1:]]))
    md = [f"# Sweep: {settings['algo']} on {settings['config']}, seeds {' '.join(str(r['seed']) for r in rows)}", "",
          f"{len(rows)} runs of {settings['timesteps'] or 'the config n_timesteps'} steps; final = the last evaluation, "
          "best = the best mean return; mean across seeds with a 95 % Student-t interval.", "",
          "| seed | final step | final return | final success | best step | best return | best success |", "|---|---|---|---|---|---|---|"]
    md += [f"| {r['seed']} | {_fmt(r['final_step'])} | {_fmt(r['final_mean_return'])} | {_fmt(r['final_success_rate'])} | "
           f"{_fmt(r['best_step'])} | {_fmt(r['best_mean_return'])} | {_fmt(r['best_success_rate'])} |" for r in rows]
    ci = {c: f"{_fmt(agg[c][0])} [{_fmt(agg[c][1])}, {_fmt(agg[c][2])}]" for c in stats_cols}
    md.append(f"| **mean [95 % CI]** | | {ci['final_mean_return']} | {ci['final_success_rate']} | | {ci['best_mean_return']} | "
              f"{ci['best_success_rate']} |")
    meta = {"settings": settings, "runs": list(rows), "across_seeds": {c: dict(zip(("mean", "ci_low", "ci_high"), agg[c])) for c in stats_cols}}
    return [write_text(out / "summary.csv", "\n".join(lines) + "\n"), write_text(out / "summary.md", "\n".join(md) + "\n"),
            write_text(out / "summary.json", json.dumps(meta, indent=1, default=str, allow_nan=True) + "\n")]


def run_sweep(config: str, seeds: Sequence[int], timesteps: int | None, out: str | Path, algo: str = "ppo",
              extra: Sequence[str] = (), ray_address: str | None = None, num_cpus: int | None = None) -> dict[str, Any]:
    """Train every seed (:func:`train_seed`, by :func:`~vservo_gym.rl.distributed.map_tasks`) and write
    the summary; returns ``{"rows", "files", "runtime_s"}``."""

    argvs = [seed_argv(s, config, algo, timesteps, out, extra) for s in seeds]
    check_runs(argvs)
    t0 = time.perf_counter()
    # a task whose worker died is run again: its retry resumes from the run's last checkpoint, and resume is exact
    rows = map_tasks(train_seed, [(a,) for a in argvs], ray_address, num_cpus, retries=RETRIES, labels=[f"seed {s}" for s in seeds],
                     on_done=lambda i, r: print(f"[sweep] seed {r['seed']} done: final return {_fmt(r['final_mean_return'])}"))
    settings = {"config": str(config), "algo": algo, "seeds": [int(s) for s in seeds], "timesteps": timesteps, "train_options": list(extra),
                "ray": ray_address}
    files = summarize(rows, out, settings)
    return {"rows": rows, "files": files, "runtime_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(prog="python -m baselines.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="the YAML of baselines.train")
    p.add_argument("--algo", default="ppo", help="SB3 algorithm (default: ppo)")
    p.add_argument("--seeds", type=int, nargs="+", required=True, help="training seeds, one run each")
    p.add_argument("--timesteps", type=int, default=None, help="env steps per run (default: the config's n_timesteps)")
    p.add_argument("--out", default="runs/sweep", help="OUT/seed_<s> per run and the summary (default: runs/sweep)")
    add_ray_arguments(p)
    a = p.parse_args(own)
    if len(set(a.seeds)) != len(a.seeds) or min(a.seeds) < 0:
        p.error("--seeds must be distinct and >= 0")
    if a.timesteps is not None and a.timesteps < 1:
        p.error("--timesteps must be >= 1")
    bad = [x for x in extra if x.split("=")[0] in _FORBIDDEN]
    if bad:
        p.error(f"after --: {' '.join(bad)} is set by the sweep itself")
    cli_check(a, p.prog)
    try:
        check_folder(a.out, "--out", ("summary.json",))
        check_runs([seed_argv(s, a.config, a.algo, a.timesteps, a.out, extra) for s in a.seeds])
    except ValueError as exc:
        p.error(str(exc))
    try:
        res = run_sweep(a.config, a.seeds, a.timesteps, a.out, a.algo, extra, a.ray, a.workers)
    except DistributedError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(Path(res["files"][1]).read_text())
    print(f"sweep of {len(a.seeds)} seeds in {res['runtime_s']:.0f} s; wrote {', '.join(str(f) for f in res['files'])}")
    return res


if __name__ == "__main__":
    main()
