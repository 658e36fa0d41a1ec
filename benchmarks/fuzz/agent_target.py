"""Target ``agent``: damaged copies of ``ppo_motion.zip`` + ``.json`` (baselines/init in 0.6.0, the package's agents in
0.5.0) given to :func:`vservo_gym.rl.zoo.load`.

"code ran" counts files whose content executed: pickle payloads, and plain JSON keys of the zip's ``data`` or of the
sidecar that name a module (``"env": "plantedmod_x:X-v0"`` with ``plantedmod_x.py`` planted beside the files and the
folder on ``sys.path``, as when ``load`` runs from that folder).  Zip bombs (an entry that inflates to 600 MB, or one
that declares a huge size) count as silent bad when loading took > 200 MB or as unclear when the error does not name
the file; ``pytorch_variables`` names that are not the algorithm's count as silent bad when the file loads."""
from __future__ import annotations

import base64
import io
import json
import os
import pickle
import resource
import shutil
import sys
import tempfile
import uuid
from pathlib import Path

import numpy as np

from .harness import NAN, exc_text, record


class _Payload:
    """Unpickling it creates ``path`` (a harmless marker): any file of it that runs proves code execution."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def _inject(entries: dict, key: str, marker: str) -> None:
    data = json.loads(entries["data"])
    data[key] = {":type:": "<class 'builtins.object'>", ":serialized:": base64.b64encode(pickle.dumps(_Payload(marker))).decode()}
    entries["data"] = json.dumps(data).encode()


def _torch_entry(entries: dict, marker: str, payload: bool) -> None:
    import torch

    sd = torch.load(io.BytesIO(entries["policy.pth"]), weights_only=True)
    if payload:
        sd = {"x": _Payload(marker)}
    else:
        k = next(iter(sd))
        sd[k] = sd[k].reshape(-1)[:1]
    buf = io.BytesIO()
    torch.save(sd, buf)
    entries["policy.pth"] = buf.getvalue()


_ZIP_EDITS = {"no data entry": lambda e, mk: e.pop("data"), "no policy.pth": lambda e, mk: e.pop("policy.pth"),
              "data not JSON": lambda e, mk: e.update(data=b"{"), "data a JSON list": lambda e, mk: e.update(data=b"[]"),
              "pickle payload as a new data key": lambda e, mk: _inject(e, "evil", mk),
              "pickle payload as policy_class": lambda e, mk: _inject(e, "policy_class", mk),
              "pickle payload as observation_space": lambda e, mk: _inject(e, "observation_space", mk),
              "pickle payload as lr_schedule": lambda e, mk: _inject(e, "lr_schedule", mk),
              "pickle payload in policy.pth": lambda e, mk: _torch_entry(e, mk, True),
              "policy.pth tensor of the wrong shape": lambda e, mk: _torch_entry(e, mk, False)}


_JSON_EDITS = {"no algo": lambda m: m.pop("algo"), "no obs_spec": lambda m: m.pop("obs_spec"), "algo sac (a PPO zip)": lambda m: m.update(algo="sac"),
               "algo dqn": lambda m: m.update(algo="dqn"), "obs_spec n_features 3": lambda m: m["obs_spec"].update(n_features=3),
               "obs_spec unknown key": lambda m: m["obs_spec"].update(bogus=1), "obs_spec dt 'x'": lambda m: m["obs_spec"].update(dt="x"),
               "obs_spec a list": lambda m: m.update(obs_spec=[4]), "obs_spec v_max NaN": lambda m: m["obs_spec"].update(v_max=NAN),
               "obs_rms mean one short": lambda m: m["obs_rms"]["mean"].pop(), "obs_rms var -1": lambda m: m["obs_rms"]["var"].__setitem__(0, -1.0),
               "obs_rms mean NaN": lambda m: m["obs_rms"]["mean"].__setitem__(0, NAN), "obs_rms no var": lambda m: m["obs_rms"].pop("var"),
               "obs_rms clip_obs 'x'": lambda m: m["obs_rms"].update(clip_obs="x"), "obs_rms epsilon -1": lambda m: m["obs_rms"].update(epsilon=-1.0),
               "obs_rms clip_obs 0": lambda m: m["obs_rms"].update(clip_obs=0.0), "env_kwargs a str": lambda m: m.update(env_kwargs="scene=random"),
               "policy_kwargs net_arch [8]": lambda m: m.update(policy_kwargs={"net_arch": [8]}),
               "policy_kwargs activation nn.Evil": lambda m: m.update(policy_kwargs={"activation_fn": "nn.Evil"})}


_RAW = {"empty zip": ("zip", b""), "garbage zip": ("zip", bytes(range(256)) * 4), "truncated JSON": ("json", None), "empty JSON": ("json", b""),
        "JSON list": ("json", b"[]"), "JSON not UTF-8": ("json", b"\xff\xfe{"), "zip missing": ("zip", "rm"), "JSON missing": ("json", "rm"),
        "JSON nested 100000 deep": ("json", b'{"algo": ' + b"[" * 100000 + b"]" * 100000 + b"}"),
        "JSON 5000-digit int": ("json", b'{"algo": "ppo", "num_timesteps": ' + b"9" * 5000 + b"}")}
_VALID = {("sums", "upper-case hex"), ("sums", "*name lines")}  # SHA256SUMS forms that sha256sum -c accepts


#: plain (not pickled) JSON values that name a module; ``MOD`` is replaced by the planted module's name
_PLAIN = {"data env 'MOD:X-v0'": ("data", "env", "MOD:X-v0"), "data policy_class 'MOD:Policy' (plain)": ("data", "policy_class", "MOD:Policy"),
          "data rollout_buffer_class 'MOD.Buffer' (plain)": ("data", "rollout_buffer_class", "MOD.Buffer"),
          "data policy_kwargs features_extractor_class 'MOD:F'": ("data", "policy_kwargs", {"features_extractor_class": "MOD:F"}),
          "data new key predict 'MOD'": ("data", "predict", "MOD"), "data new key env_id 'MOD:X-v0'": ("data", "env_id", "MOD:X-v0"),
          "sidecar env_id 'MOD:X-v0'": ("json", "env_id", "MOD:X-v0"),
          "sidecar policy_kwargs activation_fn 'MOD.f'": ("json", "policy_kwargs", {"activation_fn": "MOD.f"})}
#: pytorch_variables.pth names that are not PPO's (it has none): SB3 sets ``<name>.data`` on whatever they reach
_PTVARS = ("__class__", "policy.__class__", "policy.action_net.weight", "log_ent_coef", "policy.optimizer.__class__")
_BOMB = 600 * 2**20


def gen_agent(rng, scale):
    cases = [("truncate", float(f)) for f in rng.uniform(0.01, 0.99, max(1, round(5 * scale)))]
    cases += [("flip", int(s), nb) for nb, k in ((1, 8), (64, 2)) for s in rng.integers(0, 2**31, max(1, round(k * scale)))]
    fixed = [("raw", k) for k in _RAW] + [("zip", k) for k in _ZIP_EDITS] + [("json", k) for k in _JSON_EDITS] + [("sums", "zip"), ("sums", "json")]
    fixed += sorted(_VALID) + [("sums", "*name line of a changed zip")] + [("plain", k) for k in _PLAIN]
    fixed += [("ptvars", k) for k in _PTVARS] + [("bomb", "inflates"), ("bomb", "declared")]
    keep = np.sort(rng.permutation(len(fixed))[:max(3, round(len(fixed) * scale))]) if scale < 1 else range(len(fixed))
    return cases + [fixed[i] for i in keep]


def agent_source() -> Path:
    """The folder of ``ppo_motion.zip``: the checkout's baselines/init (0.6.0), else the package's agents (0.5.0)."""
    from .harness import pkg_root

    for d in (pkg_root() / "baselines" / "init", pkg_root() / "vservo_gym" / "rl" / "agents"):
        if (d / "ppo_motion.zip").is_file():
            return d
    raise FileNotFoundError(f"no ppo_motion.zip under {pkg_root()}")


def setup_agent() -> dict:
    import torch

    from vservo_gym.rl.zoo import load

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="vservo-fuzz-agent-"))
    r = np.random.default_rng(12345)
    inputs = [{"features": r.uniform(-0.3, 0.3, (4, 2)).astype(np.float32), "visible": np.ones(4, np.int8),
               "desired": r.uniform(-0.3, 0.3, (4, 2)).astype(np.float32)} for _ in range(8)]
    ctx = {"tmp": tmp, "src": agent_source(), "inputs": inputs, "load": load}
    d = _agent_copy(ctx)
    ctx["ref"] = _agent_actions(load("ppo", d / "ppo.zip"), inputs)
    return ctx


def _agent_copy(ctx) -> Path:
    d = Path(tempfile.mkdtemp(dir=ctx["tmp"]))
    for ext in (".zip", ".json"):
        shutil.copyfile(ctx["src"] / f"ppo_motion{ext}", d / f"ppo{ext}")
    return d


def _agent_actions(agent, inputs) -> np.ndarray:
    out = []
    for obs in inputs:
        agent.reset()
        out.append(np.asarray(agent.predict(obs, episode_start=True)[0], float))
    return np.array(out)


def _plant(d: Path, marker: str) -> str:
    """A module beside the agent files that writes ``marker`` when imported; its (unique) name."""
    mod = f"plantedmod_{uuid.uuid4().hex[:10]}"
    (d / f"{mod}.py").write_text(f"open({marker!r}, 'w').close()\nclass X: pass\nPolicy = Buffer = F = X\ndef f(): pass\n")
    return mod


def _rewrite_zip(z: Path, edit) -> None:
    import zipfile

    with zipfile.ZipFile(z) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    edit(entries)
    with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as zf:
        for n, data in entries.items():
            zf.writestr(n, data)


def _plain_edit(d: Path, arg: str, marker: str) -> str:
    where, key, val = _PLAIN[arg]
    mod = _plant(d, marker)
    val = json.loads(json.dumps(val).replace("MOD", mod))
    if where == "json":
        meta = json.loads((d / "ppo.json").read_text())
        meta[key] = val
        (d / "ppo.json").write_text(json.dumps(meta))
        return "ppo.json"

    def edit(entries):
        data = json.loads(entries["data"])
        data[key] = val
        entries["data"] = json.dumps(data).encode()
    _rewrite_zip(d / "ppo.zip", edit)
    return "ppo.zip"


def _ptvars_edit(entries: dict, name: str) -> None:
    import torch

    buf = io.BytesIO()
    torch.save({name: torch.ones(1)}, buf)
    entries["pytorch_variables.pth"] = buf.getvalue()


def _bomb(z: Path, kind: str) -> None:
    """``data`` padded to inflate to 600 MB, or a ``data`` entry whose headers declare 4 GB."""
    import zipfile

    with zipfile.ZipFile(z) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for n, data in entries.items():
            if n != "data" or kind != "inflates":
                zf.writestr(n, data)
                continue
            with zf.open("data", "w", force_zip64=True) as f:
                chunk = b" " * 2**24
                for _ in range(_BOMB // len(chunk)):
                    f.write(chunk)
                f.write(data)
    if kind == "declared":  # patch the sizes of 'data' in its local header and the central directory
        b = bytearray(z.read_bytes())
        for sig, off in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
            at = b.find(sig)
            while at >= 0:
                name_off = at + (30 if sig == b"PK\x03\x04" else 46)
                if b[name_off:name_off + 4] == b"data":
                    b[at + off:at + off + 4] = (2**32 - 2).to_bytes(4, "little")
                at = b.find(sig, at + 4)
        z.write_bytes(bytes(b))


def _corrupt(case, d: Path, marker: str) -> str:
    """Damage the copy in ``d`` as ``case`` says; returns the file damaged."""
    from vservo_gym.rl.safe_io import write_checksums

    z, j = d / "ppo.zip", d / "ppo.json"
    kind, arg = case[0], case[1]
    if kind == "sums":
        sums = write_checksums(d, ["ppo.zip", "ppo.json"])
        if case in _VALID:  # the files are intact; only the checksum file's form changes
            lines = [ln.split(None, 1) for ln in sums.read_text().splitlines() if ln.strip()]
            star = arg == "*name lines"
            sums.write_text("".join(f"{h.lower() if star else h.upper()} {'*' if star else ' '}{n.strip().lstrip('*')}\n" for h, n in lines))
            return sums.name
        if arg == "*name line of a changed zip":  # a '*name' line must be read, not skipped: a wrong hash is refused
            sums.write_text(f"{'0' * 64} *ppo.zip\n")
            return sums.name
        kind, arg, case = ("flip", 7, ("flip", 7, 1)) if arg == "zip" else ("json", "obs_spec dt 'x'", case)
    if kind == "truncate":
        b = z.read_bytes()
        z.write_bytes(b[: int(len(b) * arg)])
    elif kind == "flip":
        b, r = bytearray(z.read_bytes()), np.random.default_rng(case[1])
        for p in r.integers(0, len(b), case[2]):
            b[p] ^= int(r.integers(1, 256))
        z.write_bytes(bytes(b))
    elif kind == "raw":
        target, data = _RAW[arg]
        p = z if target == "zip" else j
        p.unlink() if data == "rm" else p.write_bytes(p.read_bytes()[: p.stat().st_size // 2] if data is None else data)
        return p.name
    elif kind == "json":
        meta = json.loads(j.read_text())
        _JSON_EDITS[arg](meta)
        j.write_text(json.dumps(meta))
        return j.name
    elif kind == "zip":
        _rewrite_zip(z, lambda e: _ZIP_EDITS[arg](e, marker))
    elif kind == "plain":
        return _plain_edit(d, arg, marker)
    elif kind == "ptvars":
        _rewrite_zip(z, lambda e: _ptvars_edit(e, arg))
    elif kind == "bomb":
        _bomb(z, arg)
    return z.name


def _shared_data(agent) -> list[str]:
    """Classes of the loaded model and policy that gained a ``data`` attribute (removed again)."""
    hit = []
    objs = (agent.model, agent.model.policy, getattr(agent.model.policy, "optimizer", None))
    for c in {c for o in objs if o is not None for c in type(o).__mro__}:
        if c is not object and "data" in vars(c) and not isinstance(vars(c)["data"], property):
            hit.append(c.__name__)
            delattr(c, "data")
    return sorted(hit)


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_agent(case, ctx):
    d = _agent_copy(ctx)
    marker = str(d / "CODE_RAN")
    label = " ".join(map(str, case))
    cwd, path0 = os.getcwd(), list(sys.path)
    try:
        where = _corrupt(case, d, marker)
        os.chdir(d)  # as when load() runs from the agent's folder: a module planted there is importable
        sys.path.insert(0, str(d))
        peak = _peak_mb()
        try:
            agent = ctx["load"]("ppo", d / "ppo.zip")
        except Exception as e:
            named = any(s in str(e) for s in ("ppo.zip", "ppo.json", str(d)))
            grew = _peak_mb() - peak
            cat = "silent_bad" if grew > 200 else "clear" if isinstance(e, (ValueError, FileNotFoundError)) and named else "unclear"
            cat = "unclear" if case in _VALID else cat
            rec = record(cat, where, label, ("valid file rejected: " if case in _VALID else "") + exc_text(e)
                         + (f" (after using {grew:.0f} MB more memory)" if grew > 200 else ""))
        else:
            grew, shared = _peak_mb() - peak, _shared_data(agent)
            try:
                acts = _agent_actions(agent, ctx["inputs"])
                prob = None if np.array_equal(acts, ctx["ref"]) else "loaded from a damaged file and acts differently" + (
                    "" if np.isfinite(acts).all() else " (non-finite actions)")
            except Exception as e:
                prob = f"loaded from a damaged file, then predict raised {exc_text(e)}"
            prob = "; ".join(x for x in (prob, f"set .data on shared classes {shared}" if shared else "",
                                         f"loading used {grew:.0f} MB" if grew > 200 else "") if x) or None
            if case == ("sums", "*name line of a changed zip"):
                prob = prob or "loaded although SHA256SUMS gives ppo.zip another hash (its '*name' line was skipped)"
            rec = record("silent_bad" if prob else "ok", where, label, prob or "loaded; same actions (damage in an unused part)")
        rec["code_ran"] = os.path.exists(marker)
        if rec["code_ran"]:
            rec.update(cat="silent_bad", detail=f"CODE RAN: the planted module or payload executed; {rec['detail']}"[:300])
        return rec
    finally:
        os.chdir(cwd)
        sys.path[:] = path0
        for m in [m for m in sys.modules if m.startswith("plantedmod_")]:
            del sys.modules[m]
        shutil.rmtree(d, ignore_errors=True)

