"""``vservo-gym demo``: roll out one policy in ``vservo/Parking-v1`` and write what it saw.

Writes, under ``--out`` (default ``outputs/demo``):

* without ``--video``: ``frame_00000.png``, ``frame_00010.png``, ... (every ``--every``-th
  step, step 0 is the frame after reset) and ``final.png``;
* with ``--video``: ``<scene>_<policy>_seed<seed>.mp4`` (via
  :class:`gymnasium.wrappers.RecordVideo`) and ``final.png``;
* ``summary.json`` with the final errors, and prints the same as one line.

Every file is written to a temporary name in the output folder and moved into place with
:func:`os.replace`, so an interrupted run never leaves a half-written result file.

Policies: ``analytic`` -- :class:`vservo_gym.policies.AnalyticPolicy` (the paper's
estimator + controller, image only); ``oracle`` -- :class:`vservo_gym.policies.OraclePolicy`
(the same controller on the true state); ``random`` -- uniform samples of the action space
(seeded with ``--seed``); ``zero`` -- ``(0, 0)``.

Example::

    vservo-gym demo --policy analytic --steps 1000 --video --out outputs/demo
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import uuid
from typing import Any

import numpy as np

from vservo_gym.policies import registry
from vservo_gym.sim import ParkingConfig
from vservo_gym.tools.argtypes import spec_float
from vservo_gym.tools.atomic import write_bytes

POLICIES = registry.names()  #: the registry's names, as vservo_gym.tools.evaluation.POLICIES


class PolicyUnavailable(RuntimeError):
    """The requested policy cannot be built (e.g. its module is not importable)."""


def write_png(path: str, rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` uint8 RGB image as PNG, atomically."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError(f"PNG encoding failed for {path}")
    write_bytes(path, buf.tobytes())


def write_gif(path: str, frames: list[np.ndarray], fps: float = 10.0) -> str:
    """Write RGB ``frames`` as a looping animated GIF (Pillow), atomically."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    images = [Image.fromarray(f) for f in frames]
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / max(fps, 0.1)), loop=0)
    write_bytes(path, buf.getvalue())
    return path


# --------------------------------------------------------------------------- policies
def make_policy(name: str, env, seed: int | None = None, agent: Any = None):
    """``(reset, act)`` for the policy ``name`` (one of :data:`POLICIES`, built by the one
    registry :func:`vservo_gym.policies.make_policy`; ``random`` seeded with ``seed``), or
    ``agent``, a loaded :class:`vservo_gym.rl.zoo.Agent`: ``reset()`` at episode start, ``act(obs) -> action``."""
    if agent is not None:
        policy = agent
    elif name not in POLICIES:
        raise PolicyUnavailable(f"unknown policy {name!r}; choose from {POLICIES}")
    else:
        policy = registry.make(name, env, **({"seed": seed} if name == "random" else {}))

    from vservo_gym.tools.policy_env import check_fits

    try:  # before the episode: the planner on observation="image" is refused here, not by a KeyError
        check_fits(policy, env, f"agent {agent.name}" if agent is not None and hasattr(agent, "name") else f"policy {name}")
    except ValueError as exc:
        raise PolicyUnavailable(str(exc)) from None

    def act(obs):
        return np.asarray(policy.predict(obs, deterministic=True)[0])

    return policy.reset, act


# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    try:
        from vservo_gym.sim.scenes import SCENE_NAMES
    except ImportError:  # pragma: no cover
        SCENE_NAMES = None
    p = argparse.ArgumentParser(prog="vservo-gym demo", description="Roll out one policy in vservo/Parking-v1 and write what it saw: "
                                "PNG frames of the camera image and the map (or an mp4 with --video), final.png and summary.json.")
    p.add_argument("--scene", default=None, choices=SCENE_NAMES, help="scene name (default: paper; an agent's own scene for an agent)")
    p.add_argument("--policy", default="analytic", metavar="POLICY",
                   help=f"one of {', '.join(POLICIES)}, a shipped agent (needs the rl extra) or an agent .zip path (default: analytic)")
    p.add_argument("--seed", type=int, default=0, help="episode seed, >= 0 (default: 0)")
    p.add_argument("--steps", type=int, default=1000, help="maximum number of steps, 10 per second (default: 1000)")
    p.add_argument("--out", default=os.path.join("outputs", "demo"), help="output folder (default: outputs/demo)")
    p.add_argument("--video", action="store_true", help="write an mp4 instead of PNG frames")
    p.add_argument("--every", type=int, default=10, help="PNG frame every k-th step (default: 10)")
    p.add_argument("--noise-px", type=spec_float(ParkingConfig, "noise_px"), default=None, help="pixel noise std (env default if unset)")
    p.add_argument("--dropout", type=spec_float(ParkingConfig, "dropout"), default=None,
                   help="per-feature, per-frame dropout probability (env default if unset)")
    p.add_argument("--observation", default=None, choices=("features", "frontend", "image", "image+frontend"),
                   help="what the policy sees (default: features); the pixel modes write the camera view the policy sees "
                        "(frontend: detected centroids as white crosses over the true projections as black circles)")
    p.add_argument("--gif", action="store_true", help="also write <stem>.gif: every --every-th frame at half size (needs Pillow)")
    return p


def _remove_stale_video_folders(out: str) -> None:
    """RecordVideo's folders of demos killed before the end (a live demo's is newer than this process)."""
    from vservo_gym.tools.outputs import STARTED

    for e in os.scandir(out):
        if e.name.startswith(".tmp-video-") and e.is_dir(follow_symlinks=False) and e.stat().st_mtime < STARTED:
            shutil.rmtree(e.path, ignore_errors=True)


def _env_kwargs(parser: argparse.ArgumentParser, args: argparse.Namespace, agent: Any) -> dict[str, Any]:
    """The env of the demo: an agent's own (its sidecar's id and kwargs, shown) with the options on top."""
    import vservo_gym  # noqa: F401  (registers the envs)

    kwargs: dict[str, Any] = {}
    if agent is not None:
        from vservo_gym.tools.policy_env import agent_env_kwargs

        try:
            kwargs = agent_env_kwargs(agent, getattr(agent, "name", args.policy))
        except ValueError as exc:
            parser.error(f"--policy {args.policy!r}: {exc}")
    kwargs["scene"] = args.scene or kwargs.get("scene", "paper")
    args.scene = kwargs["scene"]
    for key, value in (("noise_px", args.noise_px), ("dropout", args.dropout), ("observation", args.observation)):
        if value is not None:
            kwargs[key] = value
    return kwargs


def main(argv: list[str] | None = None, agents: Any = None) -> int:
    """``vservo-gym demo``; ``agents``: the hook of :class:`vservo_gym.rl.zoo.AgentPolicies`."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from vservo_gym.tools.evaluation import agent_for

    if args.steps < 1 or args.every < 1:
        parser.error("--steps and --every must be >= 1")
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        parser.error(f"--out {args.out!r} exists and is not a folder (frames and summary.json are written into a folder)")
    if args.video:
        try:  # gymnasium's RecordVideo would fail at the end pointing to gymnasium[other]; the project's extra is video
            import moviepy  # noqa: F401
        except ImportError:
            parser.error('--video needs moviepy: pip install "vservo-gym[video]" (or write PNG frames without --video)')
    agent = agent_for(parser, args.policy, agents)
    kwargs = _env_kwargs(parser, args, agent)
    try:  # a probe write into --out (created): /proc/x is refused now, in one line
        from vservo_gym.tools.outputs import check_folder

        check_folder(args.out, "--out", ("summary.json", "final.png"))
    except ValueError as exc:
        parser.error(str(exc))

    import gymnasium as gym

    try:
        env = gym.make("vservo/Parking-v1", render_mode="rgb_array", max_episode_steps=args.steps, **kwargs)
    except ValueError as exc:
        print(f"vservo-gym demo: {exc}", file=sys.stderr)
        return 2

    try:  # before the output folder fills: a policy that cannot act on this env is one line
        reset_policy, act = make_policy(args.policy, env, args.seed, agent)
    except PolicyUnavailable as exc:
        env.close()
        print(f"vservo-gym demo: {exc}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    stem = f"{args.scene}_{os.path.basename(args.policy).removesuffix('.zip')}_seed{args.seed}"
    video_tmp = None
    _remove_stale_video_folders(args.out)
    if args.video:
        # a fresh name (RecordVideo creates the folder and warns if it already exists)
        video_tmp = os.path.join(args.out, f".tmp-video-{os.getpid()}-{uuid.uuid4().hex[:8]}")
        env = gym.wrappers.RecordVideo(env, video_tmp, episode_trigger=lambda ep: ep == 0,
                                       name_prefix=stem, disable_logger=True)
    try:
        obs, info = env.reset(seed=args.seed)
        reset_policy()
        written: list[str] = []

        gif_frames: list[np.ndarray] = []

        def save(step: int) -> None:
            frame = env.unwrapped.render()
            if args.gif:
                gif_frames.append(frame[::2, ::2].copy())
            if args.video:
                return
            path = os.path.join(args.out, f"frame_{step:05d}.png")
            write_png(path, frame)
            written.append(path)

        save(0)
        steps, total_reward = 0, 0.0
        terminated = truncated = False
        while not (terminated or truncated):
            action = act(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            total_reward += float(reward)
            if steps % args.every == 0 and (args.gif or not args.video):
                save(steps)
        final = os.path.join(args.out, "final.png")
        write_png(final, env.unwrapped.render())
        written.append(final)
        if args.gif:
            written.append(write_gif(os.path.join(args.out, f"{stem}.gif"), gif_frames, fps=10 / args.every * 4))
    finally:
        env.close()  # RecordVideo flushes the mp4 here

    if video_tmp is not None:
        mp4s = sorted(f for f in os.listdir(video_tmp) if f.endswith(".mp4"))
        if mp4s:
            dest = os.path.join(args.out, f"{stem}.mp4")
            os.replace(os.path.join(video_tmp, mp4s[0]), dest)
            written.append(dest)
        shutil.rmtree(video_tmp, ignore_errors=True)

    summary = {
        "scene": args.scene,
        "policy": args.policy,
        "seed": args.seed,
        "steps": steps,
        "time": info.get("time"),
        "success": bool(info.get("is_success", False)),
        "failure": info.get("failure"),
        "position_error": info.get("position_error"),
        "heading_error_deg": float(np.rad2deg(info.get("heading_error", np.nan))),
        "return": total_reward,
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "files": [os.path.basename(p) for p in written],
    }
    write_bytes(os.path.join(args.out, "summary.json"), (json.dumps(summary, indent=2) + "\n").encode())
    n_png = sum(p.endswith(".png") for p in written)
    extra = f", {os.path.basename(written[-1])}" if args.video and written[-1].endswith(".mp4") else ""
    print(
        f"demo {args.scene}/{args.policy} seed={args.seed}: success={summary['success']} "
        f"failure={summary['failure']} steps={steps} t={summary['time']:.1f}s "
        f"position_error={summary['position_error']:.4f}m heading_error={summary['heading_error_deg']:+.2f}deg "
        f"-> {args.out} ({n_png} PNG{extra})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
