"""Targets on saved training state and small file helpers: ``vecnorm`` (:func:`vservo_gym.rl.safe_io.vecnormalize_from_state`
with NaN / inf / negative / wrong-type fields), ``replay`` (:func:`~vservo_gym.rl.safe_io.load_replay_buffer` with ``pos``
out of range / negative / a float, NaN arrays), ``bc`` (:func:`vservo_gym.rl.bc.load_bc` with ``std = inf`` and other
normalizations), ``literal`` (:func:`~vservo_gym.rl.safe_io.parse_literal` on ``dict(...)`` texts) and ``atomic``
(:mod:`vservo_gym.tools.atomic`: the mode kept on overwrite, the umask left alone, long names, a trailing ``/``).

Each case knows whether its input is valid: an invalid one accepted is silent bad (also when the output is finite), a
valid one rejected is unclear, and a valid one accepted must give finite output."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .harness import INF, NAN, clear_error, exc_text, record, show

_BAD_NUM = [NAN, INF, -INF, -1.0, "x", None, [1.0], True]


# --------------------------------------------------------------------------- vecnorm
def _vn_venv():
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: gym.make("Pendulum-v1")])


def setup_state() -> dict:
    import torch

    torch.set_num_threads(1)
    return {"tmp": Path(tempfile.mkdtemp(prefix="vservo-fuzz-state-"))}


def _vn_fields() -> dict:
    """field -> (values, which of them are valid)."""
    num = {"clip_obs": [5.0, 0.0, 1e300], "clip_reward": [5.0, 0.0], "gamma": [0.9, 1.0, 1.5, -0.5], "epsilon": [1e-6, 0.0]}
    valid = {"clip_obs": {5.0, 1e300}, "clip_reward": {5.0}, "gamma": {0.9, 1.0}, "epsilon": {1e-6}}
    out = {k: (_BAD_NUM + v, valid[k]) for k, v in num.items()}
    out["norm_obs"] = (["yes", 1, None], set())
    out["norm_reward"] = (["yes", 0, None], set())
    out["obs_rms.count"] = (_BAD_NUM + [1e6], {1e6})
    out["ret_rms.count"] = (_BAD_NUM + [1e6], {1e6})
    out["obs_rms.mean"] = ([[NAN, 0.0, 0.0], [0.0, 0.0], "x", [INF, 0, 0], [0.1, 0.2, 0.3]], {(0.1, 0.2, 0.3)})
    out["obs_rms.var"] = ([[-1.0, 1.0, 1.0], [NAN, 1, 1], [0.0, 0.0, 0.0], [2.0, 2.0, 2.0]], {(2.0, 2.0, 2.0), (0.0, 0.0, 0.0)})
    out["ret_rms.var"] = ([NAN, INF, -1.0, 2.0], {2.0})
    out["norm_obs_keys"] = ([["nosuch"], "x"], set())
    return out


def gen_vecnorm(rng, scale) -> list:
    cases = [(f, i) for f, (vals, _) in _vn_fields().items() for i in range(len(vals))] + [("missing", k) for k in ("gamma", "obs_rms", "epsilon")]
    cases.append(("original", 0))
    return cases if scale >= 1 else [cases[i] for i in np.sort(rng.permutation(len(cases))[:max(5, round(len(cases) * scale))])]


def _vn_state(case) -> tuple[dict, str, bool]:
    from stable_baselines3.common.vec_env import VecNormalize

    from vservo_gym.rl.safe_io import vecnormalize_state

    vn = VecNormalize(_vn_venv(), gamma=0.99)
    vn.reset()
    for _ in range(20):
        vn.step(np.random.default_rng(0).uniform(-2, 2, (1, 1)))
    state = vecnormalize_state(vn)
    vn.close()
    f, i = case
    if f == "original":
        return state, "original state", True
    if f == "missing":
        state.pop(i)
        return state, f"no {i}", False
    vals, valid = _vn_fields()[f]
    v = vals[i]
    obj, _, key = f.rpartition(".")
    (state[obj] if obj else state)[key] = v
    ok = (tuple(v) if isinstance(v, list) else v) in valid and not isinstance(v, bool)
    return state, f"{f} = {show(v)}", ok


def run_vecnorm(case, ctx):
    from vservo_gym.rl.safe_io import vecnormalize_from_state

    state, label, valid = _vn_state(case)
    at = f"vecnorm.{case[0]}"
    try:
        vn = vecnormalize_from_state(_vn_venv(), state)
    except Exception as e:
        if valid:
            return record("unclear", at, label, "valid state rejected: " + exc_text(e))
        names = [case[0].rpartition(".")[2], case[0].split(".")[0], str(case[1])]
        return record("clear" if clear_error(e, names) else "unclear", at, label, exc_text(e))
    try:
        obs = vn.reset()
        prob = None if np.isfinite(obs).all() else f"non-finite observation {show(obs)} after reset"
        for t in range(10):
            obs, r, _, _ = vn.step(np.zeros((1, 1)))
            if not prob and not (np.isfinite(obs).all() and np.isfinite(r).all()):
                prob = f"non-finite observation {show(obs)} / reward {show(r)} at step {t}"
    except Exception as e:
        prob = f"accepted, then {exc_text(e)}"
    if not valid:
        prob = "invalid state accepted" + (f"; {prob}" if prob else "")
    return record("silent_bad" if prob else "ok", at, label, prob or "finite observations")


# --------------------------------------------------------------------------- replay
_RB = 64


def _buffer():
    import gymnasium as gym
    from stable_baselines3.common.buffers import ReplayBuffer

    env = gym.make("Pendulum-v1")
    return ReplayBuffer(_RB, env.observation_space, env.action_space, device="cpu", n_envs=1)


def gen_replay(rng, scale) -> list:
    cases = [("pos", v) for v in (_RB, _RB + 1, -1, 1.5, 10**12, 10, 5)] + [("full", v) for v in (2, 0.5, True)]
    cases += [(k, f) for k in ("observations", "actions", "rewards", "next_observations") for f in ("nan", "inf")]
    cases += [("original", 0)]
    return cases if scale >= 1 else [cases[i] for i in np.sort(rng.permutation(len(cases))[:max(5, round(len(cases) * scale))])]


def _replay_file(case, path: Path) -> tuple[str, bool]:
    from vservo_gym.rl.safe_io import save_replay_buffer

    rb, r = _buffer(), np.random.default_rng(0)
    for _ in range(20):
        rb.add(r.normal(size=(1, 3)), r.normal(size=(1, 3)), r.uniform(-2, 2, (1, 1)), r.normal(size=1), np.zeros(1), [{}])
    path.write_bytes(save_replay_buffer(rb))
    key, v = case
    if key == "original":
        return "original buffer", True
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if key in ("pos", "full"):
        arrays[key] = np.asarray(v)
        valid = (key == "pos" and isinstance(v, int) and 0 <= v < _RB and v <= 20) or (key == "full" and isinstance(v, bool))
    else:
        arrays[key] = arrays[key].astype(float)
        arrays[key].reshape(-1)[3] = NAN if v == "nan" else INF
        arrays[key] = arrays[key].astype(np.float32)
        valid = False
    np.savez(path, **arrays)
    return f"{key} = {show(v)}", valid


def run_replay(case, ctx):
    from vservo_gym.rl.safe_io import load_replay_buffer

    path = ctx["tmp"] / "rb.npz"
    label, valid = _replay_file(case, path)
    at = f"replay.{case[0]}"
    rb = _buffer()
    try:
        load_replay_buffer(rb, path)
    except Exception as e:
        if valid:
            return record("unclear", at, label, "valid buffer rejected: " + exc_text(e))
        return record("clear" if clear_error(e, [case[0], "rb.npz"]) else "unclear", at, label, exc_text(e))
    try:
        s = rb.sample(8)
        fin = all(np.isfinite(x.numpy()).all() for x in (s.observations, s.actions, s.rewards, s.next_observations))
        prob = None if fin else "non-finite samples"
    except Exception as e:
        prob = f"accepted, then sample raised {exc_text(e)}"
    if not valid:
        prob = f"invalid buffer accepted (pos read back {rb.pos!r}, full {rb.full!r})" + (f"; {prob}" if prob else "")
    return record("silent_bad" if prob else "ok", at, label, prob or "samples finite")


# --------------------------------------------------------------------------- bc
def gen_bc(rng, scale) -> list:
    stds = [("std", v) for v in ("inf", "nan", "0", "-1", "1e-30", "1e30", "2")]
    return stds + [("mean", v) for v in ("nan", "inf", "1e30", "0.5")] + [("original", "")]


def run_bc(case, ctx):
    import torch

    from vservo_gym.rl.bc import BCAgent, load_bc, make_net
    from vservo_gym.rl.obs import ObsSpec

    spec = ObsSpec(n_features=4)
    path = ctx["tmp"] / "bc.pt"
    BCAgent(make_net(spec.dim, (16,)), spec, np.zeros(spec.dim), np.ones(spec.dim), {"hidden": [16]}).save(path)
    key, v = case
    valid = key == "original" or (key == "std" and v in ("1e-30", "1e30", "2")) or (key == "mean" and v in ("1e30", "0.5"))
    if key != "original":
        d = torch.load(path, weights_only=True)
        d[key] = torch.full_like(d[key], float(v)) if v != "-1" else -torch.ones_like(d[key])
        torch.save(d, path)
    label, at = f"{key} = {v}" if v else "original", f"bc.{key}"
    try:
        agent = load_bc(path)
    except Exception as e:
        if valid:
            return record("unclear", at, label, "valid file rejected: " + exc_text(e))
        return record("clear" if clear_error(e, [key, "bc.pt", "normalization"]) else "unclear", at, label, exc_text(e))
    obs = {"features": np.full((4, 2), 0.1, np.float32), "visible": np.ones(4, np.int8), "desired": np.zeros((4, 2), np.float32)}
    try:
        a = np.asarray(agent.predict(obs, episode_start=True)[0], float)
        prob = None if np.isfinite(a).all() else f"non-finite action {a}"
    except Exception as e:
        prob = f"accepted, then predict raised {exc_text(e)}"
    if not valid:
        prob = "invalid normalization accepted" + (f"; {prob}" if prob else "")
    return record("silent_bad" if prob else "ok", at, label, prob or "finite actions")


# --------------------------------------------------------------------------- literal
_LITERALS = {"dict(a=1e999)": False, "dict(a=1, a=2)": False, "dict(a=-1e999)": False, "dict(net_arch=[64, 64])": True,
             "dict(a=float('nan'))": False, "dict(a=1e308)": True}


def gen_literal(rng, scale) -> list:
    return list(_LITERALS)


def run_literal(text, ctx):
    import math

    from vservo_gym.rl.safe_io import parse_literal

    valid = _LITERALS[text]
    try:
        v = parse_literal(text)
    except Exception as e:
        if valid:
            return record("unclear", "literal", text, "valid literal rejected: " + exc_text(e))
        return record("clear" if isinstance(e, (ValueError, TypeError)) else "unclear", "literal", text, exc_text(e))
    vals = list(v.values()) if isinstance(v, dict) else v if isinstance(v, list) else [v]
    nonfinite = any(isinstance(x, float) and not math.isfinite(x) for x in vals)
    prob = None if valid and not nonfinite else f"accepted as {show(v)}"
    return record("silent_bad" if prob else "ok", "literal", text, prob or "")


# --------------------------------------------------------------------------- atomic
def gen_atomic(rng, scale) -> list:
    return [("mode", m) for m in (0o600, 0o640, 0o755, 0o644)] + [("name", n) for n in (200, 240, 245, 250, 255, 256)] + [
        ("slash", "missing/"), ("slash", "dir/"), ("umask", 0)]


def run_atomic(case, ctx):
    import vservo_gym.tools.atomic as atomic

    d = Path(tempfile.mkdtemp(dir=ctx["tmp"]))
    kind, arg = case
    label, at = f"{kind} {oct(arg) if kind == 'mode' else arg}", f"atomic.{kind}"
    try:
        if kind == "mode":
            p = d / "f.txt"
            p.write_text("old")
            os.chmod(p, arg)
            atomic.write_text(p, "new")
            got = os.stat(p).st_mode & 0o777
            return record("ok" if got == arg else "silent_bad", at, label, f"mode {oct(arg)} -> {oct(got)} on overwrite")
        if kind == "umask":
            calls, real = [], os.umask
            os.umask = lambda m: (calls.append(m), real(m))[1]  # noqa: E731  (another thread would see the changed mask)
            try:
                atomic.write_text(d / "u.txt", "x")
            finally:
                os.umask = real
            return record("silent_bad" if calls else "ok", at, label, f"os.umask called {len(calls)} times" if calls else "umask untouched")
        if kind == "name":
            p = d / ("n" * arg)
            try:
                atomic.write_text(p, "x")
            except Exception as e:
                ok = arg > 255 and clear_error(e, [p.name[:20], "name", "long"]) or arg > 255 and isinstance(e, (ValueError, OSError))
                return record("clear" if ok else "unclear", at, label, ("" if arg > 255 else "valid name rejected: ") + exc_text(e)[:160])
            good = arg <= 255 and p.read_text() == "x"
            return record("ok" if good else "silent_bad", at, label, "written" if good else "a name over 255 characters written")
        (d / "dir").mkdir()
        p = f"{d}{os.sep}{arg}"  # a str: Path() would drop the trailing '/'
        try:
            atomic.write_text(p, "x")
        except Exception as e:
            return record("clear" if isinstance(e, (ValueError, OSError)) and "/" in str(e) else "unclear", at, label, exc_text(e))
        made = [str(q.relative_to(d)) for q in d.rglob("*") if q.is_file()]
        return record("silent_bad", at, label, f"a path ending in '/' was written as a file: {made}")
    finally:
        shutil.rmtree(d, ignore_errors=True)
