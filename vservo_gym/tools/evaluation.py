"""``vservo-gym evaluate``: batched evaluation of a policy over many seeded episodes.

:func:`evaluate` runs ``episodes`` episodes of ``vservo/Parking-v1`` on the native vector
env (:class:`~vservo_gym.envs.vector.ParkingVectorEnv`) with ``num_envs`` robots at once.

Episode bookkeeping ("waves")
-----------------------------
Episode ``k`` (``k = 0 .. episodes-1``) always runs with seed ``seed + k``, whatever
``num_envs`` is.  The episodes are split into consecutive *waves* of ``num_envs`` (the last
one smaller); each wave starts with ``reset(seed=[seed + k for k in wave])``, which seeds
sub-env ``i`` with its own seed (the vector env then reproduces exactly the single env
reset with that seed), and the policy gets ``episode_start = True`` for every env.  The
wave is stepped until every one of its episodes has terminated or been truncated; a
sub-env whose episode is over keeps stepping (the vector env's next-step autoreset starts
a new episode there) but nothing it does afterwards is recorded.  The policy acts on each
env independently, so the records are the same for any ``num_envs`` (tested).  Wasted
steps are at most those of the longest episode of a wave; with
``terminate_on_success=False`` all episodes run the full ``max_episode_steps`` anyway.

Per-episode record (:class:`EpisodeRecord`): success (``is_success`` at the last step:
position error <= ``position_tol`` and heading error <= ``heading_tol``), whether and when
the tolerance was first reached (``time_to_success``, s), final position error (m) and
heading error (rad, wrapped), steps, failure name, truncation, path length (m, sum of the
camera's displacements), control effort ``sum((v/v_max)^2 + (w/w_max)^2) * dt`` (s) of the
commands actually applied after the speed/acceleration limits, and the fraction of steps
with fewer than 3 measured features.

Example::

    >>> from vservo_gym.tools.evaluation import evaluate
    >>> res = evaluate("analytic", {"scene": "paper", "noise_px": 0.3}, episodes=4,
    ...                num_envs=4, progress=False)                       # doctest: +SKIP
    >>> res.summary()["success_rate"]                                   # doctest: +SKIP

Command line::

    vservo-gym evaluate --policy analytic --scene paper --episodes 100 --noise-px 0.3 \\
        --dropout 0.1 --seed 0 --num-envs 32 --json out.json
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from vservo_gym.policies import registry
from vservo_gym.tools import rollout
from vservo_gym.tools.atomic import check_destination, write_text
from vservo_gym.sim import ParkingConfig
from vservo_gym.tools.argtypes import nonneg_int, positive_int, spec_float
from vservo_gym.vision.pixels import ImageOptions
from vservo_gym.tools.outputs import check_writable, remove_stale_temps
from vservo_gym.tools.policy_env import agent_env_kwargs, check_fits
from vservo_gym.tools.stats import wilson_ci

__all__ = [
    "POLICIES",
    "EpisodeRecord",
    "EvaluationResult",
    "make_policy",
    "evaluate",
    "main",
]

POLICIES = registry.names()  #: the built-in names of every command (the registry's)
LOW_VISIBILITY = rollout.LOW_VISIBILITY  #: a step counts as "low visibility" with fewer measured features than this


# --------------------------------------------------------------------------- records
@dataclass
class EpisodeRecord:
    """Outcome of one episode (see the module docstring for the definitions)."""

    episode: int
    seed: int
    success: bool
    reached: bool
    parked: bool
    time_to_success: float  # s, NaN if never successful
    time_to_reach: float  # s, inf if the tolerance was never reached
    time_to_park: float  # s, inf if never parked
    park_time_bound: float  # s, lower bound on the time to park from the start pose
    final_position_error: float  # m
    final_heading_error: float  # rad, wrapped
    steps: int
    failure: str
    truncated: bool
    path_length: float  # m
    control_effort: float  # s
    low_visibility_fraction: float


SUCCESS_WORDS = {0: "v0: inside the tolerance at one step", 1: "v1: parked, inside the tolerance and stopped for 1 s"}


def version_of(env_kwargs: Mapping[str, Any]) -> int:
    """The env version that ``env_kwargs`` of ``vservo/Parking-v1`` amount to (0: ``success_rule="reached"``)."""
    from vservo_gym import SUCCESS_RULE_OF_VERSION
    from vservo_gym.sim import ParkingConfig

    rule = env_kwargs.get("success_rule", ParkingConfig.success_rule)
    return {r: v for v, r in SUCCESS_RULE_OF_VERSION.items()}.get(rule, 1)


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    a = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"median": None, "p95": None, "mean": None, "max": None}
    return {
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "mean": float(np.mean(a)),
        "max": float(np.max(a)),
    }


@dataclass
class EvaluationResult:
    """Per-episode :attr:`records` plus the run's configuration; :meth:`summary` aggregates."""

    policy: str
    env_kwargs: dict[str, Any]
    seed: int
    num_envs: int
    records: list[EpisodeRecord] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        """One record field over all episodes, e.g. ``res.array("final_position_error")``."""
        return np.array([getattr(r, name) for r in self.records])

    def summary(self) -> dict[str, Any]:
        """Success rate, final errors (median/p95; heading in degrees), time to success over
        the episodes that reached the tolerance, failures by kind (``timeout``: unsuccessful
        at the time limit), and means of the rest."""
        recs = self.records
        n = len(recs)
        failures: dict[str, int] = {}
        for r in recs:  # every unsuccessful episode has a kind: features_lost, collision, or timeout
            kind = r.failure if r.failure != "none" else ("timeout" if not r.success else None)
            if kind is not None:
                failures[kind] = failures.get(kind, 0) + 1
        parked = [r for r in recs if r.parked]
        ratio = [r.time_to_park / r.park_time_bound for r in parked if r.park_time_bound > 0]
        return {
            "episodes": n,
            "version": version_of(self.env_kwargs),
            "successes": int(sum(r.success for r in recs)),
            "success_rate": (sum(r.success for r in recs) / n) if n else None,
            "success_rate_ci95": list(wilson_ci(sum(r.success for r in recs), n)) if n else None,
            "reached_rate": (sum(r.reached for r in recs) / n) if n else None,
            "parked_rate": (len(parked) / n) if n else None,
            "parked_rate_ci95": list(wilson_ci(len(parked), n)) if n else None,
            "time_to_reach_s": _stats([r.time_to_reach for r in recs]),
            "time_to_park_s": _stats([r.time_to_park for r in parked]),
            "park_time_ratio_to_bound": _stats(ratio),
            "parked_position_error_m": _stats([r.final_position_error for r in parked]),
            "parked_heading_error_deg": _stats([abs(math.degrees(r.final_heading_error)) for r in parked]),
            "final_position_error_m": _stats([r.final_position_error for r in recs]),
            "final_heading_error_deg": _stats([abs(math.degrees(r.final_heading_error)) for r in recs]),
            "time_to_success_s": _stats([r.time_to_success for r in recs]),
            "steps": _stats([r.steps for r in recs]),
            "path_length_m": _stats([r.path_length for r in recs]),
            "control_effort_s": _stats([r.control_effort for r in recs]),
            "low_visibility_fraction": _stats([r.low_visibility_fraction for r in recs]),
            "failures": failures,
            "truncated": int(sum(r.truncated for r in recs)),
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "policy": self.policy,
            "env_kwargs": {k: _jsonable(v) for k, v in self.env_kwargs.items()},
            "seed": self.seed,
            "num_envs": self.num_envs,
            "summary": self.summary(),
            "episodes": [asdict(r) for r in self.records],
        }

    def format(self) -> str:
        """Human-readable summary (what the CLI prints)."""
        s = self.summary()
        pos, head, tts = s["final_position_error_m"], s["final_heading_error_deg"], s["time_to_success_s"]
        f = lambda v, scale=1.0, fmt="{:.4g}": "n/a" if v is None else fmt.format(v * scale)  # noqa: E731
        kw = ", ".join(f"{k}={v}" for k, v in self.env_kwargs.items())
        lo, hi = s["success_rate_ci95"] or (None, None)
        tp, ratio = s["time_to_park_s"], s["park_time_ratio_to_bound"]
        lines = [
            f"policy {self.policy} on vservo/Parking-v{s['version']} ({kw}); {s['episodes']} episodes, seeds "
            f"{self.seed}..{self.seed + s['episodes'] - 1}",
            f"success rate        {s['successes']}/{s['episodes']} = {f(s['success_rate'], 100, '{:.1f}')} %"
            f" [95 % CI {f(lo, 100, '{:.1f}')}, {f(hi, 100, '{:.1f}')}] ({SUCCESS_WORDS[s['version']]})",
            f"parked / reached    {f(s['parked_rate'], 100, '{:.1f}')} % parked, {f(s['reached_rate'], 100, '{:.1f}')} % reached "
            f"the tolerance at some step",
            "time to park        " + ("none parked" if tp["median"] is None else
                                        f"median {tp['median']:.1f} s, {ratio['median']:.2f}x its lower bound (over parked episodes)"),
            f"final position err  median {f(pos['median'], 100, '{:.2f}')} cm, p95 {f(pos['p95'], 100, '{:.2f}')} cm",
            f"final heading err   median {f(head['median'], 1, '{:.3f}')} deg, p95 {f(head['p95'], 1, '{:.3f}')} deg",
            f"time to success     median {f(tts['median'], 1, '{:.1f}')} s, p95 {f(tts['p95'], 1, '{:.1f}')} s"
            f"  (over episodes that reached it)",
            f"failures            {s['failures'] or 'none'}; truncated {s['truncated']}",
        ]
        return "\n".join(lines)


def _jsonable(v: Any) -> Any:
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return _jsonable(float(v))
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return repr(v)


# --------------------------------------------------------------------------- policies
def make_policy(name: str, envs: Any, **options: Any) -> Any:
    """The reference policy ``name`` (one of :data:`POLICIES`) for ``envs`` (a native vector env,
    a single env or an :class:`~vservo_gym.policies.EnvParts`): a thin call of the one registry,
    :func:`vservo_gym.policies.make_policy` (each policy's ``from_env`` reads ``dt``, the action
    space and the robot limits of ``envs``); ``options`` go to ``from_env``."""
    return registry.make(name, envs, **options)


PolicyLike = Any  # a name in POLICIES, an object with SB3 predict, or a callable(envs) -> policy


def _resolve_policy(policy: PolicyLike, envs: Any) -> tuple[Any, str]:
    if isinstance(policy, str):
        return make_policy(policy, envs), policy
    if hasattr(policy, "predict"):
        return policy, type(policy).__name__
    if callable(policy):
        pol = policy(envs)
        if not hasattr(pol, "predict"):
            raise ValueError("a policy factory must return an object with predict(obs, state, episode_start, deterministic)")
        return pol, getattr(policy, "__name__", type(pol).__name__)
    raise ValueError(f"policy must be one of {POLICIES}, an object with predict(), or a factory; got {policy!r}")


# --------------------------------------------------------------------------- evaluation
def _make_envs(env_kwargs: Mapping[str, Any], n: int, max_episode_steps: int | None) -> Any:
    import gymnasium as gym

    import vservo_gym  # noqa: F401  (registers the env)

    kw = dict(env_kwargs)
    if max_episode_steps is not None:
        kw["max_episode_steps"] = int(max_episode_steps)
    envs = gym.make_vec(vservo_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    return envs.unwrapped


def _run_wave(policy: Any, envs: Any, seeds: list[int], first_episode: int, records: list[EpisodeRecord],
              on_done: Callable[[], None]) -> None:
    metrics = rollout.EpisodeMetrics()
    rollout.run(policy, envs, seeds, [metrics], on_episode=on_done)
    for r in metrics.records:
        i = r.pop("env")
        records.append(EpisodeRecord(episode=first_episode + i, seed=int(seeds[i]), **r))


def evaluate(policy: PolicyLike, env_kwargs: Mapping[str, Any] | None = None, episodes: int = 100, seed: int = 0,
             num_envs: int = 32, progress: bool = True, max_episode_steps: int | None = None) -> EvaluationResult:
    """Run ``episodes`` episodes, episode ``k`` with seed ``seed + k``; see the module docstring.

    Args:
        policy: ``"analytic"``, ``"oracle"``, ``"pbvs"``; an object with SB3's
            ``predict(obs, state, episode_start, deterministic)`` acting on batched dict
            observations; or a factory ``f(vector_env) -> policy``.
        env_kwargs: keyword arguments of ``vservo/Parking-v1`` (``scene``, ``noise_px``, ...).
        episodes, seed: number of episodes and the first seed.
        num_envs: robots simulated at once (results do not depend on it).
        progress: show a tqdm progress bar (stderr).
        max_episode_steps: truncation (default: the env's 1000 steps = 100 s).

    Raises:
        ValueError: bad arguments or environment parameters.
    """
    env_kwargs = dict(env_kwargs or {})
    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    if int(num_envs) < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs!r}")
    episodes, seed, num_envs = int(episodes), int(seed), int(num_envs)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    B = min(num_envs, episodes)
    records: list[EpisodeRecord] = []
    from vservo_gym.tools.progress import progress_bar

    envs = _make_envs(env_kwargs, B, max_episode_steps)
    try:  # before any episode: an observation the policy cannot read is refused in one line
        pol, name = _resolve_policy(policy, envs)
        check_fits(pol, envs, f"agent {pol.name}" if hasattr(pol, "spec") and isinstance(getattr(pol, "name", None), str) else name)
    except BaseException:
        envs.close()
        raise
    bar = progress_bar(total=episodes, desc=f"{name} episodes", unit="ep", disable=not progress, file=sys.stderr)
    try:
        for first in range(0, episodes, B):
            n = min(B, episodes - first)
            if n != envs.num_envs:
                envs.close()
                envs = _make_envs(env_kwargs, n, max_episode_steps)
                if isinstance(policy, str) or (callable(policy) and not hasattr(policy, "predict")):
                    pol, _ = _resolve_policy(policy, envs)  # the oracle reads this env's state
            _run_wave(pol, envs, [seed + first + i for i in range(n)], first, records, lambda: bar.update(1))
    finally:
        envs.close()
        bar.close()
    records.sort(key=lambda r: r.episode)
    return EvaluationResult(policy=name, env_kwargs=env_kwargs, seed=seed, num_envs=num_envs, records=records)




# --------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    from vservo_gym.sim.scenes import SCENE_NAMES

    p = argparse.ArgumentParser(prog="vservo-gym evaluate",
                                description="Evaluate a policy on vservo/Parking-v1 over seeded episodes.")
    p.add_argument("--policy", default="analytic", metavar="POLICY",
                   help=f"one of {', '.join(POLICIES)}, a shipped agent (needs the rl extra) "
                        "or the path of an agent .zip with its .json (default: analytic)")
    from vservo_gym.envs.benchmark import SETTINGS

    p.add_argument("--benchmark", default=None, choices=sorted(SETTINGS),
                   help="a named benchmark setting (vservo_gym.envs.benchmark): its env kwargs replace --scene, "
                        "--noise-px and --dropout (an agent keeps its sensor: observation kind, image size), and the "
                        "default --seed becomes its test seed 20,000,000")
    p.add_argument("--scene", default=None, choices=SCENE_NAMES, help="scene (default: paper; an agent's own scene for an agent)")
    p.add_argument("--episodes", type=positive_int, default=100, help="number of episodes (default: 100)")
    p.add_argument("--noise-px", type=spec_float(ParkingConfig, "noise_px"), default=None, help="pixel noise std (default: 0.3; an agent's own)")
    p.add_argument("--observation", default=None, choices=("features", "frontend"),
                   help="what the policy sees: 'features' (exact projections + noise, the default) or 'frontend' "
                        "(measured on rendered camera images by the colour-threshold front-end)")
    p.add_argument("--image-noise", type=spec_float(ImageOptions, "noise_std"), default=None,
                   help="with --observation frontend: the camera's pixel noise std in grey levels (default: 0)")
    p.add_argument("--blur", type=spec_float(ImageOptions, "blur_sigma"), default=None,
                   help="with --observation frontend: Gaussian blur sigma of the camera image in px (default: 0)")
    p.add_argument("--dropout", type=spec_float(ParkingConfig, "dropout"), default=None,
                   help="per-feature, per-frame dropout probability (default: 0; an agent's own)")
    p.add_argument("--env-version", type=int, choices=(0, 1), default=1,
                   help="the env version: 1 (default) succeeds when parked (inside the tolerance and stopped for 1 s), "
                        "0 at any one step inside the tolerance (the published v0 numbers)")
    p.add_argument("--no-terminate-on-success", action="store_true",
                   help="run every episode to the time limit instead of ending it on success")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help="truncate episodes after this many steps (default: the env's 1000 = 100 s)")
    p.add_argument("--seed", type=nonneg_int, default=None,
                   help="seed of episode 0; episode k uses seed+k (default: 0, or the test seed 20,000,000 with --benchmark or an agent)")
    p.add_argument("--num-envs", type=positive_int, default=32, help="robots simulated at once (default: 32)")
    p.add_argument("--json", metavar="PATH", default=None,
                   help="also write the summary and per-episode records here (its folder is created and probed before the episodes)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def agent_for(p: argparse.ArgumentParser, policy: str, agents: Any) -> Any:
    """``None`` for a built-in ``--policy`` name, else the agent it names (shipped, or a
    ``.zip`` path) loaded by the ``agents`` hook; anything else is a parser error (exit 2)."""
    if policy in POLICIES:
        return None
    if agents is None or not agents.known(policy):
        names = list(POLICIES) + (agents.names() if agents is not None else [])
        p.error(f"--policy {policy!r}: choose one of {', '.join(names)}, or give an agent's .zip path")
    try:
        return agents.load(policy)
    except (ImportError, FileNotFoundError, ValueError) as exc:
        p.error(f"--policy {policy!r}: {exc}")


def trained_version(agent: Any) -> int:
    """The env version an agent was trained on: its sidecar's ``env_id`` (``...-v0``), else its
    env kwargs' ``success_rule``; agents from before v1 named ``vservo/Parking-v0``."""
    import vservo_gym

    meta = getattr(agent, "meta", None) or {}
    v = vservo_gym.env_version(str(meta.get("env_id", getattr(agent, "env_id", ""))))
    return v if v is not None else version_of(getattr(agent, "env_kwargs", {}) or {})


def warn_version(name: str, trained: int, evaluated: int) -> None:
    """The one-line warning when an agent is evaluated under another env version than it was trained on."""
    if trained != evaluated:
        print(f"warning: agent {name} was trained on v{trained} ({SUCCESS_WORDS[trained]}) and is evaluated on "
              f"v{evaluated} ({SUCCESS_WORDS[evaluated]})", file=sys.stderr)


def _policy_and_kwargs(p: argparse.ArgumentParser, args: argparse.Namespace, agents: Any) -> tuple[PolicyLike, dict[str, Any], int]:
    """The policy, env kwargs and first seed of the command line (an agent brings its own env kwargs)."""
    from vservo_gym import SUCCESS_RULE_OF_VERSION
    from vservo_gym.envs.benchmark import SETTINGS, TEST_SEED

    agent = agent_for(p, args.policy, agents)
    if agent is not None:  # its own env (shown), or the benchmark's with the agent's sensor
        try:
            env_kwargs = agent_env_kwargs(agent, getattr(agent, "name", args.policy), args.benchmark)
        except ValueError as exc:
            p.error(f"--policy {args.policy!r}: {exc}")
    else:
        env_kwargs = SETTINGS[args.benchmark].kwargs() if args.benchmark is not None else {"scene": "paper", "noise_px": 0.3, "dropout": 0.0}
    for key, value in (("scene", args.scene), ("noise_px", args.noise_px), ("dropout", args.dropout), ("observation", args.observation)):
        if value is not None:
            env_kwargs[key] = value
    if args.image_noise is not None or args.blur is not None:
        if env_kwargs.get("observation") != "frontend":
            p.error("--image-noise and --blur need --observation frontend")
        import dataclasses

        from vservo_gym.vision.pixels import ImageOptions

        base = env_kwargs.get("image_options", ImageOptions())
        env_kwargs["image_options"] = dataclasses.replace(base, noise_std=args.image_noise if args.image_noise is not None else base.noise_std,
                                                          blur_sigma=args.blur if args.blur is not None else base.blur_sigma)
    env_kwargs["success_rule"] = SUCCESS_RULE_OF_VERSION[args.env_version]
    if agent is None:
        policy: PolicyLike = args.policy
    else:
        warn_version(getattr(agent, "name", args.policy), trained_version(agent), args.env_version)

        def policy(envs: Any) -> Any:
            return agent

        policy.__name__ = f"agent {getattr(agent, 'name', args.policy)}"  # the label of one-line errors
    seed = args.seed if args.seed is not None else (TEST_SEED if args.benchmark is not None or agent is not None else 0)
    return policy, env_kwargs, seed


def main(argv: list[str] | None = None, agents: Any = None) -> int:
    """``vservo-gym evaluate``; ``agents``: the hook of :class:`vservo_gym.rl.zoo.AgentPolicies`."""
    p = build_parser()
    args = p.parse_args(argv)
    if args.json is not None:
        try:  # before the work: an empty path, a folder, a pipe or a device is refused now
            check_destination(args.json)
        except ValueError as exc:
            p.error(f"--json: {exc}")
    policy, env_kwargs, seed = _policy_and_kwargs(p, args, agents)
    env_kwargs["terminate_on_success"] = not args.no_terminate_on_success
    if args.json is not None:
        try:  # a probe write where the result will go (its folder created): /proc/nope fails now, not after the episodes
            check_writable(args.json, "--json")
        except ValueError as exc:
            p.error(str(exc))
    try:
        res = evaluate(policy, env_kwargs, args.episodes, seed=seed, num_envs=args.num_envs,
                       progress=not args.no_progress, max_episode_steps=args.max_steps)
    except (ValueError, TypeError) as exc:
        print(f"vservo-gym evaluate: error: {exc}", file=sys.stderr)
        return 2
    if not isinstance(policy, str):
        res.policy = args.policy
    print(res.format())
    if args.json is not None:
        remove_stale_temps(args.json)  # left by a run killed while writing (a SIGKILL cannot be caught)
        try:
            write_text(args.json, json.dumps(_jsonable(res.to_dict()), indent=2, allow_nan=False) + "\n")
        except OSError as exc:
            print(f"vservo-gym evaluate: error: cannot write --json {args.json!r}: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
