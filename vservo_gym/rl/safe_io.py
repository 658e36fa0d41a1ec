"""Reading agent files (SB3 zips, VecNormalize statistics, replay buffers) without running code from them.

A Stable-Baselines3 ``.zip`` stores the weights as ``torch`` state dicts (read with
``weights_only=True``) and a JSON ``data`` entry in which every object JSON cannot hold
(the policy class, the spaces, schedules, buffers of the last run) is a **cloudpickle**:
SB3's ``load`` would execute it.  :func:`load_model` never unpickles: it rebuilds each such
entry from what the caller knows (the env's spaces, the run's config, the agent's JSON
sidecar) or drops it where SB3 rebuilds it itself (per-run state), and refuses a file that
has any other pickled entry.  SB3 copies every key of ``data`` onto the model (and
calls ``gym.make`` on a stored ``env``), so it is given an in-memory copy of the zip holding only
the plain keys it saves, checked, and the algorithm's own torch entries; sizes are checked
before anything is unpacked (:mod:`vservo_gym.rl.safe_zip`).  ``trust=True`` falls back to
SB3's own loader (for files you made yourself and trust; the size checks still apply).  VecNormalize statistics are JSON (:func:`vecnormalize_state`),
replay buffers ``.npz`` without object arrays (:func:`save_replay_buffer`), YAML
``"dict(...)"`` strings are parsed by :func:`parse_literal` (no ``eval``), and shipped
files carry SHA-256 checksums (:func:`verify_checksum`).
"""
from __future__ import annotations

import ast
import hashlib
import io
import json
import math
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from vservo_gym.vision import checks
from vservo_gym.rl.safe_zip import UnsafeEntry, WrongAlgorithm, read_json, read_zip_data, sanitized_model_zip

__all__ = ["UnsafeFileError", "parse_literal", "read_zip_data", "load_model", "vecnormalize_state", "vecnormalize_from_state",
           "save_replay_buffer", "load_replay_buffer", "sha256", "write_checksums", "verify_checksum", "CHECKSUMS"]

CHECKSUMS = "SHA256SUMS"  # `sha256sum -c SHA256SUMS` format
#: pickled per-run state that SB3 rebuilds when it is None (`_setup_learn`)
_RUN_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer")
#: where MirrorPolicy was defined when an agent was saved (its pickled class names the module)
MIRROR_POLICY_MODULES = ("vservo_gym.rl.sb3", "baselines.common")
_ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus", "Identity", "Mish")


class UnsafeFileError(ValueError):
    """A file would need code execution (an unpickle) to load; pass ``trust=True`` to allow it."""


# --------------------------------------------------------------------------- YAML literals
def parse_literal(value: Any) -> Any:
    """The RL Zoo's ``"dict(...)"`` strings as Python values, parsed, never evaluated.

    Allowed: numbers, strings, booleans, None, lists, tuples, ``{...}``, ``dict(k=v, ...)``
    and ``torch.nn`` activations (``nn.ReLU``...).  Anything else (a call, a name, an
    attribute chain) raises ``ValueError``.  Other values are returned unchanged.

    >>> parse_literal("dict(net_arch=dict(pi=[64, 64], vf=[64]), log_std_init=-0.5)")
    {'net_arch': {'pi': [64, 64], 'vf': [64]}, 'log_std_init': -0.5}
    >>> parse_literal("dict(x=().__class__.__base__.__subclasses__())")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: 'dict(x=().__class__.__base__.__subclasses__())': Call is not allowed in a config literal ...
    """
    if not (isinstance(value, str) and value.strip().startswith("dict(")):
        return value
    try:
        tree = ast.parse(value.strip(), mode="eval")
        return _literal_node(tree.body, value)
    except SyntaxError as exc:
        raise ValueError(f"{value[:200]!r} is not a valid dict(...) literal: {exc.msg[:200]}") from None
    except (RecursionError, MemoryError):
        raise ValueError(f"{value[:200]!r}: the dict(...) literal is nested too deeply") from None


def _unique(pairs: list[tuple[Any, Any]], src: str) -> dict[Any, Any]:
    out: dict[Any, Any] = {}
    for k, v in pairs:
        if k in out:  # Python keeps the last one silently; a config with two values is a mistake
            raise ValueError(f"{src[:200]!r}: key {k!r} is given twice in a config literal")
        out[k] = v
    return out


def _number(value: Any, src: str) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{src[:200]!r}: {value} is not a finite number (a literal such as 1e999 overflows)")
    return value


def _literal_node(node: ast.AST, src: str) -> Any:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
        return _number(node.value, src)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)) and isinstance(node.operand, ast.Constant) \
            and isinstance(node.operand.value, (int, float)) and not isinstance(node.operand.value, bool):
        return _number(-node.operand.value if isinstance(node.op, ast.USub) else node.operand.value, src)
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_literal_node(e, src) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict) and all(k is not None for k in node.keys):
        return _unique([(_literal_node(k, src), _literal_node(v, src)) for k, v in zip(node.keys, node.values)], src)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args \
            and all(k.arg is not None for k in node.keywords):
        return _unique([(k.arg, _literal_node(k.value, src)) for k in node.keywords], src)
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn" and node.attr in _ACTIVATIONS:
        import torch.nn as nn

        return getattr(nn, node.attr)
    raise ValueError(f"{src[:200]!r}: {type(node).__name__} is not allowed in a config literal "
                     "(numbers, strings, booleans, None, lists, tuples, dicts, dict(...), nn.<activation>)")


def jsonable_policy_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``policy_kwargs`` with activation classes as ``"nn.Name"`` (for a JSON sidecar)."""
    return {k: (f"nn.{v.__name__}" if isinstance(v, type) else v) for k, v in (kwargs or {}).items()}


def policy_kwargs_from_json(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`jsonable_policy_kwargs`."""
    out = {}
    for k, v in (kwargs or {}).items():
        if isinstance(v, str) and v.startswith("nn."):
            if v[3:] not in _ACTIVATIONS:
                raise ValueError(f"policy_kwargs[{k!r}] = {v!r}: not a known activation {_ACTIVATIONS}")
            import torch.nn as nn

            v = getattr(nn, v[3:])
        out[k] = v
    return out


# --------------------------------------------------------------------------- SB3 zips
def _pickled(data: dict[str, Any]) -> list[str]:
    return [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]


def saved_shape(data: dict[str, Any], key: str) -> tuple[int, ...] | None:
    """The shape SB3 wrote beside a pickled Box space (its readable ``_shape`` field)."""
    raw = data.get(key, {}).get("_shape") if isinstance(data.get(key), dict) else None
    try:
        return tuple(int(x) for x in (json.loads(raw) if isinstance(raw, str) else raw)) if raw else None
    except (ValueError, TypeError):
        return None


def _constant(entry: dict[str, Any]) -> float | None:
    m = re.search(r"ConstantSchedule\(val=([-+0-9.eE]+)\)", str(entry.get("value_schedule", "")))
    return float(m.group(1)) if m else None


def _policy_class(cls: type, entry: dict[str, Any], obs_space: Any) -> type:
    """The policy class named by the readable ``__module__`` of a pickled class entry."""
    import gymnasium as gym

    module = str(entry.get("__module__", ""))
    if module in MIRROR_POLICY_MODULES:
        from vservo_gym.rl.sb3 import MirrorPolicy

        return MirrorPolicy
    if module.startswith("stable_baselines3."):
        return cls.policy_aliases["MultiInputPolicy" if isinstance(obs_space, gym.spaces.Dict) else "MlpPolicy"]
    raise UnsafeFileError(f"policy class from module {module!r} is not one this loader knows; load with trust=True if you trust the file")


def load_model(cls: type, path: str | Path, *, env: Any = None, observation_space: Any = None, action_space: Any = None,
               rebuild: dict[str, Any] | None = None, trust: bool = False, device: str = "cpu") -> Any:
    """Load an SB3 model of class ``cls`` from ``path`` without unpickling anything.

    :param env: the env to attach (its spaces replace the pickled ones; they must match).
    :param observation_space: the spaces when there is no env (else read from ``env``).
    :param rebuild: values for other pickled entries (``policy_class``, ``policy_kwargs``,
        ``learning_rate``, ``clip_range``, ``train_freq``, ``replay_buffer_class``,
        ``action_noise``, ...); per-run state is dropped and rebuilt by SB3.
    :param trust: use SB3's own ``load``, which unpickles (only for files you trust).
    :raises UnsafeFileError: a pickled entry that cannot be rebuilt safely.
    :raises ValueError: the file is not an SB3 zip, or does not load as a ``cls`` model.
    """
    if trust:  # the code in the file is trusted, its size is still checked
        read_zip_data(path)
        return cls.load(str(path), env=env, device=device)
    import gymnasium as gym
    import inspect

    data = read_zip_data(path)
    rebuild = dict(rebuild or {})
    obs_space = observation_space if observation_space is not None else getattr(env, "observation_space", None)
    act_space = action_space if action_space is not None else getattr(env, "action_space", None)
    custom: dict[str, Any] = {}
    defaults = inspect.signature(cls.__init__).parameters
    for key in _pickled(data):
        entry = data[key]
        if key in rebuild:
            custom[key] = rebuild[key]
        elif key in _RUN_STATE or key == "lr_schedule":  # lr_schedule is rebuilt from learning_rate by _setup_model
            custom[key] = None
        elif key in ("observation_space", "action_space"):
            space = obs_space if key == "observation_space" else act_space
            if space is None:
                shape = saved_shape(data, key)
                if shape is None:
                    raise UnsafeFileError(f"{path}: give {key} (its pickled value is not read)")
                lim = (-np.inf, np.inf) if key == "observation_space" else (-1.0, 1.0)
                space = gym.spaces.Box(*lim, shape=shape, dtype=np.float32)
            custom[key] = space
        elif key == "policy_class":
            try:
                custom[key] = _policy_class(cls, entry, obs_space if obs_space is not None else custom.get("observation_space"))
            except UnsafeFileError as exc:
                raise UnsafeFileError(f"{path}: {exc}") from None
        elif key in ("clip_range", "learning_rate") and _constant(entry) is not None:
            custom[key] = _constant(entry)
        elif key in ("rollout_buffer_class", "replay_buffer_class", "action_noise"):
            custom[key] = None  # SB3's default buffer; HER runs pass theirs in `rebuild`
        elif key == "train_freq" and key in defaults:
            custom[key] = defaults[key].default
        else:
            raise UnsafeFileError(f"{path}: entry {key!r} is a pickle this loader does not run; "
                                  "load with trust=True only if you trust the file")
    try:  # SB3 reads a copy with only the checked keys and entries (it acts on every key of `data`)
        clean = sanitized_model_zip(cls, path, data, _pickled(data))
    except WrongAlgorithm as exc:
        raise ValueError(f"{path} does not load as a {cls.__name__} model ({exc})") from None
    except UnsafeEntry as exc:
        raise UnsafeFileError(f"{exc}; load with trust=True only if you trust the file") from None
    try:
        return cls.load(clean, env=env, device=device, custom_objects=custom)
    except (RuntimeError, KeyError, AssertionError, AttributeError, TypeError, ValueError, zipfile.BadZipFile, EOFError,
            pickle.UnpicklingError) as exc:  # weights_only=True refuses a pickle in a .pth entry
        if isinstance(exc, UnsafeFileError):
            raise
        raise ValueError(f"{path} does not load as a {cls.__name__} model ({type(exc).__name__}: {str(exc)[:300]})") from None


# --------------------------------------------------------------------------- VecNormalize
def _rms_state(rms: Any) -> Any:
    if isinstance(rms, dict):
        return {k: _rms_state(v) for k, v in rms.items()}
    return {"mean": np.asarray(rms.mean).tolist(), "var": np.asarray(rms.var).tolist(), "count": float(rms.count)}


def _set_rms(rms: Any, state: Any, what: str) -> None:
    if isinstance(rms, dict):
        if not isinstance(state, dict) or set(rms) != set(state):
            raise ValueError(f"{what}: keys {sorted(state) if isinstance(state, dict) else state!r} do not match the env's {sorted(rms)}")
        for k in rms:
            _set_rms(rms[k], state[k], f"{what}[{k}]")
        return
    if not isinstance(state, dict) or not {"mean", "var", "count"} <= set(state):
        raise ValueError(f"{what}: must hold mean, var and count")
    mean, var = (checks.real_array(state[k], f"{what}.{k}", (None,) * np.ndim(getattr(rms, k)), -np.inf, np.inf) for k in ("mean", "var"))
    if mean.shape != np.shape(rms.mean) or var.shape != np.shape(rms.var):
        raise ValueError(f"{what}: shape {mean.shape} does not match the env's {np.shape(rms.mean)}")
    if not (var >= 0).all():
        raise ValueError(f"{what}.var must be >= 0, got {var.min():g}")
    # count > 0: SB3 divides by the summed counts when it updates the statistics
    rms.mean, rms.var, rms.count = mean, var, checks.real(state["count"], f"{what}.count", 0, np.inf, low_open=True)


def _vecnormalize_settings(state: Any) -> dict[str, Any]:
    """The VecNormalize constructor arguments of ``state``, each checked (a NaN clip or
    gamma, or epsilon <= 0, gives NaN observations)."""
    if not isinstance(state, dict):
        raise TypeError(f"must be a JSON object, got {type(state).__name__}")
    keys = state.get("norm_obs_keys")
    if keys is not None and not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
        raise TypeError(f"norm_obs_keys must be None or a list of str, got {keys!r:.80}")
    return {"norm_obs": checks.boolean(state["norm_obs"], "norm_obs"), "norm_reward": checks.boolean(state["norm_reward"], "norm_reward"),
            "clip_obs": checks.real(state["clip_obs"], "clip_obs", 0, np.inf, low_open=True),
            "clip_reward": checks.real(state["clip_reward"], "clip_reward", 0, np.inf, low_open=True),
            "gamma": checks.real(state["gamma"], "gamma", 0, 1, low_open=True),
            "epsilon": checks.real(state["epsilon"], "epsilon", 0, 1, low_open=True), "norm_obs_keys": keys}


def vecnormalize_state(vn: Any) -> dict[str, Any]:
    """A ``VecNormalize``'s statistics and settings as a JSON-able dict (no pickle)."""
    return {"norm_obs": bool(vn.norm_obs), "norm_reward": bool(vn.norm_reward), "clip_obs": float(vn.clip_obs),
            "clip_reward": float(vn.clip_reward), "gamma": float(vn.gamma), "epsilon": float(vn.epsilon),
            "norm_obs_keys": getattr(vn, "norm_obs_keys", None), "obs_rms": _rms_state(vn.obs_rms) if vn.norm_obs else None,
            "ret_rms": _rms_state(vn.ret_rms)}


def vecnormalize_from_state(venv: Any, state: dict[str, Any], training: bool = True) -> Any:
    """A ``VecNormalize`` around ``venv`` with the statistics of :func:`vecnormalize_state`;
    ``ValueError`` naming the field for a missing, mistyped, non-finite or out-of-range one."""
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        settings = _vecnormalize_settings(state)
        vn = VecNormalize(venv, training=training, **settings)
        if settings["norm_obs"]:
            _set_rms(vn.obs_rms, state["obs_rms"], "obs_rms")
        _set_rms(vn.ret_rms, state["ret_rms"], "ret_rms")
    except KeyError as exc:
        raise ValueError(f"VecNormalize state is incomplete: it lacks {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"VecNormalize state: {exc}") from None
    return vn


# --------------------------------------------------------------------------- replay buffers
def save_replay_buffer(buffer: Any) -> bytes:
    """The arrays and counters of an SB3 replay buffer (also Dict and HER buffers) as
    ``.npz`` bytes; HER's per-transition ``infos`` dicts go as JSON, not as objects."""
    arrays: dict[str, np.ndarray] = {}
    for name, value in vars(buffer).items():
        if isinstance(value, np.ndarray) and value.dtype != object:
            arrays[name] = value
        elif isinstance(value, dict) and value and all(isinstance(v, np.ndarray) for v in value.values()):
            arrays.update({f"{name}/{k}": v for k, v in value.items()})
        elif isinstance(value, (bool, int, np.integer)) and name in ("pos", "full", "_current_ep_start"):
            arrays[name] = np.asarray(value)
    infos = getattr(buffer, "infos", None)
    if isinstance(infos, np.ndarray) and infos.dtype == object:
        arrays["infos_json"] = np.frombuffer(json.dumps(infos.tolist(), default=_json_default).encode(), np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _buffer_counter(buffer: Any, name: str, value: np.ndarray, path: str | Path) -> Any:
    """``pos``/``_current_ep_start`` as an int in ``[0, buffer_size)``, ``full`` as a bool."""
    size = int(getattr(buffer, "buffer_size", 0))
    x = value.item()
    if name == "full":
        if value.dtype != np.bool_:
            raise ValueError(f"{path}: full must be a bool, got {value.dtype} {x!r}")
        return bool(x)
    if value.dtype.kind not in "iu" or not 0 <= x < size:
        raise ValueError(f"{path}: {name} must be an int in [0, {size}) (the buffer's size), got {value.dtype} {x!r}")
    return int(x)


def load_replay_buffer(buffer: Any, path: str | Path) -> None:
    """Fill ``buffer`` (freshly built by the model) in place from :func:`save_replay_buffer`'s
    file; ``ValueError`` when a name, a shape, a type or a value (NaN, a counter out of
    range) does not fit -- checked for every entry before the buffer is touched."""
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a readable replay buffer ({exc})") from None
    updates: list[tuple[str, Any]] = []
    for key, value in stored.items():
        if key == "infos_json":
            infos = read_json(value.tobytes(), f"{path}: infos_json")
            arr = np.empty(np.shape(buffer.infos), dtype=object)
            flat = np.asarray(infos, dtype=object).reshape(-1) if arr.size else []
            if len(flat) != arr.size:
                raise ValueError(f"{path}: infos_json holds {len(flat)} entries, the buffer {arr.size}")
            for i, item in enumerate(flat):
                arr.flat[i] = item
            updates.append(("infos", arr))
            continue
        name, _, sub = key.partition("/")
        current = getattr(buffer, name, None)
        target = current[sub] if sub and isinstance(current, dict) else current
        if name in ("pos", "full", "_current_ep_start") and not sub and value.ndim == 0:
            updates.append((name, _buffer_counter(buffer, name, value, path)))
            continue
        if not isinstance(target, np.ndarray) or target.shape != value.shape:
            raise ValueError(f"{path}: {key} of shape {value.shape} does not fit the model's buffer "
                             f"({None if not isinstance(target, np.ndarray) else target.shape})")
        if value.dtype.kind not in "biuf" or (value.dtype.kind == "b") != (target.dtype.kind == "b"):
            raise ValueError(f"{path}: {key} is {value.dtype}, the model's buffer {target.dtype}")
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            raise ValueError(f"{path}: {key} holds {int((~np.isfinite(value)).sum())} non-finite values (NaN or inf)")
        updates.append((key, value))
    for key, value in updates:  # all checked: now fill the buffer
        name, _, sub = key.partition("/")
        current = getattr(buffer, name, None)
        if isinstance(value, np.ndarray) and value.dtype != object:
            (current[sub] if sub else current)[...] = value
        else:
            setattr(buffer, name, value)


# --------------------------------------------------------------------------- checksums
def sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


_SUM_LINE = re.compile(r"(?P<hex>[0-9a-fA-F]{64}) [ *](?P<name>.+)")  # `sha256sum` text (two spaces) and binary (" *") lines
_SUM_TAG = re.compile(r"SHA256 \((?P<name>.+)\) ?= ?(?P<hex>[0-9a-fA-F]{64})")  # `sha256sum --tag` (BSD) lines


def read_checksums(folder: str | Path) -> dict[str, str]:
    """``{file name: sha256 (lower case)}`` from ``folder/SHA256SUMS`` (empty when there is
    none), in the formats ``sha256sum`` writes and ``sha256sum -c`` reads: ``<hex>  name``,
    ``<hex> *name``, ``SHA256 (name) = <hex>``, hex in either case, ``\\``-escaped names;
    ``ValueError`` naming the line for anything else."""
    p = Path(folder) / CHECKSUMS
    if not p.is_file():
        return {}
    out = {}
    for i, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if not line.strip():
            continue
        escaped = line.startswith("\\")  # sha256sum marks names holding "\\" or a newline so
        m = _SUM_LINE.fullmatch(line[escaped:]) or _SUM_TAG.fullmatch(line[escaped:])
        if m is None:
            raise ValueError(f"{p}, line {i}: {line[:80]!r} is not a checksum line ('<64 hex digits>  name' or '<hex> *name')")
        name = re.sub(r"\\(.)", lambda e: {"n": "\n", "r": "\r"}.get(e[1], e[1]), m["name"]) if escaped else m["name"]
        out[name] = m["hex"].lower()
    return out


def write_checksums(folder: str | Path, names: list[str] | None = None) -> Path:
    """(Re)write ``folder/SHA256SUMS`` for ``names`` (default: every agent file there)."""
    from vservo_gym.tools.atomic import write_text

    folder = Path(folder)
    names = sorted(names if names is not None else (p.name for p in folder.iterdir() if p.suffix in (".zip", ".json", ".pt")))
    return write_text(folder / CHECKSUMS, "".join(f"{sha256(folder / n)}  {n}\n" for n in names))


def verify_checksum(path: str | Path, required: bool = False) -> bool:
    """Check ``path`` against the ``SHA256SUMS`` of its folder.  ``ValueError`` on a
    mismatch, or when ``required`` and the file is not listed; ``False`` when unlisted."""
    path = Path(path)
    sums = read_checksums(path.parent)
    if path.name not in sums:
        if required:
            raise ValueError(f"{path} is not listed in {path.parent / CHECKSUMS}; a shipped agent must be")
        return False
    if sha256(path) != sums[path.name]:
        raise ValueError(f"{path} does not match its checksum in {path.parent / CHECKSUMS}: the file is corrupted or was changed")
    return True
