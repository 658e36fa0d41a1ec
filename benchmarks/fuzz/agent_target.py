"""Target ``agent``: damaged copies of baselines/candidates/ppo_park.zip + .json (0.6.0 ships no agent) given to
:func:`vservo_gym.rl.zoo.load`."""
from __future__ import annotations

import base64
import io
import json
import os
import pickle
import shutil
import tempfile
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
        "JSON list": ("json", b"[]"), "JSON not UTF-8": ("json", b"\xff\xfe{"), "zip missing": ("zip", "rm"), "JSON missing": ("json", "rm")}


def gen_agent(rng, scale):
    cases = [("truncate", float(f)) for f in rng.uniform(0.01, 0.99, max(1, round(5 * scale)))]
    cases += [("flip", int(s), nb) for nb, k in ((1, 8), (64, 2)) for s in rng.integers(0, 2**31, max(1, round(k * scale)))]
    fixed = [("raw", k) for k in _RAW] + [("zip", k) for k in _ZIP_EDITS] + [("json", k) for k in _JSON_EDITS] + [("sums", "zip"), ("sums", "json")]
    keep = np.sort(rng.permutation(len(fixed))[:max(3, round(len(fixed) * scale))]) if scale < 1 else range(len(fixed))
    return cases + [fixed[i] for i in keep]


def setup_agent() -> dict:
    import torch

    from vservo_gym.rl.zoo import load

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="vservo-fuzz-agent-"))
    r = np.random.default_rng(12345)
    inputs = [{"features": r.uniform(-0.3, 0.3, (4, 2)).astype(np.float32), "visible": np.ones(4, np.int8),
               "desired": r.uniform(-0.3, 0.3, (4, 2)).astype(np.float32)} for _ in range(8)]
    src = Path(__file__).resolve().parents[2] / "baselines" / "candidates"  # 0.6.0 ships no agent
    ctx = {"tmp": tmp, "src": src, "inputs": inputs, "load": load}
    d = _agent_copy(ctx)
    ctx["ref"] = _agent_actions(load("ppo", d / "ppo.zip"), inputs)
    return ctx


def _agent_copy(ctx) -> Path:
    d = Path(tempfile.mkdtemp(dir=ctx["tmp"]))
    for ext in (".zip", ".json"):
        shutil.copyfile(ctx["src"] / f"ppo_park{ext}", d / f"ppo{ext}")
    return d


def _agent_actions(agent, inputs) -> np.ndarray:
    out = []
    for obs in inputs:
        agent.reset()
        out.append(np.asarray(agent.predict(obs, episode_start=True)[0], float))
    return np.array(out)


def _corrupt(case, d: Path, marker: str) -> str:
    """Damage the copy in ``d`` as ``case`` says; returns the file damaged."""
    import zipfile

    from vservo_gym.rl.safe_io import write_checksums

    z, j = d / "ppo.zip", d / "ppo.json"
    kind, arg = case[0], case[1]
    if kind == "sums":
        write_checksums(d, ["ppo.zip", "ppo.json"])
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
        with zipfile.ZipFile(z) as zf:
            entries = {n: zf.read(n) for n in zf.namelist()}
        _ZIP_EDITS[arg](entries, marker)
        with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as zf:
            for n, data in entries.items():
                zf.writestr(n, data)
    return z.name


def run_agent(case, ctx):
    d = _agent_copy(ctx)
    marker = str(d / "CODE_RAN")
    label = " ".join(map(str, case))
    try:
        where = _corrupt(case, d, marker)
        try:
            agent = ctx["load"]("ppo", d / "ppo.zip")
        except Exception as e:
            named = any(s in str(e) for s in ("ppo.zip", "ppo.json", str(d)))
            rec = record("clear" if isinstance(e, (ValueError, FileNotFoundError)) and named else "unclear", where, label, exc_text(e))
        else:
            try:
                acts = _agent_actions(agent, ctx["inputs"])
                prob = None if np.array_equal(acts, ctx["ref"]) else "loaded from a damaged file and acts differently" + (
                    "" if np.isfinite(acts).all() else " (non-finite actions)")
            except Exception as e:
                prob = f"loaded from a damaged file, then predict raised {exc_text(e)}"
            rec = record("silent_bad" if prob else "ok", where, label, prob or "loaded; same actions (damage in an unused part)")
        rec["code_ran"] = os.path.exists(marker)
        return rec
    finally:
        shutil.rmtree(d, ignore_errors=True)
