"""The in-memory state of a training run that a model zip does not hold, as ``.npz`` (no pickle).

A checkpoint taken where the learn loop is between two rollouts (after ``train()``) and this
state make a resumed run continue bit-identically: the training env's state (every array,
number and random generator of the objects in its wrapper chain: the vector env's simulator
state and per-env generators, the agent inputs, VecMonitor's episode counters,
VecNormalize's statistics and discounted returns), the model's per-run state (``_last_obs``,
``_last_episode_starts``, ``_last_original_obs``, the episode-info buffers, counters), the
random generators (torch, numpy, Python, the action space's) and the logger's values not yet
dumped (``train/*`` of the last update go into the next ``progress.csv`` row).

Values are encoded with their types (a ``float32`` stays a ``float32``: its CSV text differs
from a ``float``'s); arrays go to the ``.npz``, the rest to a JSON entry ``meta``.  Objects
are walked by their ``__dict__`` (classes of this project, SB3's vector envs and Gymnasium's
wrappers; not enums or spaces); dataclasses (configs that domain randomization or a
curriculum replace) are encoded by their fields and rebuilt from the fresh env's instance of
the same class (no class is looked up by a name from the file).  An attribute that cannot be
encoded (a callable, a space) is not state that changes during training: the resumed run
builds it as the uninterrupted one did.
"""
from __future__ import annotations

import dataclasses
import enum
import io
import json
import random
from collections import deque
from typing import Any, Iterator

import numpy as np

__all__ = ["capture", "restore", "run_logger"]

_WALK = ("vservo_gym.", "baselines.", "stable_baselines3.common.vec_env", "stable_baselines3.common.running_mean_std",
         "gymnasium.")
#: the model's per-run state that SB3 keeps out of the zip or pickles into it
_MODEL_ATTRS = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer",
                "num_timesteps", "_episode_num", "_n_updates", "_n_calls")

_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")  # numpy's; a file names one, nothing else is called


class _Skip(Exception):
    """A value that is not run state (see the module docstring)."""


def _enc(v: Any, arrays: dict[str, np.ndarray], key: str) -> Any:
    if v is None or isinstance(v, (bool, str)) or type(v) in (int, float):
        return v
    if isinstance(v, np.ndarray):
        if v.dtype == object:
            raise _Skip
        arrays[key] = v
        return {"@a": key}
    if isinstance(v, np.generic) and not isinstance(v, np.object_):
        return {"@n": v.dtype.str, "v": v.item()}
    if isinstance(v, np.random.Generator):
        return {"@g": v.bit_generator.state}
    if isinstance(v, deque):
        return {"@q": [_enc(x, arrays, f"{key}[{i}]") for i, x in enumerate(v)], "maxlen": v.maxlen}
    if isinstance(v, (list, tuple)):
        return {"@l" if isinstance(v, list) else "@t": [_enc(x, arrays, f"{key}[{i}]") for i, x in enumerate(v)]}
    if isinstance(v, dict) and all(isinstance(k, str) for k in v):
        return {"@d": {k: _enc(x, arrays, f"{key}[{k}]") for k, x in v.items()}}
    if dataclasses.is_dataclass(v) and not isinstance(v, type) and all(f.init for f in dataclasses.fields(v)):
        # a config drawn or changed during training (domain randomization, curricula): its fields, by value
        return {"@c": type(v).__qualname__, "f": {f.name: _enc(getattr(v, f.name), arrays, f"{key}.{f.name}") for f in dataclasses.fields(v)}}
    raise _Skip


def _dec(e: Any, arrays: dict[str, np.ndarray], cur: Any = None) -> Any:
    """The decoded value; arrays, lists, dicts and generators are restored *into* ``cur``
    where it fits (other objects may share them, e.g. a vector env's info masks)."""
    if not isinstance(e, dict):
        return e
    if "@a" in e:
        a = arrays[e["@a"]]
        if isinstance(cur, np.ndarray) and cur.shape == a.shape and cur.dtype == a.dtype and cur.flags.writeable:
            cur[...] = a
            return cur
        return a.copy()
    if "@n" in e:
        return np.dtype(e["@n"]).type(e["v"])
    if "@g" in e:
        name = e["@g"]["bit_generator"]
        if name not in _BIT_GENERATORS:
            raise ValueError(f"run state: bit generator {name!r} is not one of {_BIT_GENERATORS}")
        g = cur if isinstance(cur, np.random.Generator) and type(cur.bit_generator).__name__ == name else \
            np.random.Generator(getattr(np.random, name)())
        g.bit_generator.state = e["@g"]
        return g
    if "@q" in e:
        return deque((_dec(x, arrays) for x in e["@q"]), maxlen=e["maxlen"])
    if "@l" in e or "@t" in e:
        items = e.get("@l", e.get("@t"))
        same = isinstance(cur, (list, tuple)) and len(cur) == len(items)
        out = [_dec(x, arrays, cur[i] if same else None) for i, x in enumerate(items)]
        if "@t" in e:
            return tuple(out)
        if isinstance(cur, list):
            cur[:] = out
            return cur
        return out
    if "@d" in e:
        d = cur if isinstance(cur, dict) else {}
        for k in [k for k in d if k not in e["@d"]]:
            del d[k]
        for k, x in e["@d"].items():
            d[k] = _dec(x, arrays, d.get(k))
        return d
    if "@c" in e:  # rebuilt from the fresh object of the same class, never from a class name in the file
        if not (dataclasses.is_dataclass(cur) and type(cur).__qualname__ == e["@c"]):
            raise ValueError(f"run state: a {e['@c']} where the env holds {type(cur).__name__}")
        new = dataclasses.replace(cur, **{k: _dec(x, arrays, getattr(cur, k)) for k, x in e["f"].items()})
        try:
            same = bool(new == cur)
        except (ValueError, TypeError):  # array fields
            same = False
        return cur if same else new
    raise ValueError(f"run state: unknown entry {sorted(e)[:3]}")


def _walkable(v: Any) -> bool:
    return (hasattr(v, "__dict__") and not isinstance(v, (type, enum.Enum)) and type(v).__module__.startswith(_WALK)
            and not dataclasses.is_dataclass(v) and not type(v).__module__.startswith("gymnasium.spaces"))


def _objects(root: Any, path: str = "env", seen: set[int] | None = None) -> Iterator[tuple[str, Any]]:
    """``(path, object)`` of ``root`` and the objects it holds, in a fixed order, each once."""
    seen = set() if seen is None else seen
    if id(root) in seen:
        return
    seen.add(id(root))
    yield path, root
    for k, v in vars(root).items():
        if _walkable(v):
            yield from _objects(v, f"{path}.{k}", seen)
        elif isinstance(v, (list, tuple)) and v and all(_walkable(x) for x in v):
            for i, x in enumerate(v):
                yield from _objects(x, f"{path}.{k}[{i}]", seen)


def _encode_attrs(obj: Any, names: Any, arrays: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
    out = {}
    for k in names:
        if k not in vars(obj) or _walkable(vars(obj)[k]):
            continue
        try:
            out[k] = _enc(vars(obj)[k], arrays, f"{prefix}.{k}")
        except _Skip:
            continue
    return out


def _decode_attrs(obj: Any, state: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    for k, e in state.items():  # an attribute the fresh object lacks is one set at a reset (VecNormalize.old_obs)
        vars(obj)[k] = _dec(e, arrays, vars(obj).get(k))


def capture(model: Any) -> bytes:
    """The run state of ``model`` (its env, counters, generators, logger) as ``.npz`` bytes."""
    import torch as th

    arrays: dict[str, np.ndarray] = {}
    env = {p: _encode_attrs(o, list(vars(o)), arrays, p) for p, o in _objects(model.env)}
    np_state = np.random.get_state()
    arrays["rng.numpy"], arrays["rng.torch"] = np_state[1], th.get_rng_state().numpy()
    space_rng = getattr(model.action_space, "_np_random", None)
    lg = model.logger
    meta = {
        "env": env, "model": _encode_attrs(model, _MODEL_ATTRS, arrays, "model"),
        "rng": {"numpy": [np_state[0], *np_state[2:]], "python": _enc(random.getstate(), arrays, "rng.python"),
                "action_space": None if space_rng is None else space_rng.bit_generator.state},
        "logger": {k: _enc(dict(getattr(lg, k)), arrays, f"logger.{k}") for k in ("name_to_value", "name_to_count", "name_to_excluded")},
    }
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    return buf.getvalue()


def restore(model: Any, data: bytes, what: str = "run state") -> None:
    """Put :func:`capture`'s state back into a freshly loaded ``model`` (its env attached and
    its logger set); ``ValueError`` naming ``what`` when the file does not fit the model."""
    import torch as th

    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
        saved_n, n = meta["env"]["env"].get("num_envs"), model.env.num_envs
        if saved_n != n:
            raise ValueError(f"it was saved with {saved_n} training envs, this run has {n} (n_envs / --n-envs must stay the same)")
        fresh = dict(_objects(model.env))
        if set(fresh) != set(meta["env"]):
            raise ValueError(f"its env objects {sorted(set(meta['env']) ^ set(fresh))[:4]} do not match the training env's")
        for path, obj in fresh.items():
            _decode_attrs(obj, meta["env"][path], arrays)
        _decode_attrs(model, meta["model"], arrays)
        rng = meta["rng"]
        np.random.set_state((rng["numpy"][0], arrays["rng.numpy"], *rng["numpy"][1:]))
        th.set_rng_state(th.from_numpy(arrays["rng.torch"].copy()))
        py = _dec(rng["python"], arrays)
        random.setstate((py[0], tuple(py[1]), py[2]))
        if rng["action_space"] is not None:
            model.action_space.np_random.bit_generator.state = rng["action_space"]
        for k, e in meta["logger"].items():
            getattr(model.logger, k).clear()
            getattr(model.logger, k).update(_dec(e, arrays))
    except (KeyError, TypeError, AttributeError, json.JSONDecodeError, OSError) as exc:
        raise ValueError(f"{what}: not a run state of this model ({type(exc).__name__}: {exc})") from None
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None


def run_logger(folder: str, formats: list, model: Any):
    """SB3's ``Logger`` whose ``time/iterations`` count on from the rollouts ``model`` has
    done (on-policy ``learn`` counts them from 1 in each call; a resumed run's rows must
    read as one run's; a PPO/A2C rollout is ``n_steps * n_envs`` env steps)."""
    from stable_baselines3.common.logger import Logger

    done = model.num_timesteps // (model.n_steps * model.n_envs) if hasattr(model, "n_steps") else 0

    class RunLogger(Logger):
        def record(self, key: str, value: Any, exclude: Any = None) -> None:
            super().record(key, value + done if key == "time/iterations" else value, exclude)

    return RunLogger(folder, formats)
