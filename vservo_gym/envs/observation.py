"""What the env observes: the one home of the observation of ``vservo/Parking-v1`` and its
vector env, from the simulator's state.

=====================  =======================================================================
``observation=``       keys
=====================  =======================================================================
``"features"``         ``features``, ``visible``, ``desired``: the exact projections of the
                       points with Gaussian pixel noise ``noise_px`` and ``dropout`` (default)
``"frontend"``         the same keys and layout, measured from a rendered camera image at the
                       camera's full resolution by the colour-threshold front-end
                       (:func:`vservo_gym.vision.pixels.extract`): a drop-in for every policy
``"image"``            ``image`` and ``desired_image``: ``(h, w, 3)`` uint8 RGB views at
                       ``image_size`` (default 84x84) through the same camera
``"image+frontend"``   the keys of both
=====================  =======================================================================

The image (:mod:`vservo_gym.vision.pixels.render`): each feature a flat disc of
``image_options.radius`` (3 cm), vertical, facing the goal camera (its normal points
horizontally from the point to the origin of ``F*``), coloured from ``image_options.colours``.
The desired image is the view from the goal pose, taken at reset like the desired features;
``desired_noise_px=0`` makes it noise-free in every mode.  Sensor noise is counter based (a
function of the env's episode key and step), so vector env ``i`` equals the single env
seeded ``s + i`` in every mode.

In the pixel modes the simulator still decides dropout: a feature dropped there is
not visible here either (its ``noise_px`` is not used for the features, the image's
``image_options.noise_std`` and blur are); ``latency_steps=1`` is not supported with them.

Example::

    >>> import gymnasium as gym, vservo_gym
    >>> env = gym.make("vservo/Parking-v1", scene="paper", observation="image")
    >>> obs, _ = env.reset(seed=0)
    >>> obs["image"].shape, obs["desired_image"].dtype
    ((84, 84, 3), dtype('uint8'))
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from vservo_gym.core.jit import njit

from vservo_gym.core import fields as F
from vservo_gym.core import geometry
from vservo_gym.sim import kernel as K
from vservo_gym.vision import checks
from vservo_gym.vision.pixels import FrontendOptions, ImageOptions, check_colours, extract, feature_colours, render, render_batch

__all__ = ["OBSERVATION_MODES", "ObservationConfig", "Observer"]

OBSERVATION_MODES = ("features", "frontend", "image", "image+frontend")
_GOAL = np.zeros(3)
_DESIRED_COUNTER = 2**40  # the desired image's noise: a counter no step reaches


@F.specified()
@dataclass(frozen=True)
class ObservationConfig:
    """The observation keywords of the env (module docstring).

    Checked on construction, from the field specs:

    {spec_table}
    """

    observation: str = F.choice("features", tuple(OBSERVATION_MODES), store=False, doc='see "From pixels"')
    image_size: tuple[int, int] = F.custom((84, 84), "(width, height), ints in [8, 1024] pixels, of the ``image`` keys")
    image_options: ImageOptions = F.instance(None, ImageOptions, factory=ImageOptions,
                                             doc="discs (3 cm, 4 colours) and sensor: noise, blur, gain/offset, motion blur "
                                                 "(``vservo_gym.vision.pixels``)")
    frontend_options: FrontendOptions = F.instance(None, FrontendOptions, factory=FrontendOptions,
                                                   doc="the front-end's colour threshold, minimum area, border-cut "
                                                       "fraction, and ``merge_dip`` (a blob whose profile dips this much "
                                                       "between two halves is two touching discs: ambiguous, not one feature)")

    def __post_init__(self) -> None:
        F.validate(self)
        if isinstance(self.image_size, (str, bytes)) or np.ndim(self.image_size) != 1 or len(self.image_size) != 2:
            raise TypeError(f"image_size must be (width, height), got {checks._got(self.image_size)}")
        checks.put(self, "image_size", tuple(checks.integer(s, f"image_size[{i}]", 8, 1024, "pixels") for i, s in enumerate(self.image_size)))

    KEYS = ("observation", "image_size", "image_options", "frontend_options")

    @classmethod
    def pop_from(cls, kwargs: dict[str, Any]) -> "ObservationConfig":
        """The config of the observation keywords in ``kwargs``, removed from it."""
        return cls(**{k: kwargs.pop(k) for k in cls.KEYS if k in kwargs})

    @property
    def pixels(self) -> bool:
        return self.observation != "features"

    @property
    def frontend(self) -> bool:
        return "frontend" in self.observation

    @property
    def image(self) -> bool:
        return self.observation.startswith("image")


class Observer:
    """The observation of the envs of one :class:`~vservo_gym.sim.ParkingSim` (single or
    batched: one code path): :meth:`space` for one env, :meth:`observe` for the envs ``idx``."""

    def __init__(self, config: ObservationConfig, sim: Any) -> None:
        self.config = checks.instance(config, "observation config", ObservationConfig)
        self.sim = sim
        if config.pixels and sim.cfg.latency_steps:
            raise ValueError(f"latency_steps=1 is not supported with observation={config.observation!r}")
        if config.frontend:
            _check_palette(config, sim.N, sim.cfg.scene == "random")
        self.colours = feature_colours(config.image_options, sim.N)
        B = sim.B
        w, h = config.image_size
        self._shape = (h, w, 3)
        self._image0: np.ndarray | None = None  # env 0's last image (render)
        # copy on write: a new array whenever an env takes its desired image, so that an
        # observation kept by the caller never changes (no copy on the other steps)
        self._desired_image = np.zeros((B, h, w, 3), np.uint8) if config.image else None
        self._desired = np.zeros((B, sim.N, 2), np.float32)
        self._options_desired = self._desired_options()
        self.last_frame: np.ndarray | None = None  # the full-resolution frame of env 0 (render)
        self.last_uv: np.ndarray | None = None
        self.last_visible: np.ndarray | None = None

    def _desired_options(self) -> ImageOptions:
        cfg = self.sim.cfg
        no_noise = cfg.desired_sigma == 0.0
        return dataclasses.replace(self.config.image_options, noise_std=0.0) if no_noise else self.config.image_options

    def space(self, feature_space: spaces.Dict) -> spaces.Dict:
        """One env's observation space, from the features' (:func:`~vservo_gym.envs.parking.make_spaces`)."""
        c = self.config
        keys: dict[str, spaces.Space] = {}
        if c.observation in ("features", "frontend", "image+frontend"):
            keys.update(feature_space.spaces)
        if c.image:
            w, h = c.image_size
            keys["image"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
            keys["desired_image"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
        return spaces.Dict(keys)

    # ------------------------------------------------------------------ geometry
    def _keys(self, idx: np.ndarray) -> np.ndarray:
        """The 64-bit noise seed of each env ``idx``: its episode key (kernel state)."""
        S = self.sim.S
        return S[idx, K.K0].astype(np.uint64) | (S[idx, K.K1].astype(np.uint64) << np.uint64(32))

    def _view(self, idx: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = self.sim.points_of(idx)
        P, n = np.empty_like(pts), np.empty_like(pts)
        camera_view(pts, np.ascontiguousarray(pose, np.float64), P, n)
        return P, n

    # ------------------------------------------------------------------ observation
    def observe(self, last: dict[str, np.ndarray], idx: np.ndarray, reset: np.ndarray | None = None,
                batched: bool = True) -> dict[str, np.ndarray]:
        """The observation of every env from the kernel's outputs ``last`` (its
        ``features``/``visible``/``desired`` for ``"features"``); ``reset``: the envs of
        ``idx`` whose desired image is taken now.  ``batched=False``: env 0 without the
        leading axis."""
        c = self.config
        if not c.pixels:
            if batched:
                return {"features": last["features"], "visible": last["visible"], "desired": last["desired"]}
            return {"features": last["features"][0], "visible": last["visible"][0], "desired": last["desired"][0]}
        sim = self.sim
        idx = np.asarray(idx, np.intp)
        if reset is not None and reset.size:
            self._take_desired(np.asarray(reset, np.intp))
        obs: dict[str, np.ndarray] = {}
        pose = sim.S[idx, :3]
        P, n = self._view(idx, pose)
        if c.frontend:
            feats, vis = self._frontend(idx, P, n, last)
            obs.update(features=feats, visible=vis, desired=self._desired[idx])
        if c.image:
            out = np.empty((len(idx),) + self._shape, np.uint8)  # fresh: an obs kept by the caller stays as it was
            render_batch(P, n, sim.camera, c.image_options, c.image_size, out, seed=self._keys(idx), counter=sim.S[idx, K.STEPS].astype(np.uint64),
                         command=sim.S[idx, K.V:K.W + 1] if c.image_options.exposure > 0 else None)
            if idx[0] == 0:
                self._image0 = out[0]
            whole = len(idx) == sim.B
            obs.update(image=out, desired_image=self._desired_image if whole else self._desired_image[idx])
        if batched:
            return obs
        return {k: (v[0].copy() if k == "desired_image" else v[0]) for k, v in obs.items()}  # a single env: fresh arrays (Gymnasium's rule)

    def _frontend(self, idx: np.ndarray, P: np.ndarray, n: np.ndarray, last: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Features and visibility measured on full-resolution frames; the kernel's dropout kept."""
        sim, c = self.sim, self.config
        feats = np.zeros((len(idx), sim.N, 2), np.float32)
        vis = np.zeros((len(idx), sim.N), np.int8)
        keys, steps = self._keys(idx), sim.S[idx, K.STEPS]
        dropped = self._dropped(idx, last)
        for j in range(len(idx)):
            frame, uv, ok = self._measure(P[j], n[j], c.image_options, int(keys[j]), int(steps[j]),
                                          sim.S[idx[j], K.V:K.W + 1] if c.image_options.exposure > 0 else None)
            ok &= ~dropped[j]
            feats[j] = np.where(ok[:, None], sim.camera.to_normalized(uv), 0.0)
            vis[j] = ok
            if idx[j] == 0:
                self.last_frame, self.last_uv, self.last_visible = frame, uv, ok
        return feats, vis

    def _measure(self, P: np.ndarray, n: np.ndarray, options: ImageOptions, seed: int, counter: int,
                 command: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One full-resolution frame of the discs ``P``/``n`` and what the front-end measures on it:
        ``(frame, uv in pixels, found)``."""
        frame = render(P, n, self.sim.camera, options, seed=seed, counter=counter, command=command)
        uv, ok, _ = extract(frame, self.sim.camera, self.colours, self.config.frontend_options)
        return frame, uv, ok

    def _dropped(self, idx: np.ndarray, last: dict[str, np.ndarray]) -> np.ndarray:
        """Features the simulator dropped (``dropout``): in its field of view but not measured."""
        drops = self.sim.params[idx, K.I.dropout] != 0.0  # per env: its own (or randomized) dropout
        return self.sim.in_fov[idx] & ~last["visible"][idx].astype(bool) & drops[:, None]

    def _take_desired(self, idx: np.ndarray) -> None:
        """The desired image and features of the envs ``idx``: the view from the goal pose."""
        sim, c = self.sim, self.config
        goal = np.zeros((len(idx), 3))
        P, n = self._view(idx, goal)
        keys = self._keys(idx)
        if c.image:
            self._desired_image = self._desired_image.copy()
            self._desired_image[idx] = render_batch(P, n, sim.camera, self._options_desired, c.image_size, seed=keys,
                                                    counter=_DESIRED_COUNTER)
        if c.frontend:
            for j, i in enumerate(idx):
                _, uv, ok = self._measure(P[j], n[j], self._options_desired, int(keys[j]), _DESIRED_COUNTER)
                self._desired[i] = np.where(ok[:, None], sim.camera.to_normalized(uv), 0.0)

    # ------------------------------------------------------------------ render
    def frame(self, scale: int = 4) -> np.ndarray:
        """What the policy of env 0 sees, as an RGB frame: the full-resolution camera image
        with the front-end's centroids (white crosses) over the true projections (black
        circles) in the ``frontend`` modes, else the small ``image`` enlarged ``scale`` times."""
        import cv2

        sim = self.sim
        if not (self.config.frontend and self.last_frame is not None):
            img = self._image0 if self._image0 is not None else np.zeros(self._shape, np.uint8)
            return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
        img = self.last_frame.copy()
        X, m = geometry.project(sim.points[0], sim.S[0, :3], sim.cfg.min_depth)
        uv_true = sim.camera.to_pixels(m[X > sim.cfg.min_depth])
        for u, v in uv_true:
            if abs(u) < 1e4 and abs(v) < 1e4:  # sub-pixel circle (shift 2: quarter pixels)
                cv2.circle(img, (int(round(u * 4)), int(round(v * 4))), 28, (0, 0, 0), 1, cv2.LINE_AA, shift=2)
        for (u, v), ok in zip(self.last_uv, self.last_visible):
            if ok:
                cv2.drawMarker(img, (int(round(u)), int(round(v))), (255, 255, 255), cv2.MARKER_CROSS, 9, 1)
        return img


def _check_palette(config: ObservationConfig, n: int, random_scene: bool) -> None:
    """At make time, what the front-end would refuse at the first reset: it tells the ``n``
    features apart by colour only, so they need ``n`` distinct palette colours (the palette
    cycles), and those must pass :func:`~vservo_gym.vision.pixels.frontend.check_colours`."""
    pal, tol = config.image_options.colours, config.frontend_options.hue_tolerance
    if n > len(pal):
        what = f"n_features={n}: {n} features" if random_scene else f"the scene's {n} features"
        most = int(np.pi // np.arctan(tol))  # colours at least 2 atan(tol) apart in hue
        fix = (f"pass image_options=ImageOptions(colours=...) with {n} colours at least {np.degrees(2 * np.arctan(tol)):.0f} deg "
               "apart in hue" if n <= most else f"at most {most} colours fit at frontend_options.hue_tolerance={tol:g}: use fewer "
               "features or a smaller hue_tolerance")
        raise ValueError(f"observation={config.observation!r}: {what} need {n} distinct colours (the front-end tells features "
                         f"apart by colour only), but image_options.colours has {len(pal)} (feature {len(pal)} would share "
                         f"colour {pal[0]} with feature 0); {fix}")
    check_colours(pal[:n], tol, "image_options.colours")


@njit(cache=True)
def camera_view(pts, pose, P, n):  # pragma: no cover (compiled)
    """The points ``pts`` (B, N, 3) of ``F*`` in the camera frames at ``pose`` (B, 3) into
    ``P``, and the normals of their discs into ``n``: vertical, facing the goal camera (the
    horizontal direction from the point to the origin of ``F*``; the optical axis where a
    point is right above or below it).  :func:`~vservo_gym.vision.camera.points_in_camera`
    and :func:`~vservo_gym.vision.pixels.facing_normals` in one compiled pass."""
    for b in range(pts.shape[0]):
        c, s = np.cos(pose[b, 2]), np.sin(pose[b, 2])
        for j in range(pts.shape[1]):
            P[b, j, 0], P[b, j, 1] = geometry.to_camera_one(pts[b, j, 0], pts[b, j, 1], pose[b, 0], pose[b, 1], c, s)
            P[b, j, 2] = pts[b, j, 2]
            nx, ny = -pts[b, j, 0], -pts[b, j, 1]
            r = np.hypot(nx, ny)
            nx, ny = (nx / r, ny / r) if r > 1e-12 else (-1.0, 0.0)
            n[b, j, 0], n[b, j, 1] = geometry.to_camera_one(nx, ny, 0.0, 0.0, c, s)  # a direction: rotated only
            n[b, j, 2] = 0.0
