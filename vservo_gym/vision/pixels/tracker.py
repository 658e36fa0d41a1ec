"""Feature tracking with OpenCV's pyramidal Lucas-Kanade optical flow, seeded by the colour
front-end (:func:`~vservo_gym.vision.pixels.frontend.extract`) and re-seeded by it when a
track fails.

Tracking runs on the saturation image ``max(R, G, B) - min(R, G, B)``, where the discs are
bright on a dark background whatever their brightness, with a window per feature sized to
its blob (twice its radius plus a margin, so that the window holds the disc's edges).  A
track fails when OpenCV loses it, it leaves the image (less ``cam.margin_px``), or the
pixel it lands on is not of the feature's colour; failed and invisible features are
detected again in the whole image.

Example::

    >>> import numpy as np
    >>> from vservo_gym.vision.camera import CameraIntrinsics
    >>> from vservo_gym.vision.pixels.render import ImageOptions, render, feature_colours
    >>> cam = CameraIntrinsics(fu=800., fv=800., u0=390., v0=291., width=780, height=582)
    >>> n = np.array([[1.0, 0.0, 0.0]])
    >>> img0, img1 = (render(np.array([[2.0, y, 0.0]]), n, cam) for y in (0.0, -0.0075))
    >>> tracker = LKTracker(cam, feature_colours(ImageOptions(), 1))
    >>> tracker.reset(img0, np.array([[390.0, 291.0]]), np.array([True]))
    >>> uv, vis = tracker.update(img1)
    >>> uv.round(1).tolist(), vis.tolist()
    ([[393.0, 291.0]], [True])
"""
from __future__ import annotations

import cv2
import numpy as np

from vservo_gym.vision import checks
from vservo_gym.vision.camera import CameraIntrinsics
from vservo_gym.vision.pixels import _blobs
from vservo_gym.vision.pixels.frontend import FrontendOptions, _check_image, _palette, _palette_key, extract

__all__ = ["LKTracker"]


class LKTracker:
    """Track the discs of ``colours`` (N, 3) RGB from frame to frame.

    Args:
        cam: the camera of the images.
        colours: one RGB colour per feature, as for :func:`extract`.
        options: :class:`FrontendOptions` of the (re-)detections and of the colour check.
        max_level: pyramid levels of ``cv2.calcOpticalFlowPyrLK`` (int in [0, 6]).
        iterations: its iteration limit (int in [1, 100]); it also stops below 0.01 px.
    """

    def __init__(self, cam: CameraIntrinsics, colours, options: FrontendOptions = FrontendOptions(), max_level: int = 2,
                 iterations: int = 30) -> None:
        self.cam = checks.instance(cam, "LKTracker cam", CameraIntrinsics)
        self.options = checks.instance(options, "LKTracker options", FrontendOptions)
        self._key = _palette_key(colours)
        self._pal = _palette(self._key, options.alpha_min, options.hue_tolerance)
        self.colours = np.array(self._key, np.uint8)
        self.max_level = checks.integer(max_level, "LKTracker max_level", 0, 6)
        self._criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, checks.integer(iterations, "LKTracker iterations", 1, 100), 0.01)
        n = len(self.colours)
        self.uv, self.visible, self.radius = np.zeros((n, 2)), np.zeros(n, bool), np.full(n, 5.0)
        self._prev: np.ndarray | None = None

    def _saturation(self, image) -> np.ndarray:
        img = _check_image(image, self.cam)
        sat = np.empty(img.shape[:2], np.uint8)
        _blobs.saturation(img, sat)
        return sat

    def reset(self, image: np.ndarray, uv: np.ndarray, visible: np.ndarray) -> None:
        """Start from the measurements ``uv`` (N, 2) pixels and ``visible`` (N,) bool of
        ``image`` (e.g. those of :func:`extract`); the window sizes come from the blobs."""
        n = len(self.colours)
        uv = checks.real_array(uv, "LKTracker uv", (n, 2), -1e6, 1e6, "pixels")
        vis = np.asarray(visible)
        if vis.shape != (n,) or vis.dtype != bool:
            raise ValueError(f"LKTracker visible must be a bool array of shape ({n},), got {checks._got(visible)}")
        self._prev = self._saturation(image)
        _, _, info = extract(image, self.cam, self.colours, self.options)
        self.radius = np.sqrt(np.maximum(info["area"], 1.0) / np.pi)
        self.uv, self.visible = np.where(vis[:, None], uv, 0.0), vis.copy()

    def update(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Track into ``image``; returns ``(uv, visible)`` as :func:`extract` does (0 where
        not visible).  Features whose track fails, or that were not visible, are detected
        again with :func:`extract`."""
        if self._prev is None:
            raise RuntimeError("LKTracker.update before reset: call reset(image, uv, visible) first")
        sat = self._saturation(image)
        uv, vis = np.zeros_like(self.uv), np.zeros_like(self.visible)
        for k in np.flatnonzero(self.visible):
            half = int(np.clip(np.ceil(1.5 * self.radius[k]) + 3, 4, 40))
            p0 = self.uv[k].astype(np.float32).reshape(1, 1, 2)
            p1, status, _ = cv2.calcOpticalFlowPyrLK(self._prev, sat, p0, None, winSize=(2 * half + 1, 2 * half + 1),
                                                     maxLevel=self.max_level, criteria=self._criteria)
            if status[0, 0] and self._keeps(image, k, p1[0, 0]):
                uv[k], vis[k] = p1[0, 0], True
        if not vis.all():
            uv_d, vis_d, info = extract(image, self.cam, self.colours, self.options)
            lost = ~vis & vis_d
            uv[lost], vis[lost] = uv_d[lost], True
            self.radius[lost] = np.sqrt(np.maximum(info["area"][lost], 1.0) / np.pi)
        self._prev, self.uv, self.visible = sat, uv, vis
        return uv.copy(), vis.copy()

    def _keeps(self, image: np.ndarray, k: int, p: np.ndarray) -> bool:
        """The tracked point is inside the image (less the margins) and on its colour."""
        mu, mv = self.cam.margin_px
        u, v = float(p[0]), float(p[1])
        if not (mu <= u <= self.cam.width - mu and mv <= v <= self.cam.height - mv):
            return False
        x, y = min(max(int(round(u)), 0), self.cam.width - 1), min(max(int(round(v)), 0), self.cam.height - 1)
        c = _blobs.chroma(image[y, x])
        pk = self._pal.chroma[k]
        along = float(c @ pk) / float(pk @ pk)
        return along >= self.options.alpha_min
