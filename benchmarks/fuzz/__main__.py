"""Command line of the fuzzing harness (``python -m benchmarks.fuzz`` or ``python benchmarks/fuzz``; see the package docstring)."""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root, also when run as ``python benchmarks/fuzz``

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from collections import Counter  # noqa: E402

import benchmarks.fuzz as package  # noqa: E402
from benchmarks.fuzz import agent_target, cli_target, env_targets, estimator_target, scene_targets, state_targets  # noqa: E402
from benchmarks.fuzz.harness import CATS, ORDER, RUN_ORDER, run_child, warm_env  # noqa: E402
from benchmarks.fuzz.kill_target import run_kill  # noqa: E402

#: name -> (cases from (rng, scale), run one case with the context, context set up once per worker); ``kill`` runs apart
TARGETS = {"config": (env_targets.gen_config, env_targets.run_config, warm_env), "step": (env_targets.gen_step, env_targets.run_steps, warm_env),
           "vector": (env_targets.gen_vector, env_targets.run_steps, warm_env),
           "estimator": (estimator_target.gen_estimator, estimator_target.run_estimator, dict),
           "options": (env_targets.gen_options, env_targets.run_options, warm_env),
           "agent": (agent_target.gen_agent, agent_target.run_agent, agent_target.setup_agent),
           "frontend": (scene_targets.gen_frontend, scene_targets.run_frontend, warm_env),
           "spec": (scene_targets.gen_spec, scene_targets.run_spec, warm_env),
           **{t: (getattr(state_targets, f"gen_{t}"), getattr(state_targets, f"run_{t}"), state_targets.setup_state)
              for t in ("vecnorm", "replay", "bc", "literal", "atomic")},
           "cli": (cli_target.gen_cli, cli_target.run_cli, cli_target.setup_cli)}
DOC = package.__doc__


def _summary(res: dict) -> dict:
    recs = res["records"]
    c = Counter(r["cat"] for r in recs)
    by = {cat: dict(Counter(r["where"] for r in recs if r["cat"] == cat).most_common()) for cat in CATS[1:4]}  # unclear, silent, crash
    return {"tried": len(recs), **{k: c.get(k, 0) for k in CATS}, "code_ran": sum(bool(r.get("code_ran")) for r in recs), "by_where": by}


def _examples(recs: list[dict], k: int) -> list[dict]:
    """Up to ``k`` crash / silent-bad / unclear records: one per (category, where) first, alternating between the
    classes (the part of ``where`` before the dot)."""
    order = ("crash", "silent_bad", "unclear")
    bad = sorted((r for r in recs if r["cat"] in order), key=lambda r: order.index(r["cat"]))
    rank, level, ranked = Counter(), Counter(), []
    for r in bad:
        rw = rank[(r["cat"], r["where"])]
        ranked.append((rw, level[(rw, r["where"].split(".")[0])], r))
        rank[(r["cat"], r["where"])] += 1
        level[(rw, r["where"].split(".")[0])] += 1
    return [x[2] for x in sorted(ranked, key=lambda x: x[:2])][:k]


def _markdown(results: dict, k: int) -> str:
    lines = ["| target | inputs tried | clear errors | unclear errors | silent bad | crashes | ok | kills not landed | time (s) |",
             "|---|" + "---:|" * 8]
    for t, res in results.items():
        s = _summary(res)
        lines.append(f"| {t} | {s['tried']} | {s['clear']} | {s['unclear']} | {s['silent_bad']} | {s['crash']} | {s['ok']} | {s['not_landed']} "
                     f"| {res['seconds']:.0f} |")
    if "agent" in results:
        lines.append(f"\nagent: files whose content ran code (pickle payloads, planted modules): **{_summary(results['agent'])['code_ran']}** "
                     "(must be 0)")
    for t, res in results.items():
        if res.get("error"):
            lines.append(f"\n**{t}: target failed**: {res['error'].strip().splitlines()[-1] if res['error'].strip() else res['error']}")
        ex = res["records"][:40] if t == "kill" else _examples(res["records"], k)
        if ex:
            n_bad = sum(r["cat"] in ("crash", "silent_bad", "unclear") for r in res["records"])
            lines.append(f"\n### {t}: {len(ex)} of {n_bad} unclear / silent bad / crash" + (" (every kill listed)" if t == "kill" else ""))
            lines += [f"- **{r['cat']}** `{r['where']}` = `{r['value']}`: {r['detail']}" for r in ex]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.fuzz", description=DOC.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="multiplies the number of inputs of every target")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the full report here (atomically)")
    p.add_argument("--targets", default=",".join(RUN_ORDER), help=f"comma-separated subset of {','.join(RUN_ORDER)}")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds one input may take before it counts as a hang (crash)")
    p.add_argument("--examples", type=int, default=10, help="examples printed per target")
    a = p.parse_args(argv)
    targets = [t.strip() for t in a.targets.split(",") if t.strip()]
    if not targets or set(targets) - set(ORDER) or not a.scale > 0:
        p.error(f"--targets must name some of {ORDER} and --scale must be > 0")
    if a.json:
        try:  # refuse a bad destination now, not after minutes of work
            from vservo_gym.tools.atomic import check_destination

            check_destination(a.json)
        except ValueError as exc:
            p.error(f"--json: {exc}")
        except ImportError:
            pass  # mid-edit: the write at the end reports it
    t0, results = time.time(), {}
    for t in targets:
        ts = time.time()
        print(f"[fuzz] {t} ...", file=sys.stderr, flush=True)
        try:
            res = run_kill(a.seed, a.scale) if t == "kill" else run_child(t, TARGETS[t], a.seed, a.scale, a.timeout)
        except Exception:
            res = {"records": [], "error": traceback.format_exc()[-1500:]}
        res["seconds"] = time.time() - ts
        results[t] = res
        print(f"[fuzz] {t}: {len(res['records'])} inputs in {res['seconds']:.0f} s{' (error)' if res['error'] else ''}", file=sys.stderr, flush=True)
    print(_markdown(results, a.examples))
    print(f"\ntotal {time.time() - t0:.0f} s, seed {a.seed}, scale {a.scale}")
    if a.json:
        from vservo_gym.tools.atomic import write_text

        cats = DOC.split("Every input tried")[1].split("Targets:")[0]
        report = {"seed": a.seed, "scale": a.scale, "runtime_s": time.time() - t0, "categories": cats,
                  "targets": {t: {**_summary(r), "seconds": r["seconds"], "error": r["error"],
                                  "examples": [x for x in r["records"] if x["cat"] not in ("clear", "ok")][:1000]} for t, r in results.items()}}
        write_text(a.json, json.dumps(report, indent=1, default=str) + "\n")
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
