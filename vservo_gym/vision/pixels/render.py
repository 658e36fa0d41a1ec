"""Camera images of the feature points: coloured flat discs seen in exact perspective.

Each feature is a flat disc of radius ``ImageOptions.radius`` centred at its 3-D point, with
a unit normal given in the camera frame (:func:`facing_normals` makes the usual ones), seen
from both sides.  The image of a disc is the exact conic of :mod:`._kernels` rasterised with
anti-aliased edges, clipped at the border; nearer discs hide farther ones (painter's order
by the depth of the centres); a disc any part of which is nearer than ``min_depth`` (behind
the camera or crossing the plane ``X = min_depth``) is not drawn.  Colours are **RGB**.

Motion blur (when a ``command = (v, w)`` is given and ``exposure > 0``): each disc is
smeared along its own image motion during the exposure (:func:`image_motion` at its
centre; its image translated, samples at most 1 px apart, centred on the frame time, so
the smear's centroid is the still disc's); the background is not blurred.  Then the
sensor, in this order: Gaussian blur, exposure ``gain * x + offset``, additive noise,
rounding to uint8.  Noise is counter based:
a pure function of ``(seed, counter, pixel)``, no global RNG, like ``vservo_gym.sim.noise``
(a murmur3-style hash; a Gaussian quantised to 256 levels, see :func:`._kernels.sensor`).
The texture background is fixed in the image plane (it does not move with the camera).

* :func:`render` -- one view at the camera's resolution;
* :func:`render_batch` / :func:`render_small` -- views through the same camera scaled to a
  small size (84x84 for learning); the same kernel, so the same geometry.  A scaled camera
  keeps the pixel-centre convention: ``u' = (u + 0.5) s - 0.5``.

Example::

    >>> import numpy as np
    >>> from vservo_gym.vision.camera import CameraIntrinsics
    >>> cam = CameraIntrinsics(fu=800., fv=800., u0=390., v0=291., width=780, height=582)
    >>> P = np.array([[2.0, 0.0, 0.0]])
    >>> img = render(P, np.array([[1.0, 0.0, 0.0]]), cam, ImageOptions())
    >>> img.shape, img[291, 390].tolist(), img[0, 0].tolist()
    ((582, 780, 3), [234, 22, 128], [128, 128, 128])
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from vservo_gym.core import fields as F
from vservo_gym.vision import checks
from vservo_gym.vision.camera import CameraIntrinsics, points_in_camera
from vservo_gym.vision.pixels import _kernels as K

__all__ = ["ImageOptions", "DEFAULT_COLOURS", "render", "render_batch", "render_small", "facing_normals",
           "feature_colours", "disc_ellipses", "scaled_camera", "image_motion"]

#: Four RGB colours 90 deg apart in the chroma plane (rose, olive yellow, spring green, blue),
#: equally saturated (chroma 150) around grey 128: a blend of two of them (the anti-aliased
#: edge between two discs) is never taken for a third one, as it could be with six colours.
DEFAULT_COLOURS = ((234, 22, 128), (189, 189, 6), (22, 234, 128), (67, 67, 250))

_MAX_COLOURS = 64
_COORD = 1e6  # metres: positions and normals beyond this are input errors


@F.specified(prefix="image ")
@dataclass(frozen=True)
class ImageOptions:
    """How the discs and the sensor look.

    Allowed (``TypeError`` for a wrong type, ``ValueError`` outside; from the field specs):

    {spec_table}
    """

    radius: float = F.real(0.03, 0.0, 10.0, low_open=True, unit="metres")
    colours: tuple = F.custom(DEFAULT_COLOURS, "1 to 64 RGB triples of ints in [0, 255]; feature ``i`` gets colour ``i % len``")
    background: str = F.choice("plain", ("plain", "texture"),
                               doc="plain: grey ``background_level``; texture: smooth low-contrast grey texture, std "
                                   "``texture_contrast`` grey levels, with a faint tint, drawn from ``texture_seed``; "
                                   "fixed in the image plane")
    background_level: int = F.integer(128, 0, 255, unit="grey level")
    texture_contrast: float = F.real(16.0, 0.0, 64.0, unit="grey levels")
    texture_seed: int = F.integer(0, 0, 2**32 - 1)
    noise_std: float = F.real(0.0, 0.0, 64.0, unit="grey levels")
    blur_sigma: float = F.real(0.0, 0.0, 20.0, unit="pixels", doc="of this camera; scaled for small renders")
    gain: float = F.real(1.0, 0.0, 4.0, low_open=True)
    offset: float = F.real(0.0, -255.0, 255.0, unit="grey levels")
    exposure: float = F.real(0.01, 0.0, 1.0, unit="seconds",
                             doc="motion blur from the command over the exposure, centred on the frame time")
    camera_offset: float = F.real(0.0, -10.0, 10.0, unit="metres", doc="camera ahead of the wheel axis, for the motion blur")
    antialias: bool = F.boolean(True)
    min_depth: float = F.real(0.05, 0.0, 100.0, low_open=True, unit="metres")

    def __post_init__(self) -> None:
        F.validate(self)
        checks.put(self, "colours", _colours(self.colours, "image colours"))


def _colours(value, name: str) -> tuple:
    a = checks.real_array(value, name, (None, 3), 0, 255, "RGB")
    if not 1 <= len(a) <= _MAX_COLOURS:
        raise ValueError(f"{name} must hold 1 to {_MAX_COLOURS} RGB triples, got {len(a)}")
    if not (a == np.round(a)).all():
        raise ValueError(f"{name} must be integer RGB values in [0, 255], got {checks._show(value)}")
    return tuple(tuple(int(c) for c in row) for row in a)


def feature_colours(options: ImageOptions, n: int) -> np.ndarray:
    """``(n, 3)`` uint8 RGB colour of each feature (the palette cycled).

    >>> feature_colours(ImageOptions(colours=((255, 0, 0), (0, 0, 255))), 3).tolist()
    [[255, 0, 0], [0, 0, 255], [255, 0, 0]]
    """
    pal = np.array(options.colours, np.uint8)
    return pal[np.arange(checks.integer(n, "number of features", 0, 100_000)) % len(pal)]


def facing_normals(P_star: np.ndarray, toward, pose) -> np.ndarray:
    """Normals of vertical discs that face a camera position: in ``F*`` the normal of disc
    ``i`` is horizontal, from ``P*_i`` toward ``toward = (x, y)`` (e.g. ``(0, 0)``: the goal
    camera); returned in the camera frame at ``pose`` (``(3,)`` or ``(B, 3)``, as
    :func:`~vservo_gym.vision.camera.points_in_camera`): ``n = R(h)^T n*``.

    >>> facing_normals(np.array([[2.0, 0.0, -0.3]]), (0.0, 0.0), np.array([0.0, 0.0, np.pi / 2])).round(6).tolist()
    [[-0.0, 1.0, 0.0]]
    """
    P_star = checks.real_array(P_star, "facing_normals P_star", (None, 3), -_COORD, _COORD, "metres") if np.ndim(P_star) == 2 else \
        checks.real_array(P_star, "facing_normals P_star", (None, None, 3), -_COORD, _COORD, "metres")
    tx, ty = checks.real_pair(toward, "facing_normals toward (x, y)", -_COORD, _COORD, "metres", ordered=False)
    d = np.zeros(P_star.shape)
    d[..., 0], d[..., 1] = tx - P_star[..., 0], ty - P_star[..., 1]
    norm = np.hypot(d[..., 0], d[..., 1])
    if (norm < 1e-9).any():
        raise ValueError("facing_normals: a point lies above or below `toward` (no horizontal direction toward it)")
    d /= norm[..., None]
    pose = np.asarray(pose, float)
    # a direction: rotate only (points_in_camera of the tip of the vector minus the origin)
    return points_in_camera(d, pose * np.array([0.0, 0.0, 1.0]))


def scaled_camera(cam: CameraIntrinsics, size) -> CameraIntrinsics:
    """``cam`` seen at ``size = (width, height)``: focal lengths scaled, the principal point
    mapped with the pixel-centre convention ``u' = (u + 0.5) s - 0.5``; margins scaled.

    >>> c = scaled_camera(CameraIntrinsics(fu=800., fv=800., u0=390., v0=291., width=780, height=582), (78, 58))
    >>> round(c.fu, 3), round(c.u0, 3), c.width
    (80.0, 38.55, 78)
    """
    w, h = _size(size)
    sx, sy = w / cam.width, h / cam.height
    return CameraIntrinsics(fu=cam.fu * sx, fv=cam.fv * sy, u0=min(max((cam.u0 + 0.5) * sx - 0.5, 0.0), w),
                            v0=min(max((cam.v0 + 0.5) * sy - 0.5, 0.0), h), width=w, height=h,
                            margin_px=(min(cam.margin_px[0] * sx, (w - 1) / 2), min(cam.margin_px[1] * sy, (h - 1) / 2)))


def _size(size) -> tuple[int, int]:
    if type(size) is tuple and len(size) == 2 and type(size[0]) is int and type(size[1]) is int and 0 < size[0] <= 4096 \
            and 0 < size[1] <= 4096:
        return size
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise TypeError(f"size must be a (width, height) pair of ints, got {checks._got(size)}")
    return (checks.integer(size[0], "size width", 1, 4096, "pixels"), checks.integer(size[1], "size height", 1, 4096, "pixels"))


@functools.lru_cache(maxsize=32)
def _background(width: int, height: int, options: ImageOptions) -> np.ndarray:
    """The (H, W, 3) uint8 background, cached (read-only)."""
    if options.background == "plain":
        bg = np.full((height, width, 3), options.background_level, np.uint8)
    else:
        bg = np.clip(options.background_level + _texture(width, height, options.texture_seed, options.texture_contrast) + 0.5, 0, 255)
        bg = bg.astype(np.uint8)
    bg.setflags(write=False)
    return bg


def _texture(width: int, height: int, seed: int, contrast: float) -> np.ndarray:
    """Smooth noise at three scales (4, 16, 64 px), std ``contrast`` in grey, a quarter of
    that per channel in tint: far below the discs' chroma (150)."""
    rng = np.random.default_rng(seed)
    grey = np.zeros((height, width), np.float32)
    for cell in (4, 16, 64):
        coarse = rng.standard_normal((height // cell + 2, width // cell + 2)).astype(np.float32)
        grey += cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    tint = cv2.resize(rng.standard_normal((height // 16 + 2, width // 16 + 2, 3)).astype(np.float32), (width, height),
                      interpolation=cv2.INTER_CUBIC)
    grey *= contrast / max(float(grey.std()), 1e-6)
    tint *= 0.25 * contrast / max(float(tint.std()), 1e-6)
    return grey[..., None] + tint


@functools.lru_cache(maxsize=32)
def _small_background(cam: CameraIntrinsics, size: tuple[int, int], options: ImageOptions) -> np.ndarray:
    """The background of the scaled view: the full one downscaled by area (so that the
    texture agrees with the full renderer's)."""
    full = _background(cam.width, cam.height, options)
    if options.background == "plain":
        return _background(size[0], size[1], options)
    out = cv2.resize(full, size, interpolation=cv2.INTER_AREA)
    out.setflags(write=False)
    return out


def _geometry(P_cam, normals, batch: bool):
    """``(P, unit normals)`` as C-contiguous (B, N, 3) float64 (B = 1 unless ``batch``);
    checked in one compiled pass, :func:`checks.real_array` words the message."""
    what = "render_batch" if batch else "render"
    shape = (None, None, 3) if batch else (None, 3)
    if not (_numeric(P_cam) and _numeric(normals)):
        checks.real_array(P_cam, f"{what} P_cam", shape, -_COORD, _COORD, "metres")
        checks.real_array(normals, f"{what} normals_cam", shape, -_COORD, _COORD)
    P, n = np.ascontiguousarray(P_cam, dtype=np.float64), np.ascontiguousarray(normals, dtype=np.float64)
    if P.ndim != len(shape) or P.shape[-1] != 3:
        checks.real_array(P_cam, f"{what} P_cam", shape, -_COORD, _COORD, "metres")
    if n.shape != P.shape:
        raise ValueError(f"{what} normals_cam must have the shape of P_cam {P.shape}, got {n.shape}")
    unit = np.empty_like(n)
    code = K.prepare(P.reshape(-1, 3), n.reshape(-1, 3), unit.reshape(-1, 3))
    if code == 1:
        checks.real_array(P_cam, f"{what} P_cam", shape, -_COORD, _COORD, "metres")
    if code == 2:
        checks.real_array(normals, f"{what} normals_cam", shape, -_COORD, _COORD)
    if code:
        raise ValueError(f"{what} normals_cam must be non-zero vectors (unit normals of the discs)")
    return (P, unit) if batch else (P[None], unit[None])


def _numeric(a) -> bool:
    return isinstance(a, np.ndarray) and a.dtype.kind in "iuf"


def _cam4(cam: CameraIntrinsics) -> np.ndarray:
    return np.array([cam.fu, cam.fv, cam.u0, cam.v0])


def _counter_array(value, name: str, B: int, step: int) -> np.ndarray:
    """A seed or counter per frame: an int (frame ``i`` gets ``value + step * i``) or B ints."""
    if isinstance(value, np.ndarray) and value.dtype == np.uint64 and value.shape == (B,):  # an env's keys: as they are
        return value
    if type(value) is int and 0 <= value and value + step * B < 2**64:  # the common case, fast
        return np.arange(value, value + step * B, step, dtype=np.uint64) if step else np.full(B, value, np.uint64)
    if np.ndim(value) == 0:
        v = checks.integer(value, name, 0, 2**64 - 1)
        if v + step * (B - 1) > 2**64 - 1:
            raise ValueError(f"{name} + batch index must stay below 2**64, got {v}")
        return np.arange(B, dtype=np.uint64) * np.uint64(step) + np.uint64(v) if B > 1 else np.array([v], np.uint64)
    a = np.asarray(value)
    if a.dtype.kind not in "iu" or a.shape != (B,) or (a < 0).any():
        raise ValueError(f"{name} must be an int >= 0 or {B} of them, got {checks._got(value)}")
    return a.astype(np.uint64)


@functools.lru_cache(maxsize=64)
def _sensor_tables(gain: float, offset: float, std: float):
    """The (value, noise byte) -> value table of :func:`_kernels.sensor` and the noise-free exposure table."""
    from scipy.special import ndtri  # here: importing scipy.special costs a feature-only env 0.15 s at start-up

    lut = (gain * np.arange(256) + offset + 0.5).astype(np.float32)
    ntab = (std * ndtri((np.arange(256) + 0.5) / 256)).astype(np.float32)
    # the sensor as one (value, noise byte) -> value table: a lookup per byte, no float work
    table = np.clip(lut[:, None] + ntab[None, :], np.float32(0.0), np.float32(255.0)).astype(np.uint8)
    return table, np.clip(lut, 0, 255).astype(np.uint8)


def image_motion(P_cam: np.ndarray, cam: CameraIntrinsics, command, exposure: float, camera_offset: float = 0.0) -> np.ndarray:
    """``(..., N, 2)`` image displacement (px) of the points ``P_cam`` (``(..., N, 3)``) during
    ``exposure`` seconds under ``command = (v, w)`` (``(2,)`` or ``(..., 2)``): the camera's
    twist is ``(v, w * camera_offset, 0)`` and ``w`` about z, so ``dy/dt = -w (1 + y^2) +
    (v y - v_y) / X``, ``dz/dt = -z (w y - v / X)``; zero for points behind the camera.

    >>> image_motion(np.array([[2.0, 0.0, 0.0]]), CameraIntrinsics(800., 800., 390., 291., 780, 582), (0.0, 1.0), 0.01).tolist()
    [[8.0, 0.0]]
    """
    P = np.asarray(P_cam, float)
    lead, c = P.shape[:-2], np.asarray(command, float)
    if c.shape != lead + (2,):
        c = np.broadcast_to(c, lead + (2,))
    out = np.empty(P.shape[:-1] + (2,))
    K.image_motion(np.ascontiguousarray(P.reshape(-1, P.shape[-2], 3)), np.ascontiguousarray(c.reshape(-1, 2)), float(cam.fu),
                   float(cam.fv), float(exposure), float(camera_offset), out.reshape(-1, P.shape[-2], 2))
    return out


def _finish(out, options: ImageOptions, seed, counter, scale: tuple[float, float]) -> None:
    """Lens blur, exposure and noise of frames ``out`` (B, H, W, 3) in place."""
    B = out.shape[0]
    seeds, counters = _counter_array(seed, "seed", B, 1), _counter_array(counter, "counter", B, 0)  # checked even if unused
    if options.blur_sigma > 0:
        for b in range(B):
            cv2.GaussianBlur(out[b], (0, 0), options.blur_sigma * scale[0], dst=out[b], sigmaY=options.blur_sigma * scale[1],
                             borderType=cv2.BORDER_REPLICATE)
    if options.noise_std > 0:
        table = _sensor_tables(options.gain, options.offset, options.noise_std)[0]
        K.sensor(out, table, K.noise_bases(seeds, counters))
    elif options.gain != 1.0 or options.offset != 0.0:
        lut8 = _sensor_tables(options.gain, options.offset, 0.0)[1]
        for b in range(B):
            cv2.LUT(out[b], lut8, dst=out[b])


def _motion(P: np.ndarray, cam: CameraIntrinsics, options: ImageOptions, command) -> np.ndarray:
    """(B, N, 2) image motion of each disc over the exposure (zeros without a command)."""
    B = P.shape[0]
    if command is None or options.exposure == 0.0:
        return np.zeros(P.shape[:2] + (2,))
    c = command if isinstance(command, np.ndarray) and command.dtype == np.float64 else np.asarray(command, np.float64) \
        if _numeric(command) else None
    if c is None or c.shape not in ((2,), (B, 2)) or not (np.abs(c) <= 1e3).all():  # the fast test, then the message
        c = checks.real_array(command, "command (v, w)", (2,) if np.ndim(command) == 1 else (B, 2), -1e3, 1e3, "m/s, rad/s")
    return image_motion(P, cam, c if c.shape == (B, 2) else np.broadcast_to(c, (B, 2)), options.exposure, options.camera_offset)


def render(P_cam: np.ndarray, normals_cam: np.ndarray, cam: CameraIntrinsics, options: ImageOptions = ImageOptions(),
           seed: int = 0, counter: int = 0, command=None) -> np.ndarray:
    """One RGB view ``(H, W, 3)`` uint8 of the discs at ``P_cam`` (N, 3) with unit normals
    ``normals_cam`` (N, 3), both in the camera frame; ``seed``/``counter`` (ints >= 0) fix
    the noise; ``command = (v, w)`` adds motion blur over ``options.exposure``.

    >>> cam = CameraIntrinsics(fu=800., fv=800., u0=390., v0=291., width=780, height=582)
    >>> P, n = np.array([[2.0, 0.1, 0.0]]), np.array([[1.0, 0.0, 0.0]])
    >>> o = ImageOptions(noise_std=3.0)
    >>> bool((render(P, n, cam, o, 1, 5) == render(P, n, cam, o, 1, 5)).all()), bool((render(P, n, cam, o, 1, 6) != render(P, n, cam, o, 1, 5)).any())
    (True, True)
    """
    checks.instance(cam, "render cam", CameraIntrinsics)
    checks.instance(options, "render options", ImageOptions)
    P, n = _geometry(P_cam, normals_cam, batch=False)
    out = np.empty((1, cam.height, cam.width, 3), np.uint8)
    cols = feature_colours(options, P.shape[1]).astype(np.float64)
    K.render_frames(P, n, cols, _background(cam.width, cam.height, options), _cam4(cam), options.radius, options.min_depth,
                    options.antialias, _motion(P, cam, options, command), out)
    _finish(out, options, seed, counter, (1.0, 1.0))
    return out[0]


def render_batch(P_cam: np.ndarray, normals_cam: np.ndarray, cam: CameraIntrinsics, options: ImageOptions = ImageOptions(),
                 size=(84, 84), out: np.ndarray | None = None, seed=0, counter=0, command=None) -> np.ndarray:
    """Views ``(B, h, w, 3)`` uint8 of scenes ``P_cam``/``normals_cam`` (B, N, 3) through
    ``cam`` scaled to ``size = (w, h)`` (:func:`scaled_camera`); written into ``out`` when
    given (C-contiguous uint8 of that shape).  Frame ``i`` uses seed ``seed + i`` when
    ``seed`` is an int (like a vector env seeded ``seed``) or ``seed[i]``, and counter
    ``counter`` or ``counter[i]``: it equals :func:`render_small` with those two numbers.
    ``command`` (2,) or (B, 2) adds motion blur.  Blur sigmas are in ``cam``'s pixels.

    >>> cam = CameraIntrinsics(fu=800., fv=800., u0=390., v0=291., width=780, height=582)
    >>> P = np.tile([[[2.0, 0.0, 0.0]]], (3, 1, 1))
    >>> imgs = render_batch(P, np.tile([[[1.0, 0.0, 0.0]]], (3, 1, 1)), cam, ImageOptions(noise_std=2.0), seed=7, counter=3)
    >>> imgs.shape, bool((imgs[2] == render_small(P[2], np.array([[1.0, 0, 0]]), cam, ImageOptions(noise_std=2.0), seed=9, counter=3)).all())
    ((3, 84, 84, 3), True)
    """
    checks.instance(cam, "render_batch cam", CameraIntrinsics)
    checks.instance(options, "render_batch options", ImageOptions)
    P, n = _geometry(P_cam, normals_cam, batch=True)
    return _small(P, n, cam, options, _size(size), out, seed, counter, command)


def render_small(P_cam: np.ndarray, normals_cam: np.ndarray, cam: CameraIntrinsics, options: ImageOptions = ImageOptions(),
                 size=(84, 84), out: np.ndarray | None = None, seed: int = 0, counter: int = 0, command=None) -> np.ndarray:
    """One small view ``(h, w, 3)``: :func:`render_batch` of a batch of one (``P_cam`` and
    ``normals_cam`` (N, 3); ``out`` (h, w, 3) when given)."""
    checks.instance(cam, "render_small cam", CameraIntrinsics)
    checks.instance(options, "render_small options", ImageOptions)
    P, n = _geometry(P_cam, normals_cam, batch=False)
    return _small(P, n, cam, options, _size(size), None if out is None else out[None], seed, counter,
                  None if command is None else np.asarray(command, float)[None])[0]


@functools.lru_cache(maxsize=32)
def _small_plan(cam: CameraIntrinsics, size: tuple[int, int], options: ImageOptions, n: int):
    small = scaled_camera(cam, size)
    return small, _cam4(small), feature_colours(options, n).astype(np.float64), _small_background(cam, size, options)


def _small(P, n, cam, options, size, out, seed, counter, command) -> np.ndarray:
    B = P.shape[0]
    small, cam4, cols, bg = _small_plan(cam, size, options, P.shape[1])
    shape = (B, size[1], size[0], 3)
    if out is None:
        out = np.empty(shape, np.uint8)
    elif not (isinstance(out, np.ndarray) and out.dtype == np.uint8 and out.shape == shape and out.flags.c_contiguous):
        raise ValueError(f"out must be a C-contiguous uint8 array of shape {shape}, got {checks._got(out)}")
    K.render_frames(P, n, cols, bg, cam4, options.radius, options.min_depth, options.antialias, _motion(P, small, options, command), out)
    _finish(out, options, seed, counter, (size[0] / cam.width, size[1] / cam.height))
    return out


def disc_ellipses(P_cam: np.ndarray, normals_cam: np.ndarray, cam: CameraIntrinsics, options: ImageOptions = ImageOptions()):
    """The exact image of each disc: ``(centre (N, 2), area (N,), drawn (N,))`` -- the
    ellipse's centre (its area centroid, which differs from the projection of the disc's
    centre: the perspective bias), its unclipped area in px^2, and whether it is drawn.
    Zeros where not drawn.

    >>> cam = CameraIntrinsics(fu=800., fv=800., u0=390., v0=291., width=780, height=582)
    >>> c, a, ok = disc_ellipses(np.array([[2.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]), cam)
    >>> c.round(6).tolist(), round(float(a[0]), 3), round(np.pi * (800 * 0.03 / 2) ** 2, 3), ok.tolist()
    ([[390.0, 291.0]], 452.389, 452.389, [True])
    """
    P, n = _geometry(P_cam, normals_cam, batch=False)
    res = np.zeros((P.shape[1], 4))
    K.ellipses(P[0], n[0], options.radius, _cam4(cam), options.min_depth, res)
    return res[:, :2], res[:, 2], res[:, 3] > 0
