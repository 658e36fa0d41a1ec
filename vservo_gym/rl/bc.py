"""Behaviour-cloned agents (:mod:`baselines.imitation` trains them): a small MLP on the
flattened observation of :class:`vservo_gym.rl.obs.ObsSpec`, with the zoo agents' ``predict``
on raw env observations, saved as tensors and plain values only (``bc*.pt``) so that
:func:`load_bc` reads them with ``torch.load(weights_only=True)``.
"""
from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vservo_gym.rl.obs import AgentInputs, ObsSpec
from vservo_gym.rl.shipped import is_shipped
from vservo_gym.tools.atomic import write_bytes
from vservo_gym.vision import checks

__all__ = ["BCAgent", "make_net", "load_bc", "compand", "expand"]


def compand(action: np.ndarray, c: float) -> np.ndarray:
    """The network's target for a normalized action (``c > 0``; ``c = 0``: the action itself):
    ``sign(a) log(1 + |a| / c) / log(1 + 1 / c)``, the mu-law of audio coding.  A regression
    error of the same size is then a *relative* error of the action: the last centimetres and
    degrees of parking are commanded by actions of 0.01-0.1, which a plain mean-squared fit of
    actions up to 1 rounds to zero (the student then stops short of the heading)."""
    a = np.asarray(action, np.float32)
    if c <= 0:
        return a
    return (np.sign(a) * np.log1p(np.abs(a) / c) / np.log1p(1.0 / c)).astype(np.float32)


def expand(y: np.ndarray, c: float) -> np.ndarray:
    """The inverse of :func:`compand`: the normalized action of a network output in ``[-1, 1]``."""
    y = np.asarray(y, np.float32)
    if c <= 0:
        return y
    return (np.sign(y) * c * np.expm1(np.abs(np.clip(y, -1.0, 1.0)) * np.log1p(1.0 / c))).astype(np.float32)


def make_net(dim: int, hidden: Sequence[int] = (128, 128)):
    import torch.nn as nn

    layers: list[Any] = []
    last = dim
    for h in hidden:
        layers += [nn.Linear(last, h), nn.Tanh()]
        last = h
    layers += [nn.Linear(last, 2), nn.Tanh()]
    return nn.Sequential(*layers)


class BCAgent:
    """An MLP on the flattened observation, with the zoo agents' ``predict`` on **raw**
    env observations (single or batched) returning ``(v, w)`` in env units."""

    def __init__(self, net: Any, spec: ObsSpec, mean: np.ndarray, std: np.ndarray, meta: dict[str, Any] | None = None,
                 clock: bool = False, compand: float = 0.0) -> None:
        self.net, self.spec, self.clock = net.eval(), spec, bool(clock)
        #: the output's mu-law constant (:func:`compand`; 0: the network outputs the action)
        self.compand = checks.real(compand, "compand", 0.0, 1.0)
        self.mean, self.std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        self.meta = dict(meta or {})
        self.name = self.meta.get("name", "bc")
        self.env_kwargs = dict(self.meta.get("env_kwargs", {}))
        self._inputs: AgentInputs | None = None

    def reset(self) -> None:
        self._inputs = None

    def act_flat(self, flat: np.ndarray) -> np.ndarray:
        """Normalized actions in ``[-1, 1]^2`` for flattened observations ``(B, dim)``."""
        import torch

        with torch.no_grad():
            x = torch.as_tensor((np.asarray(flat, np.float32) - self.mean) / self.std)
            return expand(self.net(x).numpy(), self.compand)

    def predict(self, obs: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        feats = np.asarray(obs["features"])
        single = feats.ndim == 2
        batch = {k: (np.asarray(obs[k])[None] if single else np.asarray(obs[k])) for k in ("features", "visible", "desired")}
        B = batch["features"].shape[0]
        if self._inputs is None or self._inputs.num_envs != B:
            self._inputs, episode_start = AgentInputs(self.spec, B, self.clock), None
        act = self.spec.to_command(self.act_flat(self._inputs(batch, episode_start)))
        self._inputs.act(act)
        return (act[0] if single else act), state

    def save(self, path: str | Path) -> Path:
        """Atomically write the weights, normalization and spec (``torch.save``)."""
        import torch

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        # tensors and plain containers only, so that load_bc can use weights_only=True
        torch.save({"state_dict": self.net.state_dict(), "hidden": [int(h) for h in self.meta.get("hidden", [128, 128])],
                    "clock": bool(self.clock), "spec": dataclasses.asdict(self.spec), "compand": float(self.compand),
                    "mean": torch.as_tensor(np.asarray(self.mean, np.float32)), "std": torch.as_tensor(np.asarray(self.std, np.float32)),
                    "meta": json.loads(json.dumps(self.meta, default=str))}, buf)
        write_bytes(path, buf.getvalue())
        return path


def load_bc(path: str | Path, trust: bool = False) -> BCAgent:
    """Load a :class:`BCAgent` written by :meth:`BCAgent.save`.

    Read with ``torch.load(weights_only=True)``: tensors and plain containers, no code
    runs.  A file holding other pickled objects raises ``ValueError`` unless ``trust``.
    Shipped files are checked against ``vservo_gym/rl/agents/SHA256SUMS``.
    """
    import pickle

    import torch

    from vservo_gym.rl.safe_io import verify_checksum
    from vservo_gym.rl.safe_zip import check_torch_file

    path = Path(path)
    verify_checksum(path, required=is_shipped(path))
    check_torch_file(path)  # sizes from the zip's directory, before torch allocates them
    try:
        d = torch.load(str(path), map_location="cpu", weights_only=not trust)
    except pickle.UnpicklingError as exc:
        raise ValueError(f"{path}: holds pickled objects beyond tensors, refused without trust=True ({str(exc)[:200]})") from None
    except (RuntimeError, EOFError, OSError) as exc:
        raise ValueError(f"{path}: not a readable BC agent ({type(exc).__name__}: {str(exc)[:200]})") from None
    try:
        spec = ObsSpec(**d["spec"])
        clock = bool(d.get("clock", False))
        net = make_net(spec.dim + clock, d["hidden"])
        net.load_state_dict(d["state_dict"])
        mean, std = (np.asarray(d[k], np.float32).reshape(-1) for k in ("mean", "std"))
        c = checks.real(d.get("compand", 0.0), f"{path}: compand", 0.0, 1.0)
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise ValueError(f"{path}: not a BC agent of this project ({type(exc).__name__}: {str(exc)[:200]})") from None
    # an inf std silently zeroes its input, a NaN one makes every action NaN
    if mean.shape != (spec.dim + clock,) or std.shape != mean.shape or not (np.isfinite(mean).all() and np.isfinite(std).all()
                                                                             and (std > 0).all()):
        raise ValueError(f"{path}: normalization must hold {spec.dim + clock} finite means and finite positive stds")
    meta = dict(d.get("meta", {}))
    meta.setdefault("name", path.stem)
    return BCAgent(net, spec, mean, std, meta, clock, c)
