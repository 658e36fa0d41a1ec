"""The leaderboard of benchmark v1: every reference policy and shipped agent on every benchmark
setting, parked success, with paired comparisons against the planner.

``vservo-gym leaderboard [--episodes 200] [--policies all] [--settings all] [--agents-dir DIR] [--out results/leaderboard]``

Each policy runs episode ``k`` of each setting on ``reset(seed=TEST_SEED + k)`` (the held-out
test seeds, :data:`vservo_gym.envs.benchmark.TEST_SEED`), ``TEST_EPISODES`` = 200 episodes, at
the current version (v1: success = parked, :mod:`vservo_gym.envs.benchmark`), through the one
evaluation loop (:func:`vservo_gym.tools.evaluation.evaluate`).  Per policy and setting:

========================  =====================================================================
``parked``                parked rate with its Wilson 95 % interval
``t_park_s``              median time to park over the parked episodes (s)
``ratio``                 median of time to park / its lower bound from the start pose
                          (:func:`vservo_gym.sim.kinematics.park_time_bound`)
``err_cm``, ``err_deg``   median position / heading error at park (parked episodes)
``vs planner``            the parked-rate difference to the planner on the same seeds and
                          McNemar's exact p-value (:func:`vservo_gym.tools.stats.mcnemar_exact`)
``train``                 learned agents: training env steps and wall time (from the sidecar)
========================  =====================================================================

Writes ``leaderboard.md`` (the table the README shows), ``leaderboard.csv`` (one row per policy
and setting, every column), ``leaderboard.json`` (the per-episode parked flags too, so paired
tests can be rerun) and ``leaderboard.png`` (parked rate with intervals), all atomically.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vservo_gym.envs.benchmark import SETTINGS, TEST_EPISODES, TEST_SEED
from vservo_gym.tools.atomic import write_bytes, write_text
from vservo_gym.tools.outputs import check_folder
from vservo_gym.tools.evaluation import evaluate
from vservo_gym.tools.stats import mcnemar_exact

__all__ = ["REFERENCE", "default_policies", "load_policies", "run_leaderboard", "format_markdown", "main"]

REFERENCE = "planner"  #: the policy every other one is compared with, paired
BUILTIN = ("planner", "planner_oracle", "analytic", "oracle", "pbvs")


def default_policies(agents_dir: str | Path | None = None) -> list[str]:
    """The built-in reference policies, then every features agent (SB3 and BC) of ``agents_dir``
    (default: the shipped ones)."""
    from vservo_gym.rl.compare.grid import available_agents
    from vservo_gym.rl.zoo import AGENTS_DIR

    return list(BUILTIN) + available_agents(AGENTS_DIR if agents_dir is None else agents_dir)


def _load(name: str, agents_dir: str | Path | None) -> Any:
    if name in BUILTIN:
        return name
    from vservo_gym.rl.zoo import load_agent

    return load_agent(name, agents_dir)


def _training(policy: Any) -> dict[str, Any]:
    meta = getattr(policy, "meta", None) or {}
    wall = meta.get("train_time_s", meta.get("train_wall_s"))
    steps = meta.get("train_steps_total", meta.get("num_timesteps"))  # a fine-tuned agent counts its start too
    return {"train_steps": steps, "train_wall_s": None if wall is None else float(wall)}


def load_policies(policies: Sequence[str], settings: Sequence[str], agents_dir: str | Path | None = None) -> dict[str, Any]:
    """Every policy loaded and checked against every setting's observation (an agent's feature count
    or image size, :func:`vservo_gym.tools.policy_env.check_fits`) before any episode; one-line
    ``ValueError`` naming the policy and the setting."""
    import gymnasium as gym

    from vservo_gym import ENV_ID
    from vservo_gym.tools.policy_env import check_fits

    loaded: dict[str, Any] = {}
    for name in policies:
        try:
            loaded[name] = _load(name, agents_dir)
        except (FileNotFoundError, ImportError) as exc:
            raise ValueError(f"--policies {name!r}: {exc}") from None
        if isinstance(loaded[name], str):
            continue
        for setting in settings:
            env = gym.make(ENV_ID, **SETTINGS[setting].kwargs())
            try:
                check_fits(loaded[name], env, f"policy {name} on setting {setting}")
            finally:
                env.close()
    return loaded


def run_leaderboard(policies: Sequence[str], settings: Sequence[str], episodes: int = TEST_EPISODES, seed: int = TEST_SEED,
                    log: Any = print, agents_dir: str | Path | None = None) -> dict[str, Any]:
    """Evaluate every policy on every setting (agents by name from ``agents_dir``, else shipped, or
    by path); returns ``{"rows": [...], "parked": {policy: {setting: [bool]}}, ...}``."""
    rows, parked = [], {}
    loaded = load_policies(policies, settings, agents_dir)  # every agent checked before the first episode
    for name in policies:
        policy = loaded[name]
        parked[name] = {}
        for setting in settings:
            t0 = time.perf_counter()
            res = evaluate(policy, SETTINGS[setting].kwargs(), episodes, seed=seed, num_envs=episodes, progress=False)
            s = res.summary()
            flags = [bool(r.parked) for r in res.records]
            parked[name][setting] = flags
            rows.append({"policy": name, "setting": setting, "episodes": episodes, "parked_rate": s["parked_rate"],
                         "parked_ci_low": s["parked_rate_ci95"][0], "parked_ci_high": s["parked_rate_ci95"][1],
                         "reached_rate": s["reached_rate"], "time_to_park_s": s["time_to_park_s"]["median"],
                         "ratio_to_bound": s["park_time_ratio_to_bound"]["median"],
                         "parked_position_error_m": s["parked_position_error_m"]["median"],
                         "parked_heading_error_deg": s["parked_heading_error_deg"]["median"],
                         "failures": json.dumps(s["failures"], sort_keys=True), **_training(policy),
                         "eval_wall_s": time.perf_counter() - t0})
            log(f"{name:>16} {setting:<12} parked {s['parked_rate']:.3f} ({time.perf_counter() - t0:.0f} s)")
    for row in rows:  # paired against the reference on the same seeds
        ref = parked.get(REFERENCE, {}).get(row["setting"])
        if ref is not None and row["policy"] != REFERENCE:
            m = mcnemar_exact(ref, parked[row["policy"]][row["setting"]])
            row.update(vs_planner_diff=m["difference"], vs_planner_p=m["p_value"], vs_planner_only_this=m["n01"],
                       vs_planner_only_planner=m["n10"])
    return {"rows": rows, "parked": parked, "settings": list(settings), "episodes": episodes, "seed": seed}


def _f(v: Any, fmt: str, scale: float = 1.0) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v * scale)


def format_markdown(board: dict[str, Any]) -> str:
    """The leaderboard table (one row per policy, a column group per setting) and the paired tests."""
    settings, rows = board["settings"], board["rows"]
    by = {(r["policy"], r["setting"]): r for r in rows}
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    main_setting = "benchmark" if "benchmark" in settings else settings[0]
    policies.sort(key=lambda p: -(by[(p, main_setting)]["parked_rate"] or 0.0))
    head = ["policy"] + [f"{s} parked [95 % CI]" for s in settings] + [
        f"{main_setting}: t park (s)", "x bound", "err at park (cm / deg)", "train (env steps, wall)"]
    lines = [f"# Leaderboard: benchmark v1 (parked success), {board['episodes']} held-out episodes per cell "
             f"(seeds {board['seed']}..{board['seed'] + board['episodes'] - 1})", "",
             "Parked: inside 5 cm / 2 deg with |v| <= 2 cm/s and |w| <= 2 deg/s for 1 s (`vservo_gym.envs.benchmark`). "
             "Time to park, its ratio to the per-episode lower bound and the error at park are medians over the parked "
             f"episodes of `{main_setting}`. Regenerate: `vservo-gym leaderboard"
             + (f" --agents-dir {board['agents_dir']}" if board.get("agents_dir") else "") + "`.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in policies:
        cells = [p]
        for s in settings:
            r = by[(p, s)]
            cells.append(f"{r['parked_rate']:.3f} [{r['parked_ci_low']:.2f}, {r['parked_ci_high']:.2f}]")
        r = by[(p, main_setting)]
        wall = r.get("train_wall_s")
        train = "–" if r.get("train_steps") is None else f"{r['train_steps'] / 1e6:.2f} M, {_f(wall, '{:.1f}', 1 / 60)} min"
        cells += [_f(r["time_to_park_s"], "{:.1f}"), _f(r["ratio_to_bound"], "{:.2f}"),
                  f"{_f(r['parked_position_error_m'], '{:.2f}', 100)} / {_f(r['parked_heading_error_deg'], '{:.2f}')}", train]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"## Paired against `{REFERENCE}` (same seeds; McNemar's exact test on the parked outcomes)", "",
              "| policy | " + " | ".join(f"{s}: diff (p)" for s in settings) + " |", "|---|" + "---|" * len(settings)]
    for p in policies:
        if p == REFERENCE:
            continue
        cells = [p]
        for s in settings:
            r = by[(p, s)]
            cells.append("–" if "vs_planner_p" not in r else f"{r['vs_planner_diff']:+.3f} ({r['vs_planner_p']:.2g})")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "A positive difference: the policy parks more often than the planner on the same seeds; p < 0.05 marks "
              "a difference the paired test finds significant."]
    return "\n".join(lines) + "\n"


def _csv(rows: list[dict[str, Any]]) -> str:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _plot(board: dict[str, Any]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings, rows = board["settings"], board["rows"]
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    by = {(r["policy"], r["setting"]): r for r in rows}
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(settings) + 2), 4))
    width = 0.8 / max(len(policies), 1)
    cmap = plt.get_cmap("tab20")
    for j, p in enumerate(policies):
        x = np.arange(len(settings)) + (j - (len(policies) - 1) / 2) * width
        y = np.array([by[(p, s)]["parked_rate"] for s in settings])
        lo = y - np.array([by[(p, s)]["parked_ci_low"] for s in settings])
        hi = np.array([by[(p, s)]["parked_ci_high"] for s in settings]) - y
        ax.bar(x, y, width, yerr=[lo, hi], capsize=2, label=p, color=cmap(j % 20))
    ax.set_xticks(np.arange(len(settings)), settings)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("parked rate (Wilson 95 % CI)")
    ax.set_title(f"benchmark v1, {board['episodes']} held-out episodes per bar")
    ax.legend(fontsize=7, ncol=2, loc="lower left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return buf.getvalue()


def write(board: dict[str, Any], out: Path) -> list[Path]:
    """Write the four files into ``out`` (atomically); returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "leaderboard.md", out / "leaderboard.csv", out / "leaderboard.json", out / "leaderboard.png"]
    write_text(paths[0], format_markdown(board))
    write_text(paths[1], _csv(board["rows"]))
    write_text(paths[2], json.dumps(board, indent=1, default=lambda v: None) + "\n")
    write_bytes(paths[3], _plot(board))
    return paths


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vservo-gym leaderboard", description="The benchmark-v1 leaderboard: every policy on "
                                "every setting, parked success, paired against the planner.")
    p.add_argument("--episodes", type=int, default=TEST_EPISODES, help=f"held-out episodes per cell (default: {TEST_EPISODES})")
    p.add_argument("--policies", default="all", help="comma-separated policy or agent names (default: all built-in and shipped)")
    p.add_argument("--settings", default="all", help=f"comma-separated settings of {sorted(SETTINGS)} (default: all)")
    p.add_argument("--out", default="results/leaderboard", help="output folder (default: results/leaderboard)")
    p.add_argument("--agents-dir", default=None, help="also rank the agents of this folder (default: only the shipped ones)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    settings = list(SETTINGS) if a.settings == "all" else [s.strip() for s in a.settings.split(",")]
    bad = [s for s in settings if s not in SETTINGS]
    if bad:
        p.error(f"--settings: unknown {bad}; known: {sorted(SETTINGS)}")
    if a.agents_dir is not None and not Path(a.agents_dir).is_dir():
        p.error(f"--agents-dir {a.agents_dir!r}: no such folder")
    known = default_policies(a.agents_dir)
    policies = known if a.policies == "all" else [s.strip() for s in a.policies.split(",")]
    bad = [q for q in policies if q not in known and not Path(q).is_file()]
    if bad:
        p.error(f"--policies: unknown {bad}; known: {known} or an agent's file")
    out = Path(a.out)
    try:  # a probe write of every file (its folder created) before the episodes: /proc/x fails now
        check_folder(out, "--out", ("leaderboard.md", "leaderboard.csv", "leaderboard.json", "leaderboard.png"))
    except ValueError as exc:
        p.error(str(exc))
    try:  # agents loaded and checked before any episode (run_leaderboard loads them again: a second or two)
        load_policies(policies, settings, a.agents_dir)
    except ValueError as exc:
        p.error(str(exc))
    t0 = time.perf_counter()
    board = run_leaderboard(policies, settings, a.episodes, log=lambda m: print(m, file=sys.stderr, flush=True),
                            agents_dir=a.agents_dir)
    board["agents_dir"] = a.agents_dir
    board["wall_s"] = time.perf_counter() - t0
    for path in write(board, out):
        print(f"wrote {path}")
    print(f"leaderboard: {len(policies)} policies x {len(settings)} settings x {a.episodes} episodes in {board['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
