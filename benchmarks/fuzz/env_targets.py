"""Targets ``config`` (env keywords and nested config fields), ``step`` / ``vector`` (actions, seeds, reset options,
vector-env arguments) and ``options`` (EstimatorOptions, AnalyticOptions, PlannerOptions fields)."""
from __future__ import annotations

import numbers
import warnings
from fractions import Fraction

import numpy as np

from .harness import (ENV_ID, INF, INF_OK, NAN, VEC, bad_output, case_value, clear_error, exc_text, exercise, nonsense, record, sample_fields,
                      show)


# --------------------------------------------------------------------------- config
def _config_fields() -> list[tuple[str, str, str, object]]:
    """(where, name, annotation, default) of every env keyword and nested field."""
    from dataclasses import fields

    from vservo_gym.sim.kinematics import RobotLimits
    from vservo_gym.sim.scenes import PAPER_CAMERA, RandomSceneSpec, Scene, make_scene
    from vservo_gym.sim.simulator import ParkingConfig

    cfg, lim = ParkingConfig(), RobotLimits()
    out = [("env", f.name, f.type, getattr(cfg, f.name)) for f in fields(ParkingConfig)]
    out += [("env", "render_mode", "str | None", None)] + [("env", n, "float", getattr(lim, n)) for n in ("v_max", "w_max", "a_v_max", "a_w_max")]
    out += [("env", n, "unknown", None) for n in ("noise", "n_feature", "Scene")]
    for where, cls, base in (("limits", RobotLimits, lim), ("camera", type(PAPER_CAMERA), PAPER_CAMERA),
                             ("random_spec", RandomSceneSpec, RandomSceneSpec()), ("scene", Scene, make_scene("paper"))):
        out += [(where, f.name, f.type, getattr(base, f.name)) for f in fields(cls)]
    return out


def gen_config(rng, scale) -> list:
    return sample_fields(rng, _config_fields(), max(1, round(2000 * scale)))


def _config_kwargs(where: str, name: str, v) -> dict:
    from dataclasses import fields

    from vservo_gym.sim.kinematics import RobotLimits
    from vservo_gym.sim.scenes import PAPER_CAMERA, RandomSceneSpec, make_scene

    if where == "env":
        return {name: v, **({"scene": "random"} if name in ("n_features", "random_spec") else {})}
    if where == "limits":
        return {"limits": RobotLimits(**{name: v})}
    if where == "random_spec":
        return {"scene": "random", "random_spec": RandomSceneSpec(**{name: v})}
    base = PAPER_CAMERA if where == "camera" else make_scene("paper")
    obj = type(base)(**{**{f.name: getattr(base, f.name) for f in fields(type(base))}, name: v})
    return {"camera": obj} if where == "camera" else {"scene": obj}


def _readback(env, where: str, name: str):
    u = env.unwrapped
    if name == "render_mode":
        return u.render_mode
    cfg = u.config
    obj = cfg if where == "env" and name not in INF_OK + ("v_max", "w_max") else getattr(cfg, "limits" if where == "env" else where)
    return getattr(obj, name, None)


def run_config(case, ctx):
    import gymnasium as gym

    (where, name, ann), k = case
    defaults = {f[:2]: f[3] for f in ctx.setdefault("fields", _config_fields())}
    v, label = case_value(k, defaults[(where, name)])
    at = f"{where}.{name}"
    try:
        env = gym.make(ENV_ID, **_config_kwargs(where, name, v))
    except Exception as e:
        return record("clear" if clear_error(e, [name]) else "unclear", at, label, exc_text(e))
    try:
        bad = nonsense(v, ann, _readback(env, where, name), name)
        prob = bad or exercise(env)
        return record("silent_bad" if prob else "ok", at, label, prob or "")
    except Exception as e:
        return record("silent_bad", at, label, f"accepted, then {exc_text(e)}")
    finally:
        env.close()


# --------------------------------------------------------------------------- step / vector
def _rand_action(s: int, shape, dtype: str, fill: str, box: str):
    a = np.random.default_rng(s).uniform(-1, 1, shape)
    if a.size and fill != "normal":
        a.flat[0 if fill.endswith("1") else slice(None)] = {"nan": NAN, "nan1": NAN, "inf": INF, "-inf": -INF, "huge": 1e300, "tiny": 1e-300}[fill]
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        a = a.astype(dtype)
    return a.tolist() if box == "list" else tuple(a.tolist()) if box == "tuple" and a.ndim == 1 else a


def _step_values(kind: str) -> list:
    """Fresh odd actions, seeds and reset options."""
    return {"action": [None, "ab", {"v": 0}, object(), [[1], [2, 3]], [0.1, None], b"12", 0.5, np.array(0.5)],
            "seed": [None, 0, 1, 2**31, 2**70, np.int64(5), np.uint32(7), 1.5, -1, "3", True, False, np.True_, [1, 2], (1,), 2.0, NAN, INF,
                     -(2**70), b"1", {}, object(), np.array(3), np.array([1]), 1 + 0j, Fraction(3, 1)],
            "options": [None, {}, {"a": 1}, [], "x", 0, {"seed": 0}, {None: 1}, {1: 2}, ({},), True, {"options": {}}, np.array([]), set()],
            "num_envs": [1.5, 0, -1, "2", True, None, 2.0, np.int64(2), 10**6, 10**30, NAN, [2], 2],
            "max_episode_steps": [0, -1, 1.5, "10", None, 10**10, True, 5], "autoreset_mode": ["bogus", 1, None, "same_step"]}[kind]


def _gen_steps(rng, scale, vector: bool):
    """(kind, label, factory, B) cases of the step (``vector=False``) or vector target."""
    cases, dtypes = [], ["float64"] * 3 + ["float32", "float16", "int64", "uint8", "bool", "complex128", "object", "<U4"]
    for _ in range(max(1, round((150 if vector else 170) * scale))):
        B = int(rng.choice([1, 3])) if vector else None
        ok = (2,) if B is None else (B, 2)
        sh = [ok, ok, ok, (), (1,), (3,), ok[::-1], ok + (1,), (0,), (1,) + ok, (2, 2)][rng.integers(11)]
        dt, fill = str(rng.choice(dtypes)), str(rng.choice(["normal"] * 4 + ["nan", "nan1", "inf", "-inf", "huge", "tiny"]))
        box, s = str(rng.choice(["array"] * 3 + ["list", "tuple"])), int(rng.integers(2**31))
        cases.append(("action", f"{box} {dt} {sh} {fill}", lambda s=s, sh=sh, dt=dt, fill=fill, box=box: _rand_action(s, sh, dt, fill, box), B))
    for B in ([1, 3] if vector else [None]):
        for kind in ("action", "seed", "options"):
            cases += [(kind, show(v), lambda kind=kind, i=i: _step_values(kind)[i], B) for i, v in enumerate(_step_values(kind))]
        extra = [[0] * B, [None] * B, [-1] * B, [1.5] * B, ["1"] * B, [0] * (B + 1), list(range(B)), tuple(range(B))] if B else []
        cases += [("seed", show(v), lambda v=v: v, B) for v in extra]
        cases += [("before_reset", f"{f} {B}", lambda f=f, B=B: np.full((2,) if B is None else (B, 2), f), B) for f in (0.0, NAN)]
    for kind in ("num_envs", "max_episode_steps", "autoreset_mode") if vector else ():
        cases += [(kind, show(v), lambda kind=kind, i=i: _step_values(kind)[i], None) for i, v in enumerate(_step_values(kind))]
    return cases


def gen_step(rng, scale) -> list:
    return _gen_steps(rng, scale, False)


def gen_vector(rng, scale) -> list:
    return _gen_steps(rng, scale, True)


def _valid(kind: str, v, B) -> bool:
    def seed_ok(s):
        return s is None or (isinstance(s, numbers.Integral) and not isinstance(s, (bool, np.bool_)) and s >= 0)

    if kind == "action":
        try:
            a = np.asarray(v)
            return a.shape == ((2,) if B is None else (B, 2)) and a.dtype.kind in "iuf" and bool(np.isfinite(a.astype(float)).all())
        except (ValueError, TypeError):
            return False
    if kind == "seed":
        seq = B is not None and isinstance(v, (list, tuple, np.ndarray)) and np.ndim(v) == 1 and len(v) == B
        return seed_ok(v) or (seq and all(seed_ok(s) for s in v))
    if kind == "options":
        return v is None or (isinstance(v, dict) and not v)
    if kind in ("num_envs", "max_episode_steps"):
        return (kind == "max_episode_steps" and v is None) or (isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))
                                                               and 1 <= v <= (100_000 if kind == "num_envs" else 10**9))
    return kind == "autoreset_mode" and v in ("next_step", "same_step")


def _check_env(env, out, kind, v) -> str | None:
    obs = out[0]
    prob = bad_output(env.observation_space, obs, out[1] if len(out) == 5 else None, out[-1])
    if not prob and kind == "seed" and v is not None and not (np.ndim(v) and any(x is None for x in v)):
        snap = {k: np.array(x) for k, x in obs.items()}
        again = env.reset(seed=v)[0]
        prob = None if all(np.array_equal(snap[k], again[k]) for k in snap) else "the same seed gave another first observation"
    return prob


def run_steps(case, ctx):
    import gymnasium as gym

    kind, label, make, B = case
    v, at = make(), kind + ("" if B is None else f" [B={B}]")
    valid = _valid(kind, v, B) and kind != "before_reset"
    keys = {"action": ["action"], "before_reset": ["reset", "action"]}.get(kind, [kind])
    ctor = kind in ("num_envs", "max_episode_steps", "autoreset_mode")
    try:
        env = gym.make_vec(ENV_ID, vectorization_mode=VEC, **({"num_envs": 2} | {kind: v})) if ctor else (
            gym.make(ENV_ID) if B is None else gym.make_vec(ENV_ID, num_envs=B, vectorization_mode=VEC))
    except Exception as e:
        if not ctor:
            raise
        cat = "unclear" if valid else "clear" if clear_error(e, keys) else "unclear"
        return record(cat, at, label, ("valid input rejected: " if valid else "") + exc_text(e))
    try:
        if kind != "before_reset":
            out = env.reset(seed=0)
        try:
            if not ctor:
                out = env.step(v) if kind in ("action", "before_reset") else env.reset(**{kind: v})
        except Exception as e:
            if valid:
                return record("unclear", at, label, "valid input rejected: " + exc_text(e))
            broken = _recover(env, B)
            cat = "silent_bad" if broken else "clear" if clear_error(e, keys) else "unclear"
            return record(cat, at, label, exc_text(e) + (f"; then {broken}" if broken else ""))
        if not valid:
            back = f" (num_envs read back {env.num_envs!r})" if kind == "num_envs" else ""
            return record("silent_bad", at, label, f"invalid {kind} accepted{back}")
        prob = _check_env(env, out, kind, v)
        return record("silent_bad" if prob else "ok", at, label, prob or "")
    finally:
        env.close()


def _recover(env, B) -> str | None:
    """A valid reset + step after a rejected input: the problem, or None."""
    try:
        env.reset(seed=1)
        obs, r, _, _, info = env.step(np.zeros((2,) if B is None else (B, 2)))
        return bad_output(env.observation_space, obs, r, info)
    except Exception as e:
        return f"the env is broken: a valid reset+step raised {exc_text(e)}"


# --------------------------------------------------------------------------- options
def _option_classes():
    from vservo_gym.policies import AnalyticOptions, PlannerOptions
    from vservo_gym.vision.estimation import EstimatorOptions

    return {"EstimatorOptions": EstimatorOptions, "AnalyticOptions": AnalyticOptions, "PlannerOptions": PlannerOptions}


def gen_options(rng, scale):
    from dataclasses import fields

    return sample_fields(rng, [(c, f.name, f.type) for c, cls in _option_classes().items() for f in fields(cls)], max(1, round(1200 * scale)))


def _use_options(cname: str, o, ctx) -> str | None:
    """Run what the options configure; the first non-finite output, or None."""
    from vservo_gym.policies import AnalyticPolicy, VisibilityPlanner
    from vservo_gym.vision.estimation import estimate_motion

    if cname == "EstimatorOptions":
        r = np.random.default_rng(1)
        for N in (2, 4, 6):
            e = estimate_motion(r.normal(0, 0.2, (N, 2)), r.normal(0, 0.2, (N, 2)), options=o)
            if e.ok and not np.isfinite(np.r_[e.theta, e.t_scaled, e.depth_ratios, e.residual]).all():
                return f"status {e.status} with non-finite output for N={N}"
        return None
    env = ctx["env"]
    u = env.unwrapped
    analytic = cname == "AnalyticOptions"
    pol = AnalyticPolicy(dt=u.config.dt, action_space=u.action_space, options=o) if analytic else VisibilityPlanner.from_env(u, options=o)
    obs, _ = env.reset(seed=0)
    for t in range(8 if analytic else 4):
        a, _ = pol.predict(obs, episode_start=t == 0)
        if not np.isfinite(np.asarray(a, float)).all():
            return f"non-finite action {a!r} at step {t}"
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return None


def run_options(case, ctx):
    (cname, name, ann), k = case
    cls = _option_classes()[cname]
    v, label = case_value(k, getattr(cls(), name))
    at = f"{cname}.{name}"
    try:
        o = cls(**{name: v})
    except Exception as e:
        return record("clear" if clear_error(e, [name]) else "unclear", at, label, exc_text(e))
    try:
        prob = nonsense(v, ann, getattr(o, name), name) or _use_options(cname, o, ctx)
    except Exception as e:
        prob = f"accepted, then {exc_text(e)}"
    return record("silent_bad" if prob else "ok", at, label, prob or "")
