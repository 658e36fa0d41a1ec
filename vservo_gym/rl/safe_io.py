"""Reading agent files (SB3 zips, VecNormalize statistics, replay buffers) without running code from them.

A Stable-Baselines3 ``.zip`` stores the weights as ``torch`` state dicts (read with
``weights_only=True``) and a JSON ``data`` entry in which every object JSON cannot hold
(the policy class, the spaces, schedules, buffers of the last run) is a **cloudpickle**:
SB3's ``load`` would execute it.  :func:`load_model` never unpickles: it rebuilds each such
entry from what the caller knows (the env's spaces, the run's config, the agent's JSON
sidecar) or drops it where SB3 rebuilds it itself (per-run state), and refuses a file that
has any other pickled entry.  ``trust=True`` falls back to SB3's own loader (for files you
made yourself and trust).  VecNormalize statistics are JSON (:func:`vecnormalize_state`),
replay buffers ``.npz`` without object arrays (:func:`save_replay_buffer`), YAML
``"dict(...)"`` strings are parsed by :func:`parse_literal` (no ``eval``), and shipped
files carry SHA-256 checksums (:func:`verify_checksum`).
"""
from __future__ import annotations

import ast
import hashlib
import io
import json
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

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
    except SyntaxError as exc:
        raise ValueError(f"{value!r} is not a valid dict(...) literal: {exc.msg}") from None
    return _literal_node(tree.body, value)


def _literal_node(node: ast.AST, src: str) -> Any:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)) and isinstance(node.operand, ast.Constant) \
            and isinstance(node.operand.value, (int, float)) and not isinstance(node.operand.value, bool):
        return -node.operand.value if isinstance(node.op, ast.USub) else node.operand.value
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_literal_node(e, src) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict) and all(k is not None for k in node.keys):
        return {_literal_node(k, src): _literal_node(v, src) for k, v in zip(node.keys, node.values)}
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args \
            and all(k.arg is not None for k in node.keywords):
        return {k.arg: _literal_node(k.value, src) for k in node.keywords}
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn" and node.attr in _ACTIVATIONS:
        import torch.nn as nn

        return getattr(nn, node.attr)
    raise ValueError(f"{src!r}: {type(node).__name__} is not allowed in a config literal "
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
def read_zip_data(path: str | Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 zip (no entry unpickled); ``ValueError`` naming the file
    when it is not a readable SB3 zip."""
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(f"{path} is not an SB3 model: it lacks {'data' if 'data' not in names else 'policy.pth'}")
            data = json.loads(z.read("data"))
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{path} is not an SB3 model zip ({exc}); the file may be truncated or corrupted") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: its 'data' entry is not valid JSON ({exc})") from None
    except OSError as exc:
        raise ValueError(f"{path} cannot be read as an SB3 model zip ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: its 'data' entry is not a JSON object")
    return data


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
    if trust:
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
    try:
        return cls.load(str(path), env=env, device=device, custom_objects=custom)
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
        if set(rms) != set(state):
            raise ValueError(f"{what}: keys {sorted(state)} do not match the env's {sorted(rms)}")
        for k in rms:
            _set_rms(rms[k], state[k], f"{what}[{k}]")
        return
    mean, var = np.asarray(state["mean"], np.float64), np.asarray(state["var"], np.float64)
    if mean.shape != np.shape(rms.mean) or var.shape != np.shape(rms.var):
        raise ValueError(f"{what}: shape {mean.shape} does not match the env's {np.shape(rms.mean)}")
    if not (np.isfinite(mean).all() and np.isfinite(var).all() and (var >= 0).all()):
        raise ValueError(f"{what}: non-finite or negative statistics")
    rms.mean, rms.var, rms.count = mean, var, float(state["count"])


def vecnormalize_state(vn: Any) -> dict[str, Any]:
    """A ``VecNormalize``'s statistics and settings as a JSON-able dict (no pickle)."""
    return {"norm_obs": bool(vn.norm_obs), "norm_reward": bool(vn.norm_reward), "clip_obs": float(vn.clip_obs),
            "clip_reward": float(vn.clip_reward), "gamma": float(vn.gamma), "epsilon": float(vn.epsilon),
            "norm_obs_keys": getattr(vn, "norm_obs_keys", None), "obs_rms": _rms_state(vn.obs_rms) if vn.norm_obs else None,
            "ret_rms": _rms_state(vn.ret_rms)}


def vecnormalize_from_state(venv: Any, state: dict[str, Any], training: bool = True) -> Any:
    """A ``VecNormalize`` around ``venv`` with the statistics of :func:`vecnormalize_state`."""
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        vn = VecNormalize(venv, training=training, norm_obs=state["norm_obs"], norm_reward=state["norm_reward"],
                          clip_obs=state["clip_obs"], clip_reward=state["clip_reward"], gamma=state["gamma"],
                          epsilon=state["epsilon"], norm_obs_keys=state.get("norm_obs_keys"))
        if state["norm_obs"]:
            _set_rms(vn.obs_rms, state["obs_rms"], "obs_rms")
        _set_rms(vn.ret_rms, state["ret_rms"], "ret_rms")
    except (KeyError, TypeError) as exc:
        raise ValueError(f"VecNormalize state is incomplete or malformed ({type(exc).__name__}: {exc})") from None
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


def load_replay_buffer(buffer: Any, path: str | Path) -> None:
    """Fill ``buffer`` (freshly built by the model) in place from :func:`save_replay_buffer`'s
    file; ``ValueError`` when a name or a shape does not match."""
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a readable replay buffer ({exc})") from None
    for key, value in stored.items():
        if key == "infos_json":
            infos = json.loads(value.tobytes().decode())
            arr = np.empty(np.shape(buffer.infos), dtype=object)
            flat = np.asarray(infos, dtype=object).reshape(-1) if arr.size else []
            for i, item in enumerate(flat):
                arr.flat[i] = item
            buffer.infos = arr
            continue
        name, _, sub = key.partition("/")
        current = getattr(buffer, name, None)
        target = current[sub] if sub and isinstance(current, dict) else current
        if name in ("pos", "full", "_current_ep_start") and not sub and value.ndim == 0:
            setattr(buffer, name, value.item())
            continue
        if not isinstance(target, np.ndarray) or target.shape != value.shape:
            raise ValueError(f"{path}: {key} of shape {value.shape} does not fit the model's buffer "
                             f"({None if not isinstance(target, np.ndarray) else target.shape})")
        target[...] = value


# --------------------------------------------------------------------------- checksums
def sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_checksums(folder: str | Path) -> dict[str, str]:
    """``{file name: sha256}`` from ``folder/SHA256SUMS`` (empty when there is none)."""
    p = Path(folder) / CHECKSUMS
    if not p.is_file():
        return {}
    out = {}
    for line in p.read_text().splitlines():
        if line.strip():
            digest, _, name = line.strip().partition("  ")
            out[name.lstrip("*")] = digest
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
