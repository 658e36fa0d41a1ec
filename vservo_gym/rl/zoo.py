"""Load shipped (or any trained) agents as policies on the raw env observation.

``load(name="ppo")`` reads ``vservo_gym/rl/agents/<name>.zip`` (an SB3 model, shipped with
the package) and its sidecar ``<name>.json`` (algorithm, env id and kwargs it was trained on,
the :class:`~vservo_gym.rl.obs.ObsSpec`, the ``VecNormalize`` observation statistics), and
returns an :class:`Agent` whose ``predict`` has Stable-Baselines3's signature but takes the
**raw** ``vservo/Parking-v1`` dict observation (``features`` ``(N, 2)`` or ``(B, N, 2)``,
``visible``, ``desired``) and returns ``(v, w)`` in the env's units (m/s, rad/s), like
:mod:`vservo_gym.policies`.  No network.  Needs the ``rl`` extra (torch, Stable-Baselines3),
imported by :func:`load` only.

Example::

    >>> import gymnasium as gym, vservo_gym
    >>> from vservo_gym.rl.zoo import load
    >>> agent = load("ppo_park", "baselines/candidates/ppo_park.zip")  # doctest: +SKIP
    >>> env = gym.make("vservo/Parking-v1", scene="random")   # doctest: +SKIP
    >>> obs, info = env.reset(seed=20_000_000)                # doctest: +SKIP
    >>> action, _ = agent.predict(obs, episode_start=True)   # doctest: +SKIP

The agent keeps, per env, the command it last applied (an input of the network) and, for
agents with ``motion`` inputs, the last motion estimate (:class:`~vservo_gym.rl.motion.MotionTracker`);
it resets that memory where ``episode_start[b]`` is true, when the batch size changes, or on
:meth:`Agent.reset`.  Without ``episode_start`` a call continues the current episode:
call :meth:`Agent.reset` (or pass ``episode_start=True``) at the start of each episode.

:func:`evaluate` (``vservo-gym evaluate --policy PATH.zip --benchmark benchmark`` on the command line) runs an
agent on the benchmark's test seeds (from 20,000,000; :mod:`vservo_gym.envs.benchmark`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from vservo_gym.envs.benchmark import TEST_SEED
from vservo_gym.policies.base import require_feature_keys
from vservo_gym.rl.obs import AgentInputs, ObsSpec
from vservo_gym.rl import shipped as _shipped
from vservo_gym.rl.shipped import AGENTS_DIR, is_shipped, shipped_agents, shipped_bc_agents

__all__ = ["Agent", "load", "load_agent", "save_sidecar", "evaluate", "AGENTS_DIR", "shipped_agents", "shipped_bc_agents"]

_ALGOS = ("ppo", "sac", "td3", "a2c", "ddpg")


def load_agent(name: str, agents_dir: str | Path | None = None) -> Any:
    """Any agent by name or path: ``<name>.pt`` or ``<name>.zip`` in ``agents_dir`` when given and
    present there, else a shipped one, else the file ``name``; an SB3 ``.zip`` (:func:`load`) or a
    BC ``.pt`` (:func:`vservo_gym.rl.bc.load_bc`)."""
    from vservo_gym.rl.bc import load_bc

    if agents_dir is not None:
        d = Path(agents_dir)
        if (d / f"{name}.pt").is_file():
            return load_bc(d / f"{name}.pt")
        if (d / f"{name}.zip").is_file():
            return load(name, d)
    if name in shipped_bc_agents():
        return load_bc(_shipped.AGENTS_DIR / f"{name}.pt")
    if name.endswith(".pt"):
        return load_bc(name)
    if name in shipped_agents():
        return load(name)
    return load(Path(name).stem, name)


class Agent:
    """A trained SB3 model as a policy on raw observations (see the module docstring).

    Attributes: ``name``, ``algo``, ``env_id``, ``env_kwargs`` (what it was trained on),
    ``spec`` (:class:`ObsSpec`), ``model`` (the SB3 model), ``meta`` (the sidecar dict).
    """

    def __init__(self, model: Any, spec: ObsSpec, obs_rms: dict[str, Any] | None = None, meta: dict[str, Any] | None = None) -> None:
        self.model, self.spec = model, spec
        self.meta = dict(meta or {})
        self.name = self.meta.get("name", "agent")
        self.algo = self.meta.get("algo", type(model).__name__.lower())
        self.env_id = self.meta.get("env_id", "vservo/Parking-v1")
        self.env_kwargs: dict[str, Any] = dict(self.meta.get("env_kwargs", {}))
        self.obs_rms = obs_rms  #: the VecNormalize observation statistics (mean, var, epsilon, clip_obs) or None
        if obs_rms is not None:
            self._mean = np.asarray(obs_rms["mean"], np.float64)
            self._std = np.sqrt(np.asarray(obs_rms["var"], np.float64) + float(obs_rms.get("epsilon", 1e-8)))
            self._clip = float(obs_rms.get("clip_obs", 10.0))
        else:
            self._mean = None
        self._inputs: AgentInputs | None = None

    def reset(self) -> None:
        """Forget the per-env memory (last commands, motion estimates): the next call starts episodes."""
        self._inputs = None

    def normalize(self, flat: np.ndarray) -> np.ndarray:
        """Apply the training ``VecNormalize`` observation statistics."""
        if self._mean is None:
            return flat.astype(np.float32)
        return np.clip((flat - self._mean) / self._std, -self._clip, self._clip).astype(np.float32)

    def predict(
        self,
        obs: dict[str, np.ndarray],
        state: Any = None,
        episode_start: np.ndarray | bool | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """``(action, state)``: ``action`` ``(2,)`` or ``(B, 2)`` float32 ``(v, w)`` in env units."""
        require_feature_keys(obs, f"agent {self.name!r}")
        feats = np.asarray(obs["features"])
        if feats.shape[-2:] != (self.spec.n_features, 2):
            raise ValueError(f"agent {self.name!r}'s network takes n_features={self.spec.n_features}, but the observation's "
                             f"features have shape {feats.shape} (expected (..., {self.spec.n_features}, 2))")
        single = feats.ndim == 2
        batch = {k: (np.asarray(v)[None] if single else np.asarray(v)) for k, v in obs.items() if k in ("features", "visible", "desired")}
        B = batch["features"].shape[0]
        if self._inputs is None or self._inputs.num_envs != B:
            self._inputs, episode_start = AgentInputs(self.spec, B), None
        flat = self.normalize(self._inputs(batch, episode_start))
        act, _ = self.model.predict(flat, deterministic=deterministic)
        act = self.spec.to_command(np.asarray(act, np.float32).reshape(B, 2))
        self._inputs.act(act)
        return (act[0] if single else act), state

    def __repr__(self) -> str:
        return f"Agent(name={self.name!r}, algo={self.algo!r}, env_id={self.env_id!r}, obs_dim={self.spec.dim})"


def _resolve(name: str, path: str | Path | None) -> tuple[Path, Path]:
    if path is None:
        zip_path = _shipped.AGENTS_DIR / f"{name}.zip"
    else:
        p = Path(path)
        zip_path = p if p.suffix == ".zip" else (p / f"{name}.zip" if p.is_dir() else p.with_suffix(".zip"))
    return zip_path, zip_path.with_suffix(".json")


def _read_sidecar(meta_path: Path) -> dict[str, Any]:
    from vservo_gym.rl.safe_zip import read_json

    try:
        raw = meta_path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{meta_path}: cannot be read ({exc})") from None
    if len(raw) > 16 << 20:  # a sidecar is a few kB of settings
        raise ValueError(f"{meta_path}: {len(raw) >> 20} MB is not an agent sidecar (over 16 MB)")
    meta = read_json(raw, str(meta_path))
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_path}: expected a JSON object, got {type(meta).__name__}")
    missing = [k for k in ("algo", "obs_spec") if k not in meta]
    if missing:
        raise ValueError(f"{meta_path}: missing {missing}; an agent sidecar holds algo, env_id, env_kwargs, obs_spec")
    if not isinstance(meta["algo"], str) or meta["algo"].lower() not in _ALGOS:
        raise ValueError(f"unknown algorithm {meta['algo']!r} in {meta_path}; known: {_ALGOS}")
    for key, kind in (("env_id", str), ("env_kwargs", dict), ("policy_kwargs", dict), ("name", str)):
        if key in meta and not isinstance(meta[key], kind):
            raise ValueError(f"{meta_path}: {key} must be a {kind.__name__}, got {type(meta[key]).__name__}")
    return meta


def _obs_spec(meta: dict[str, Any], meta_path: Path) -> ObsSpec:
    if not isinstance(meta["obs_spec"], dict):
        raise ValueError(f"{meta_path}: obs_spec must be an object")
    try:
        return ObsSpec(**meta["obs_spec"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{meta_path}: bad obs_spec ({exc})") from None


def _obs_rms(meta: dict[str, Any], dim: int, meta_path: Path) -> dict[str, Any] | None:
    rms = meta.get("obs_rms")
    if rms is None:
        return None
    try:
        mean, var = np.asarray(rms["mean"], np.float64), np.asarray(rms["var"], np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{meta_path}: bad obs_rms ({type(exc).__name__}: {exc})") from None
    if mean.shape != (dim,) or var.shape != (dim,) or not (np.isfinite(mean).all() and np.isfinite(var).all() and (var >= 0).all()):
        raise ValueError(f"{meta_path}: obs_rms must hold {dim} finite means and variances >= 0 (the obs_spec's size)")
    from vservo_gym.vision import checks

    try:
        return {"mean": mean, "var": var, "epsilon": checks.real(rms.get("epsilon", 1e-8), "obs_rms.epsilon", 0, 1, low_open=True),
                "clip_obs": checks.real(rms.get("clip_obs", 10.0), "obs_rms.clip_obs", 0, 1e6, low_open=True)}
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{meta_path}: {exc}") from None


def load(name: str = "ppo", path: str | Path | None = None, device: str = "cpu", trust: bool = False) -> Agent:
    """Load agent ``name`` from :data:`AGENTS_DIR` (``<name>.zip`` + ``<name>.json``), or from
    ``path`` (a ``.zip`` file, or a folder holding ``<name>.zip``).

    No code from the files runs (:func:`vservo_gym.rl.safe_io.load_model`): the weights are
    read as tensors, the policy and spaces rebuilt from the JSON sidecar.  Shipped agents
    are checked against ``AGENTS_DIR/SHA256SUMS``; a user folder's files are checked
    when it has one.  ``trust=True`` uses SB3's unpickling loader instead.

    Raises ``FileNotFoundError`` (listing the shipped agents) when the files are missing,
    ``ValueError`` naming the file when one is corrupted or the two disagree.
    """
    import gymnasium as gym

    from vservo_gym.rl.safe_io import load_model, policy_kwargs_from_json, read_zip_data, saved_shape, verify_checksum

    zip_path, meta_path = _resolve(name, path)
    if not zip_path.is_file() or not meta_path.is_file():
        raise FileNotFoundError(f"agent {name!r}: need {zip_path} and {meta_path}; shipped agents: {shipped_agents()}")
    shipped = is_shipped(zip_path)
    for p in (zip_path, meta_path):
        verify_checksum(p, required=shipped)
    meta = _read_sidecar(meta_path)
    if meta.get("kind") == "pixels":  # a CNN agent on the camera images (vservo_gym.rl.pixels)
        from vservo_gym.rl.pixels import load_pixel_agent

        return load_pixel_agent(zip_path, device, trust=trust)
    spec = _obs_spec(meta, meta_path)
    data = read_zip_data(zip_path)
    shape = saved_shape(data, "observation_space")
    if shape is not None and shape != (spec.dim,):
        raise ValueError(f"{meta_path}: its obs_spec makes {spec.dim} inputs (n_features={spec.n_features}), "
                         f"but the network in {zip_path} takes {shape}")
    obs_rms = _obs_rms(meta, spec.dim, meta_path)
    algo = str(meta["algo"]).lower()
    import stable_baselines3 as sb3

    rebuild: dict[str, Any] = {}
    if isinstance(meta.get("policy_kwargs"), dict):
        try:
            rebuild["policy_kwargs"] = policy_kwargs_from_json(meta["policy_kwargs"])
        except ValueError as exc:
            raise ValueError(f"{meta_path}: {exc}") from None
    obs_space = gym.spaces.Box(-np.inf, np.inf, (spec.dim,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    model = load_model(getattr(sb3, algo.upper()), zip_path, observation_space=obs_space, action_space=act_space,
                       rebuild=rebuild, trust=trust, device=device)
    meta.setdefault("name", name)
    return Agent(model, spec, obs_rms, meta)


def save_sidecar(zip_path: str | Path, algo: str, env_id: str, env_kwargs: dict[str, Any], spec: ObsSpec, vecnorm: Any = None,
                 policy_kwargs: dict[str, Any] | None = None, **extra: Any) -> Path:
    """Write (atomically) the ``.json`` next to ``zip_path`` that :func:`load` needs
    (``vecnorm``: a ``VecNormalize`` whose observation statistics are stored, or ``None``;
    ``policy_kwargs``: the network's, stored as JSON so that loading needs no pickle)."""
    from dataclasses import asdict

    from vservo_gym.tools.atomic import write_text

    from vservo_gym.rl.safe_io import jsonable_policy_kwargs

    meta: dict[str, Any] = {"algo": algo, "env_id": env_id, "env_kwargs": env_kwargs, "obs_spec": asdict(spec), **extra}
    if policy_kwargs is not None:
        meta["policy_kwargs"] = jsonable_policy_kwargs(policy_kwargs)
    if vecnorm is not None and getattr(vecnorm, "norm_obs", False):
        rms = vecnorm.obs_rms
        meta["obs_rms"] = {"mean": rms.mean.tolist(), "var": rms.var.tolist(), "epsilon": vecnorm.epsilon, "clip_obs": vecnorm.clip_obs}
    out = Path(zip_path).with_suffix(".json")
    write_text(out, json.dumps(meta, indent=1, default=str))
    return out


def evaluate(
    agent: Any,
    n_episodes: int = 100,
    seed: int = TEST_SEED,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int = 50,
    deterministic: bool = True,
) -> dict[str, Any]:
    """Run ``n_episodes`` held-out episodes (seeds ``seed .. seed + n_episodes - 1``, one
    episode per seed) of ``vservo/Parking-v1`` on the native vector env and return
    ``success_rate``, median final ``position_error`` (m) / ``heading_error`` (deg), the
    failure counts and the per-episode arrays.  ``agent``: anything with the ``predict``
    signature on raw observations (an :class:`Agent`, a :mod:`vservo_gym.policies` policy)."""
    import gymnasium as gym

    from vservo_gym.tools.rollout import EpisodeMetrics, run

    kw = dict(getattr(agent, "env_kwargs", {}) or {}) if env_kwargs is None else dict(env_kwargs)
    records: list[dict[str, Any]] = []
    for start in range(0, n_episodes, n_envs):
        B = min(n_envs, n_episodes - start)
        envs = gym.make_vec("vservo/Parking-v1", num_envs=B, vectorization_mode="vector_entry_point", **kw)
        metrics = EpisodeMetrics()
        run(agent, envs.unwrapped, [seed + start + i for i in range(B)], [metrics], deterministic=deterministic)
        envs.close()
        records += sorted(metrics.records, key=lambda r: r["env"])
    succ = [r["success"] for r in records]
    pos = [r["final_position_error"] for r in records]
    head = [float(np.rad2deg(abs(r["final_heading_error"]))) for r in records]
    # failure kinds of the unsuccessful episodes only; an episode cut by the time limit is a "timeout"
    fail = [("timeout" if r["failure"] == "none" else r["failure"]) for r in records if not r["success"]]
    lengths = [r["steps"] for r in records]
    names, counts = np.unique(np.asarray(fail, dtype=str), return_counts=True)
    return {
        "n_episodes": n_episodes,
        "seeds": [seed, seed + n_episodes - 1],
        "success_rate": float(np.mean(succ)),
        "median_position_error": float(np.median(pos)),
        "median_heading_error_deg": float(np.median(head)),
        "mean_length": float(np.mean(lengths)),
        "failures": dict(zip(names.tolist(), counts.tolist())),
        "is_success": succ,
        "position_error": pos,
        "heading_error_deg": head,
    }


class AgentPolicies:
    """The hook through which ``vservo-gym evaluate`` / ``demo`` take trained agents
    (``--policy ppo`` or ``--policy path/to/agent.zip``): the tools layer cannot import this
    one, so :mod:`vservo_gym.cli` passes it in."""

    @staticmethod
    def names() -> list[str]:
        return shipped_agents() + shipped_bc_agents()

    @staticmethod
    def known(name: str) -> bool:
        return name in AgentPolicies.names() or (name.endswith((".zip", ".pt")) and Path(name).is_file())

    @staticmethod
    def load(name: str) -> Any:
        """The agent named ``name`` (shipped) or stored at ``name`` (a ``.zip`` with its ``.json``, or a BC ``.pt``)."""
        return load_agent(name)
