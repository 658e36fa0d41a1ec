"""Targets accepted at ``gym.make`` that may fail later: ``frontend`` (``observation="frontend"`` with adversarial
``n_features`` and ``image_options.colours`` palettes) and ``spec`` (marginal :class:`~vservo_gym.sim.scenes.RandomSceneSpec`
ranges, reset on many seeds).  A config that ``make`` accepts and a later ``reset`` or ``step`` refuses is silent bad (a
training run would crash mid-way); one refused at ``make`` is a clear error when the message names the keyword."""
from __future__ import annotations

import numpy as np

from .harness import ENV_ID, clear_error, exc_text, exercise, record

_DEFAULT = ((234, 22, 128), (189, 189, 6), (22, 234, 128), (67, 67, 250))
_PALETTES = {"default": _DEFAULT, "grey": ((128, 128, 128), (234, 22, 128), (22, 234, 128), (67, 67, 250)),
             "duplicate": ((234, 22, 128), (234, 22, 128), (22, 234, 128), (67, 67, 250)),
             "too similar": ((234, 22, 128), (230, 26, 128), (22, 234, 128), (67, 67, 250)),
             "white": ((255, 255, 255), (234, 22, 128), (22, 234, 128), (67, 67, 250)),
             "black": ((0, 0, 0), (234, 22, 128), (22, 234, 128), (67, 67, 250)),
             "one colour": ((234, 22, 128),), "two colours": ((234, 22, 128), (22, 234, 128)),
             "near grey": ((140, 128, 128), (234, 22, 128), (22, 234, 128), (67, 67, 250)),
             "background level": ((128, 128, 128),) * 4}
_VALID_PALETTES = ("default",)


def gen_frontend(rng, scale) -> list:
    """(observation mode, n_features, palette name) cases; the scene is ``random`` (``n_features`` applies)."""
    cases = [(mode, n, "default") for mode in ("frontend", "image+frontend") for n in (2, 3, 4, 5, 6, 8)]
    cases += [("frontend", n, p) for p in _PALETTES if p != "default" for n in (2, 4)]
    return cases if scale >= 1 else [cases[i] for i in np.sort(rng.permutation(len(cases))[:max(4, round(len(cases) * scale))])]


def run_frontend(case, ctx):
    import gymnasium as gym

    from vservo_gym.vision.pixels import ImageOptions

    mode, n, pal = case
    label, at = f"observation={mode!r}, n_features={n}, palette {pal}", f"frontend.{'palette' if pal != 'default' else 'n_features'}"
    colours = _PALETTES[pal]
    # a palette may serve n features when it has n distinct colours (colours cycle); only the default one is known good
    valid = pal in _VALID_PALETTES and n <= len(colours)
    kw = {"scene": "random", "n_features": n, "observation": mode}
    try:
        env = gym.make(ENV_ID, **kw, **({} if pal == "default" else {"image_options": ImageOptions(colours=colours)}))
    except Exception as e:
        if valid:
            return record("unclear", at, label, "valid config rejected: " + exc_text(e))
        return record("clear" if clear_error(e, ["n_features", "colours", "image_options", "palette"]) else "unclear", at, label, exc_text(e))
    try:
        prob = exercise(env, 5)
    except Exception as e:
        prob = f"accepted at make, then {exc_text(e)}"
    finally:
        env.close()
    return record("silent_bad" if prob else "ok", at, label, prob or "reset and 5 steps fine")


# --------------------------------------------------------------------------- spec
_SPECS = [{"y_range": (1.0, 2.0)}, {"y_range": (-2.0, -1.0)}, {"y_range": (0.8, 1.2)}, {"z_range": (0.5, 0.6), "min_abs_height": 0.5},
          {"x_range": (0.3, 0.6)}, {"x_range": (8.0, 9.0)}, {"start_x": (-6.0, -5.0)}, {"start_h": (0.9, 1.2)}, {"start_h": (-1.2, -0.9)},
          {"start_y": (1.0, 1.5)}, {"y_range": (1.0, 2.0), "max_tries": 5}, {"start_x": (0.4, 0.5), "start_h": (0.3, 0.4)},
          {"y_range": (-0.6, 0.6)}, {}]


def gen_spec(rng, scale) -> list:
    """Fixed marginal specs, then random boxes (a narrow y band shifted off-axis, a start heading band)."""
    cases = [("fixed", i) for i in range(len(_SPECS))]
    for _ in range(max(1, round(16 * scale))):
        lo = float(rng.uniform(-1.6, 1.4))
        cases.append(("random", {"y_range": (round(lo, 2), round(lo + float(rng.uniform(0.05, 0.6)), 2)),
                                 "start_h": tuple(sorted(np.round(rng.uniform(-0.8, 0.8, 2), 2).tolist()))}))
    return cases


def run_spec(case, ctx):
    import gymnasium as gym

    from vservo_gym.sim.scenes import RandomSceneSpec

    kw = _SPECS[case[1]] if case[0] == "fixed" else case[1]
    label, at, n = ", ".join(f"{k}={v}" for k, v in kw.items()) or "default", f"spec.{'+'.join(kw) or 'default'}", 50
    try:
        env = gym.make(ENV_ID, scene="random", random_spec=RandomSceneSpec(**kw))
    except Exception as e:
        return record("clear" if clear_error(e, list(kw) + ["random_spec", "random scene"]) else "unclear", at, label, exc_text(e))
    failed, first = 0, ""
    try:
        for s in range(n):
            try:
                env.reset(seed=s)
            except Exception as e:
                failed += 1
                first = first or f"seed {s}: {exc_text(e)[:140]}"
        prob = exercise(env, 5) if not failed else None
    finally:
        env.close()
    if failed:
        return record("silent_bad", at, label, f"accepted at make, then reset failed on {failed} of {n} seeds ({first})")
    return record("silent_bad" if prob else "ok", at, label, prob or f"reset fine on {n} seeds")
