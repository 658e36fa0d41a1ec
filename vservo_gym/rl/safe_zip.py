"""Opening agent zips (SB3 models, torch ``.pt``/``.pth`` files) with bounded memory and
handing SB3 only what this project checked (used by :mod:`vservo_gym.rl.safe_io`).

* :func:`check_zip` reads the central directory only and refuses, before anything is
  decompressed, an entry larger than its cap (:data:`ENTRY_CAPS`), a total over
  :data:`TOTAL_CAP` or a compression ratio over :data:`MAX_RATIO` (a 1.9 MB zip bomb had
  used 3 GB of RAM); torch files inside an SB3 zip are zips too and are checked the same way.
* :func:`read_json` turns every way JSON can fail (deep nesting: ``RecursionError``;
  a 5000-digit integer: ``ValueError``) into one line naming the file.
* :func:`sanitized_model_zip` rebuilds the SB3 zip in memory with the plain ``data`` keys
  that SB3 saves for the project's algorithms (:data:`PLAIN_KEYS`), each of a plain type,
  the pickled entries emptied (the caller replaces them through ``custom_objects``), and
  only the ``.pth`` entries the algorithm defines: SB3 copies every ``data`` key onto the
  model and calls ``gym.make`` on a stored ``"env"``, so a key it was not meant to get
  (``"env": "plantedmod:X-v0"`` imports ``plantedmod``) is refused here.
* :func:`repoint_policy_class` rewrites the module an SB3 zip's pickled policy class names
  (a file saved when ``MirrorPolicy`` lived in ``baselines.common``), nothing else.
"""
from __future__ import annotations

import base64
import io
import json
import math
import zipfile
import zlib
from pathlib import Path
from typing import Any

__all__ = ["UnsafeEntry", "WrongAlgorithm", "ENTRY_CAPS", "TOTAL_CAP", "MAX_RATIO", "PLAIN_KEYS", "check_zip", "check_torch_file",
           "read_json", "read_zip_data", "sanitized_model_zip", "repoint_policy_class"]

MB = 1 << 20
#: largest uncompressed size of an entry, by name (SB3: ``data`` is ~50 kB, a policy a few MB)
ENTRY_CAPS = {"data": 32 * MB, ".pth": 256 * MB, "": 4 * MB}
#: largest uncompressed size of a whole archive, and a torch file's tensors
TOTAL_CAP = 1024 * MB
#: deflate reaches ~1000:1 on zeros; real weights compress ~1.1:1 and ``data`` ~10:1
MAX_RATIO = 200.0
_RATIO_FROM = 1 * MB  # small entries may compress well (a run of zeros); the memory is bounded anyway

#: plain (not pickled) ``data`` keys that SB3 2.x saves for PPO, A2C, SAC, TD3 and DDPG
PLAIN_KEYS = frozenset((
    "verbose", "policy_kwargs", "num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "seed", "action_noise",
    "start_time", "learning_rate", "tensorboard_log", "_last_obs", "_last_episode_starts", "_last_original_obs",
    "_episode_num", "use_sde", "sde_sample_freq", "_current_progress_remaining", "_stats_window_size", "_n_updates",
    "n_envs", "n_steps", "gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm", "rollout_buffer_kwargs",
    "batch_size", "n_epochs", "clip_range", "clip_range_vf", "normalize_advantage", "target_kl", "buffer_size",
    "learning_starts", "tau", "gradient_steps", "optimize_memory_usage", "replay_buffer_kwargs", "target_entropy",
    "target_update_interval", "use_sde_at_warmup", "batch_norm_stats", "batch_norm_stats_target", "policy_delay",
    "target_noise_clip", "target_policy_noise", "actor_batch_norm_stats", "actor_batch_norm_stats_target",
    "critic_batch_norm_stats", "critic_batch_norm_stats_target",
    "ep_info_buffer", "ep_success_buffer",  # plain None in a model saved before it learned
))
_STR_KEYS = ("ent_coef", "target_entropy", "tensorboard_log")  # "auto"/"auto_0.1" and a log folder
_DICT_KEYS = ("policy_kwargs", "rollout_buffer_kwargs", "replay_buffer_kwargs")
_LIST_KEYS = ("batch_norm_stats", "batch_norm_stats_target", "actor_batch_norm_stats", "actor_batch_norm_stats_target",
              "critic_batch_norm_stats", "critic_batch_norm_stats_target")
#: the ``.pth`` state dicts and ``pytorch_variables`` names each algorithm saves (``_get_torch_save_params``)
_OFF_POLICY = ("policy", "actor.optimizer", "critic.optimizer")
STATE_DICTS = {"PPO": ("policy", "policy.optimizer"), "A2C": ("policy", "policy.optimizer"),
               "SAC": (*_OFF_POLICY, "ent_coef_optimizer"), "TD3": _OFF_POLICY, "DDPG": _OFF_POLICY}
TORCH_VARIABLES = {"SAC": ("log_ent_coef", "ent_coef_tensor")}
_META_ENTRIES = ("_stable_baselines3_version", "system_info.txt")


class WrongAlgorithm(ValueError):
    """The zip holds another algorithm's entries (not unsafe: the wrong class was asked for)."""


class UnsafeEntry(ValueError):
    """A ``data`` key or a torch variable that SB3 would act on and this loader does not pass."""


def _cap(name: str) -> int:
    return ENTRY_CAPS["data"] if name == "data" else ENTRY_CAPS[".pth"] if name.endswith((".pth", ".pt")) or "/data/" in name \
        else ENTRY_CAPS[""]


def check_zip(z: zipfile.ZipFile, where: str, total_cap: int = TOTAL_CAP) -> None:
    """Refuse ``z`` (``ValueError`` naming ``where`` and the entry) when its central directory
    promises more than the caps; nothing is decompressed."""
    total = 0
    for info in z.infolist():
        size, packed = info.file_size, max(info.compress_size, 1)
        if size > _cap(info.filename):
            raise ValueError(f"{where}: entry {info.filename!r} would unpack to {size / MB:.0f} MB, over the "
                             f"{_cap(info.filename) / MB:.0f} MB an agent file may hold (a zip bomb or not an agent file)")
        if size > _RATIO_FROM and size / packed > MAX_RATIO:
            raise ValueError(f"{where}: entry {info.filename!r} is compressed {size / packed:.0f}:1 "
                             f"(over {MAX_RATIO:.0f}:1; a zip bomb or not an agent file)")
        total += size
        if total > total_cap:
            raise ValueError(f"{where}: its entries would unpack to over {total_cap / MB:.0f} MB (a zip bomb or not an agent file)")


def check_torch_file(path: str | Path) -> None:
    """The size checks for a ``torch.save`` file (a zip since torch 1.6) before ``torch.load``."""
    try:
        with zipfile.ZipFile(path) as z:
            check_zip(z, str(path), ENTRY_CAPS[".pth"])
    except (zipfile.BadZipFile, OSError):
        return  # not a zip, or unreadable: torch.load reports it, and its caller names the file


def read_json(raw: str | bytes, where: str) -> Any:
    """``json.loads`` with every failure as one ``ValueError`` line naming ``where``."""
    try:
        return json.loads(raw)
    except RecursionError:
        raise ValueError(f"{where}: not valid JSON (nested too deeply)") from None
    except (UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError, and ints over sys.get_int_max_str_digits()
        raise ValueError(f"{where}: not valid JSON ({str(exc).splitlines()[0][:200]})") from None


#: what zipfile raises for a damaged, encrypted or oddly compressed entry
_ENTRY_ERRORS = (zipfile.BadZipFile, RuntimeError, NotImplementedError, zlib.error, EOFError, OSError)


def read_entry(z: zipfile.ZipFile, name: str, where: str) -> bytes:
    """``z.read(name)`` (after :func:`check_zip`) with its failures as one line naming the entry."""
    try:
        return z.read(name)
    except _ENTRY_ERRORS as exc:
        raise ValueError(f"{where}: entry {name!r} cannot be unpacked ({type(exc).__name__}: {str(exc)[:200]}); "
                         "the file is corrupted or not an agent file") from None


def read_zip_data(path: str | Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 zip (no entry unpickled), its sizes checked first;
    ``ValueError`` naming the file when it is not a readable SB3 zip."""
    try:
        with zipfile.ZipFile(path) as z:
            check_zip(z, str(path))
            names = z.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(f"{path} is not an SB3 model: it lacks {'data' if 'data' not in names else 'policy.pth'}")
            raw = read_entry(z, "data", str(path))
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{path} is not an SB3 model zip ({exc}); the file may be truncated or corrupted") from None
    except (OSError, EOFError) as exc:
        raise ValueError(f"{path} cannot be read as an SB3 model zip ({exc})") from None
    data = read_json(raw, f"{path}: its 'data' entry")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: its 'data' entry is not a JSON object")
    return data


def _plain(value: Any, strings: bool) -> bool:
    """A JSON value without a pickle in it and with finite numbers (strings only where allowed)."""
    if value is None or isinstance(value, bool) or isinstance(value, int):
        return True
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, str):
        return strings
    if isinstance(value, list):
        return all(_plain(v, strings) for v in value)
    if isinstance(value, dict):
        return ":serialized:" not in value and all(_plain(v, strings) for v in value.values())
    return False


def check_plain_keys(data: dict[str, Any], pickled: list[str], where: str) -> None:
    """:class:`UnsafeEntry` for a plain key that SB3 does not save, or a value of a type
    that SB3 does not save there."""
    unknown = sorted(k for k in data if k not in pickled and k not in PLAIN_KEYS)
    if unknown:
        raise UnsafeEntry(f"{where}: 'data' has keys {unknown} that are not plain settings SB3 saves (SB3 would act on them: "
                         "an 'env' string is passed to gym.make, which imports the module it names)")
    for key in data:
        if key in pickled:
            continue
        value = data[key]
        ok = _plain(value, strings=key in _DICT_KEYS) and (
            isinstance(value, dict) if key in _DICT_KEYS else isinstance(value, list) if key in _LIST_KEYS
            else not isinstance(value, (list, dict)))
        if key in _STR_KEYS and isinstance(value, str):
            ok = len(value) <= 4096
        if not ok:
            raise UnsafeEntry(f"{where}: 'data' key {key!r} holds {type(value).__name__} {str(value)[:60]!r}, "
                             "not a value SB3 saves there")


def _torch_names(raw: bytes, entry: str, where: str) -> list[str]:
    """The keys of a ``pytorch_variables.pth`` (read with ``weights_only``) after a size check."""
    import torch

    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as inner:
            check_zip(inner, f"{where}: {entry}", ENTRY_CAPS[".pth"])
        obj = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except zipfile.BadZipFile:
        raise ValueError(f"{where}: entry {entry!r} is not a torch file") from None
    except Exception as exc:  # noqa: BLE001 - torch raises many types; each becomes one line naming the entry
        raise ValueError(f"{where}: entry {entry!r} does not load as tensors ({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(obj, dict) or not all(isinstance(k, str) for k in obj):
        raise ValueError(f"{where}: entry {entry!r} is not a dict of named tensors")
    return list(obj)


def sanitized_model_zip(cls: type, path: str | Path, data: dict[str, Any], pickled: list[str]) -> io.BytesIO:
    """An in-memory copy of the SB3 zip at ``path`` holding only what SB3 should act on:
    the checked plain keys of ``data``, the ``pickled`` keys emptied, and the ``.pth``
    entries of ``cls``'s algorithm (each size-checked)."""
    algo = next((c.__name__ for c in cls.__mro__ if c.__name__ in STATE_DICTS), None)
    if algo is None:
        raise ValueError(f"{cls.__name__} is not an algorithm this loader knows ({sorted(STATE_DICTS)})")
    where = str(path)
    check_plain_keys(data, pickled, where)
    clean = {k: ({":serialized:": ""} if k in pickled else v) for k, v in data.items()}
    allowed = {f"{n}.pth" for n in STATE_DICTS[algo]} | {"pytorch_variables.pth"}
    out = io.BytesIO()
    with zipfile.ZipFile(path) as z, zipfile.ZipFile(out, "w") as dst:
        check_zip(z, where)
        for info in z.infolist():
            name = info.filename
            if name in _META_ENTRIES or name == "data":
                continue
            if name not in allowed:
                raise WrongAlgorithm(f"entry {name!r} is not one a {algo} model saves ({sorted(allowed)})")
            raw = read_entry(z, name, where)
            if name == "pytorch_variables.pth":
                extra = sorted(set(_torch_names(raw, name, where)) - set(TORCH_VARIABLES.get(algo, ())))
                if extra:
                    raise UnsafeEntry(f"{where}: pytorch_variables {extra} are not variables of a {algo} model "
                                     f"({list(TORCH_VARIABLES.get(algo, ())) or 'none'}); SB3 would set their .data")
            else:
                try:
                    with zipfile.ZipFile(io.BytesIO(raw)) as inner:
                        check_zip(inner, f"{where}: {name}", ENTRY_CAPS[".pth"])
                except zipfile.BadZipFile:
                    raise ValueError(f"{where}: entry {name!r} is not a torch file (torch >= 1.6 format)") from None
            dst.writestr(name, raw)
        dst.writestr("data", json.dumps(clean))
    out.seek(0)
    return out


def _class_reference(module: str, name: str) -> bytes:
    """A class pickled by reference, as cloudpickle writes it (protocol 5, one frame)."""
    body = b"".join(b"\x8c" + bytes([len(s)]) + s + b"\x94" for s in (module.encode(), name.encode())) + b"\x93\x94."
    return b"\x80\x05\x95" + len(body).to_bytes(8, "little") + body


def _referenced_name(pickled: bytes, module: str) -> str | None:
    """The class name of ``pickled`` when it is exactly :func:`_class_reference` into ``module``, else None."""
    at = 13 + len(module.encode())
    if len(pickled) < at + 2 or pickled[at + 1] != 0x8C:
        return None
    name = pickled[at + 3 : at + 3 + pickled[at + 2]].decode("utf-8", "replace")
    return name if pickled == _class_reference(module, name) else None


def repoint_policy_class(src: str | Path, dst: str | Path, module: str = "vservo_gym.rl.sb3") -> Path:
    """Write the SB3 zip ``src`` to ``dst`` with its pickled policy class naming ``module`` (the
    same class name); every other entry is copied byte for byte, zip64 headers kept, so the
    weights and the rest of ``data`` are unchanged and the reverse call gives back ``src``'s
    bytes.  Nothing is unpickled; ``dst`` is written atomically."""
    from vservo_gym.tools.atomic import write_bytes

    buf = io.BytesIO()
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(buf, "w") as zout:
        check_zip(zin, str(src))
        raw = read_entry(zin, "data", str(src)).decode()
        entry = read_json(raw, f"{src}: data")["policy_class"]
        old_module, name = entry["__module__"], _referenced_name(base64.b64decode(entry[":serialized:"]), entry["__module__"])
        if name is None:
            raise ValueError(f"{src}: its policy class is not pickled as a plain reference into {old_module}")
        new_ser = base64.b64encode(_class_reference(module, name)).decode()
        old_mod_field = f'"__module__": {json.dumps(old_module)}'
        if raw.count(entry[":serialized:"]) != 1 or raw.count(old_mod_field) != 1:
            raise ValueError(f"{src}: the policy class entry of data is not where SB3 writes it")
        data = raw.replace(entry[":serialized:"], new_ser).replace(old_mod_field, f'"__module__": {json.dumps(module)}').encode()
        for info in zin.infolist():
            content = data if info.filename == "data" else zin.read(info.filename)
            if info.extract_version >= 45:  # torch wrote it streaming with zip64 headers: write it the same way
                out = zipfile.ZipInfo(info.filename, info.date_time)
                out.compress_type, out.external_attr, out.create_system = info.compress_type, info.external_attr, info.create_system
                with zout.open(out, "w", force_zip64=True) as fh:
                    fh.write(content)
            else:
                zout.writestr(info, content)
    return write_bytes(Path(dst), buf.getvalue())
