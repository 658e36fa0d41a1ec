"""Shared by every target: records and their classification, the pools of adversarial values, env-output checks and
the child-process runner that counts a dead or hung worker as a crash."""
from __future__ import annotations

import math
import multiprocessing as mp
import numbers
import os
import re
import shutil
import time
import traceback
import warnings
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]  # the fuzzer's own tree (may be a copy run against another checkout)
VEC = "vector_entry_point"
#: every target; the index seeds its inputs, so new targets go at the end (``kill`` still runs last by default)
ORDER = ("config", "step", "vector", "estimator", "options", "agent", "kill", "frontend", "spec", "vecnorm", "replay", "bc", "literal",
         "atomic", "cli")
RUN_ORDER = ORDER[:6] + ORDER[7:] + ("kill",)


def pkg_root() -> Path:
    """The checkout of the imported ``vservo_gym`` (its ``baselines`` and agent files), maybe not :data:`ROOT`."""
    import importlib.util

    spec = importlib.util.find_spec("vservo_gym")
    return Path(spec.origin).resolve().parents[1] if spec and spec.origin else ROOT


def _env_id() -> str:
    """``vservo/Parking-v1``, or ``-v0`` for a release before v1 (0.5.0)."""
    try:
        text = (pkg_root() / "vservo_gym" / "__init__.py").read_text()
    except OSError:
        return "vservo/Parking-v1"
    return "vservo/Parking-v1" if "Parking-v1" in text else "vservo/Parking-v0"


ENV_ID = _env_id()
CATS = ("clear", "unclear", "silent_bad", "crash", "ok", "not_landed")  # not_landed: a kill that came after the process ended
INF_OK = ("a_v_max", "a_w_max")  # documented: inf disables the acceleration limit
INF_INFO = ("time_to_reach", "time_to_park")  # documented (v1): +inf until the robot reached / parked
NAN, INF = float("nan"), float("inf")
NEAR = ("-default", "default*1000", "str(default)", "default+0.5", "float32(default)")


# --------------------------------------------------------------------------- values and records
def adversarial_pool() -> list:
    """Fresh adversarial values (objects and arrays are rebuilt per use)."""
    return [None, True, False, np.True_, "abc", "10", "", "nan", NAN, INF, -INF, 0, 0.0, -1, -1.0, 1e-300, -1e-300, 1e300, -1e300,
            10**7, 10**400, -(10**400), 2**63, 1.5, 2.5, 0.5, [1.0], [], (1.0, 2.0), (2.0, 1.0), (NAN, 1.0), (1.0, 2.0, 3.0),
            np.array([1.0]), np.array(1.0), np.float32(NAN), np.int64(3), np.float64(0.1), np.uint8(255), {"a": 1}, object(), 1 + 1j,
            b"1", np.zeros((3, 3)), np.array(["a", "b"]), Fraction(1, 3), Decimal("0.1")]


def near_default(d, j: int):
    """A near-valid variant ``NEAR[j]`` of the default ``d``."""
    if j == 2 or d is None:
        return str(d) if j == 2 else [d]
    try:
        a = np.asarray(d, dtype=float)
    except (TypeError, ValueError):
        return [d]
    out = (-a, a * 1000, None, a + 0.5, a.astype(np.float32))[j]
    if isinstance(d, tuple):
        return tuple(out.tolist())
    if isinstance(d, np.ndarray) or j == 4:
        return out if isinstance(d, np.ndarray) else np.float32(out)
    return int(out) if isinstance(d, int) and not isinstance(d, bool) and j != 3 else float(out)


def show(v) -> str:
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**18:
        return f"{'-' if v < 0 else ''}int({len(str(abs(v)))} digits)"
    if isinstance(v, np.ndarray) and v.size > 4:
        return f"array(shape={v.shape}, dtype={v.dtype})"
    text = repr(v).replace("\n", " ")
    return text if len(text) <= 70 else text[:67] + "..."


def exc_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}".replace("\n", " ")[:220]


def record(cat: str, where: str, value, detail: str = "", **extra) -> dict:
    return {"cat": cat, "where": where, "value": value if isinstance(value, str) else show(value), "detail": detail[:300], **extra}


def clear_error(e: BaseException, names) -> bool:
    from gymnasium.error import Error

    return isinstance(e, (TypeError, ValueError, Error)) and any(re.search(rf"\b{re.escape(n)}\b", str(e), re.I) for n in names)


# --------------------------------------------------------------------------- classification and env checks
def nonsense(v, ann: str, back, name: str) -> str | None:
    """Why accepting ``v`` for a field annotated ``ann`` (read back as ``back``) is clearly wrong, or None."""
    kinds = [k.strip() for k in str(ann).split("|")]
    k = kinds[0]
    if k == "unknown":
        return "unknown keyword accepted"
    if v is None:
        return None if "None" in kinds else "None accepted"
    if k == "bool":
        return None if isinstance(v, (bool, np.bool_)) else f"{type(v).__name__} accepted for a bool field (read back {back!r})"
    if k in ("float", "int"):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
            return f"{type(v).__name__} accepted for a {k} field (read back {show(back)})"
        try:
            x = float(v)
        except OverflowError:
            x = INF
        if math.isnan(x) or (math.isinf(x) and name not in INF_OK):
            return f"{x} accepted (read back {back!r})"
        if k == "int" and not x.is_integer():
            return f"non-integer {v!r} accepted for an int field (read back {back!r})"
        int_ok = k == "float" or back is None or isinstance(back, (int, np.integer))
        return None if int_ok else f"{show(v)} accepted for an int field, stored as {show(back)}"
    if k.startswith("tuple") or k == "np.ndarray":
        if isinstance(v, (str, bytes, dict)) or np.ndim(v) == 0:
            return f"{type(v).__name__} accepted for a sequence field"
        try:
            ok = np.isfinite(np.asarray(v, dtype=float)).all()
        except (TypeError, ValueError):
            return "non-numeric sequence accepted"
        return None if ok else "non-finite sequence accepted"
    return None if isinstance(v, str) and k == "str" or type(v).__name__ in kinds else f"{type(v).__name__} accepted for a {ann} field"


def bad_output(space, obs, r=None, info=None, render=None) -> str | None:
    """What is wrong with one reset/step output, or None."""
    if not space.contains(obs):
        return "observation outside observation_space"
    for key, val in list(obs.items() if isinstance(obs, dict) else [("obs", obs)]) + [("reward", r)] + list((info or {}).items()):
        a = np.asarray(val) if val is not None and not isinstance(val, (dict, str)) else np.zeros(0)
        if a.dtype.kind in "fc" and not np.isfinite(a).all() and not (key in INF_INFO and (np.isfinite(a) | (a == INF)).all()):
            return f"non-finite {key}: {show(val)}"
    if render is not None:
        frame = render()
        if not (isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.dtype == np.uint8):
            return f"render() gave {show(frame)}"
    return None


def exercise(env, steps: int = 20) -> str | None:
    """reset + ``steps`` random steps (and a render with a render_mode): the first problem, or None."""
    obs, info = env.reset(seed=0)
    env.action_space.seed(0)
    prob = bad_output(env.observation_space, obs, None, info)
    for t in range(steps):
        if prob:
            return f"{prob} (step {t})"
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        prob = bad_output(env.observation_space, obs, r, info)
        if not prob and (term or trunc):
            obs, info = env.reset()
            prob = bad_output(env.observation_space, obs, None, info)
    return prob or (bad_output(env.observation_space, obs, None, None, env.render) if env.unwrapped.render_mode else None)


def warm_env() -> dict:
    """Compile the kernels before the per-input timeout runs."""
    import gymnasium as gym

    import vservo_gym  # noqa: F401

    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.step(np.zeros(2))
    return {"env": env}


# --------------------------------------------------------------------------- field cases (config, options)
def sample_fields(rng, fl: list, n: int) -> list:
    """``n`` (field, value index) cases drawn from every field x (pool + near-default values)."""
    nv = len(adversarial_pool()) + len(NEAR)
    idx = np.sort(rng.permutation(len(fl) * nv)[:n]) if n <= len(fl) * nv else rng.integers(0, len(fl) * nv, n)
    return [(tuple(fl[i // nv][:3]), int(i % nv)) for i in idx]


def case_value(k: int, default):
    pool = adversarial_pool()
    if k < len(pool):
        return pool[k], show(pool[k])
    v = near_default(default, k - len(pool))
    return v, f"{NEAR[k - len(pool)]} = {show(v)}"


# --------------------------------------------------------------------------- child-process runner
def _describe(case) -> str:
    if isinstance(case, tuple) and len(case) == 2 and isinstance(case[0], tuple) and isinstance(case[1], int):
        k = case[1]
        return f"{case[0][0]}.{case[0][1]} = " + (show(adversarial_pool()[k]) if k < len(adversarial_pool()) else NEAR[k - len(adversarial_pool())])
    return f"{case[0]} {case[1]}" if isinstance(case, tuple) and case and isinstance(case[0], str) else show(case)


def _worker(name: str, funcs: tuple, seed: int, scale: float, start: int, conn) -> None:
    """Child process: run the cases of ``name`` (``funcs`` = case generator, runner, setup) from ``start``, announcing each before it runs."""
    warnings.simplefilter("ignore")
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1), os.dup2(null, 2)
    try:
        gen, run, setup = funcs
        ctx = setup()
        cases = gen(np.random.default_rng([seed, ORDER.index(name)]), scale)
    except BaseException:
        conn.send(("fatal", traceback.format_exc()[-1500:]))
        return
    conn.send(("count", len(cases)))
    for i in range(start, len(cases)):
        conn.send(("start", i, _describe(cases[i])))
        try:
            rec = run(cases[i], ctx)
        except Exception as e:
            rec = record("unclear", "harness", str(i), f"the harness itself failed: {exc_text(e)}")
        conn.send(("done", i, rec))
    if isinstance(ctx.get("tmp"), Path):
        shutil.rmtree(ctx["tmp"], ignore_errors=True)
    conn.send(("end",))


def run_child(name: str, funcs: tuple, seed: int, scale: float, timeout: float) -> dict:
    """All cases of ``name`` in child processes; a child that dies or hangs costs one case (a crash) and is restarted.

    ``funcs`` = (cases from (rng, scale), run one case with the context, set up the context once per worker): module-level
    functions, pickled by reference into the spawned child."""
    ctx, recs, start, error, retried = mp.get_context("spawn"), [], 0, None, False
    while True:
        rd, wr = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_worker, args=(name, funcs, seed, scale, start, wr), daemon=True)
        p.start()
        wr.close()
        cur, label, n, done = None, "", None, False
        while not done:
            if not rd.poll(timeout if n is not None else 900):
                p.kill()
                recs += [record("crash", "hang", label, f"case {cur}: no answer in {timeout:.0f} s")] if cur is not None else []
                break
            try:
                msg = rd.recv()
            except EOFError:
                p.join()
                recs += [record("crash", "died", label, f"case {cur}: exit code {p.exitcode}")] if cur is not None else []
                break
            if msg[0] == "count":
                n = msg[1]
            elif msg[0] == "start":
                cur, label = msg[1], msg[2]
            elif msg[0] == "done":
                recs.append(msg[2])
                cur = None
            else:
                error, done = (msg[1] if msg[0] == "fatal" else None), True
        p.join(10)
        rd.close()
        if error and not retried:  # others may be mid-edit: one retry after a pause
            retried, error = True, None
            time.sleep(20)
            continue
        if done or error or cur is None or cur + 1 >= (n or 0):
            if cur is None and not done and not error:
                error = f"worker died outside a case (exit code {p.exitcode})"
            return {"records": recs, "error": error}
        start = cur + 1
