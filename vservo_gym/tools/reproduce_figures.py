"""The figures of ``vservo-gym reproduce`` (:mod:`vservo_gym.tools.reproduce`): matplotlib (Agg),
each written atomically as PNG; the numbers refer to the paper's figures (Zhang, Fang, Liu,
T-RO 2011, Figs. 2, 3, 5-9)."""
from __future__ import annotations

import io
import sys
from typing import Any

import numpy as np

from vservo_gym.tools.atomic import write_bytes
from vservo_gym.tools.paper_trace import Trace

#: the paper's targets, drawn on the figures and checked by :mod:`vservo_gym.tools.reproduce`
POSITION_TARGET_M = 0.01  #: statistics target: final position error <= 1 cm ...
HEADING_TARGET_DEG = 0.5  #: ... and heading error <= 0.5 deg ...
ROTATION_TARGET_DEG = 0.3  #: rotation experiment: estimation error <= 0.3 deg at every frame

__all__ = ["fig_trajectory", "fig_image", "fig_u", "fig_errors", "fig_controls", "fig_rotation", "fig_stats"]


def _plt():
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    write_bytes(path, buf.getvalue())
    return path


def fig_trajectory(tr: Trace, path: str, title: str) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.plot(tr.pose[:, 0], tr.pose[:, 1], "b-", lw=1.5, label="camera path")
    for k in np.linspace(0, len(tr.pose) - 1, 12).astype(int):
        x, y, h = tr.pose[k]
        ax.arrow(x, y, 0.18 * np.cos(h), 0.18 * np.sin(h), head_width=0.05, color="0.3", lw=0.8)
    ax.plot(*tr.pose[0, :2], "ko", ms=7, label="start")
    ax.plot(0, 0, "r*", ms=12, label="goal (0, 0, 0)")
    ax.plot(tr.points[:, 0], tr.points[:, 1], "gs", ms=6, label="features (top view)")
    ax.set(xlabel="x (m)", ylabel="y (m)", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def fig_image(tr: Trace, path: str, title: str) -> str:
    plt = _plt()
    cam = tr.camera
    fig, ax = plt.subplots(figsize=(6.5, 6.5 * cam.height / cam.width + 0.6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ax.add_patch(plt.Rectangle((0, 0), cam.width, cam.height, fill=False, color="k", lw=1.5))
    mu = cam.margin_px[0]
    if mu > 0:
        for u in (mu, cam.width - mu):
            ax.axvline(u, color="k", ls="-.", lw=0.8)
    for j in range(tr.uv.shape[1]):
        col = colors[j % len(colors)]
        ut = tr.uv_true[:, j]
        ax.plot(ut[:, 0], ut[:, 1], color=col, ls=":", lw=0.8)
        ax.plot(tr.uv[:, j, 0], tr.uv[:, j, 1], color=col, lw=1.2, label=f"feature {j + 1}")
        ax.plot(*tr.uv_true[0, j], "o", color=col, ms=8, mfc="none", mew=2)
        ax.plot(*tr.desired_uv[j], "D", color=col, ms=7)
    ax.set(xlim=(-0.25 * cam.width, 1.25 * cam.width), ylim=(1.15 * cam.height, -0.15 * cam.height),
           xlabel="u (pixels)", ylabel="v (pixels)", title=title)
    ax.set_aspect("equal")
    ax.legend(fontsize=8, loc="upper right", ncol=2)
    ax.text(0.01, 0.01, "solid: measured; dotted: true projection (also outside the image)\n"
            "circles: initial image; diamonds: desired image", transform=ax.transAxes, fontsize=7, va="bottom")
    return _save(fig, path)


def fig_u(tr: Trace, path: str, title: str) -> str:
    plt = _plt()
    cam = tr.camera
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for j in range(tr.uv.shape[1]):
        col = colors[j % len(colors)]
        ax.plot(tr.time, tr.uv[:, j, 0], color=col, lw=1.2, label=f"feature {j + 1}")
        ax.plot(tr.time, tr.uv_true[:, j, 0], color=col, lw=0.6, ls=":")
        ax.axhline(tr.desired_uv[j, 0], color=col, ls="--", lw=0.8)
    mu = cam.margin_px[0]
    for u in (mu, cam.width - mu):
        ax.axhline(u, color="k", ls="-.", lw=1.0)
    ax.set(xlabel="time (s)", ylabel="u (pixels)", title=title)
    ax.legend(fontsize=8, ncol=4, loc="lower right")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def fig_errors(tr: Trace, path: str, title: str) -> str:
    plt = _plt()
    t = tr.time[1:][: len(tr.errors)]
    fig, axs = plt.subplots(3, 1, figsize=(6.5, 6.0), sharex=True)
    axs[0].plot(t, np.rad2deg(tr.errors[:, 0]), label="e0 = -theta_hat (estimated heading)")
    axs[0].plot(tr.time, np.rad2deg(tr.pose[:, 2]), "k--", lw=0.8, label="true heading h")
    axs[0].set_ylabel("theta (deg)")
    axs[0].legend(fontsize=8)
    axs[1].plot(t, tr.errors[:, 1])
    axs[1].set_ylabel("e1")
    axs[2].plot(t, tr.errors[:, 2])
    axs[2].set_ylabel("e2")
    axs[2].set_xlabel("time (s)")
    for a in axs:
        a.grid(alpha=0.3)
    axs[0].set_title(title)
    return _save(fig, path)


def fig_controls(tr: Trace, path: str, title: str) -> str:
    plt = _plt()
    t = tr.time[1:][: len(tr.command)]
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.5), sharex=True)
    axs[0].plot(t, tr.command[:, 0])
    axs[0].set_ylabel("v (m/s)")
    axs[1].plot(t, np.rad2deg(tr.command[:, 1]))
    axs[1].set_ylabel("w (deg/s)")
    axs[1].set_xlabel("time (s)")
    for a in axs:
        a.grid(alpha=0.3)
    axs[0].set_title(title)
    return _save(fig, path)


def fig_rotation(rot: dict[str, Any], path: str) -> str:
    plt = _plt()
    fig, axs = plt.subplots(2, 1, figsize=(6.5, 4.8), sharex=True)
    axs[0].plot(rot["time"], rot["true_deg"], "k--", label="true theta (= -pan)")
    axs[0].plot(rot["time"], rot["estimated_deg"], "b-", lw=1.0, label="estimated theta")
    axs[0].set_ylabel("theta (deg)")
    axs[0].legend(fontsize=8)
    axs[0].set_title("Fig. 5: pan of 10 deg at 0.25 Hz, robot still")
    axs[1].plot(rot["time"], rot["error_deg"], "r-", lw=0.8)
    axs[1].axhline(ROTATION_TARGET_DEG, color="k", ls="-.", lw=0.8, label="0.3 deg target")
    axs[1].set(xlabel="time (s)", ylabel="|error| (deg)")
    axs[1].legend(fontsize=8)
    for a in axs:
        a.grid(alpha=0.3)
    return _save(fig, path)


def fig_stats(st: dict[str, Any], path: str) -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    pos, head, ok = 100 * st["position_error_m"], st["heading_error_deg"], st["within"]
    ax.scatter(pos[ok], head[ok], s=14, c="g", label=f"within target ({ok.sum()})")
    ax.scatter(pos[~ok], head[~ok], s=14, c="r", label=f"outside ({(~ok).sum()})")
    ax.axvline(100 * POSITION_TARGET_M, color="k", ls="--", lw=0.8)
    ax.axhline(HEADING_TARGET_DEG, color="k", ls="--", lw=0.8)
    ax.set(xscale="log", yscale="log", xlabel="final position error (cm)", ylabel="final |heading error| (deg)",
           title=f"paper scene, 0.3 px, {st['seeds']} seeds, 100 s"
                 + ("" if st.get("desired_noise_px") is None else f", desired image {st['desired_noise_px']:g} px"))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)
