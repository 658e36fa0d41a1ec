"""Rendering of one visual-servoing frame: camera image (left) and top-down map of F* (right).

:func:`render_frame` is a pure function of its arguments (no environment state), so the
environment's ``render()``, the demo and the figure scripts all draw the same picture.

Left panel -- the camera image, as in the paper's Figs. 3 and 6:
    light background of the camera's ``width x height`` scaled to :data:`PANEL_H` pixels high
    (``u`` right, ``v`` down, same as the camera), the margin band ``camera.margin_px`` shaded,
    current features as filled circles, desired features as hollow diamonds in the same
    colour (one colour per feature index, :data:`PALETTE`), a faint cross at the principal
    point and a text overlay (``text``, lines separated by ``"\\n"``). Features with
    ``visible == False`` or non-finite/off-image pixels are not drawn.

Right panel -- top view of the desired frame ``F*`` (looking down the z axis):
    **x\\* points up the page, y\\* points left**, so the view is right-handed with z towards
    the viewer, a heading ``h`` (counter-clockwise from x\\*) turns counter-clockwise on the
    page, and "left" in the map is "left" in the camera image. Shown: a metric grid with a
    scale bar, the features as coloured dots, the goal pose as an outlined triangle at
    ``(0, 0, 0)``, the trail as a polyline, the camera's horizontal field-of-view wedge and the
    robot as a filled triangle at ``pose`` pointing along its heading.

The output size depends only on the camera (``(PANEL_H, left_width + MAP_W, 3)``, both even,
so frames can go straight into an H.264 encoder). For a steady video pass a fixed
``map_extent`` (e.g. :func:`auto_map_extent` computed once at reset); the automatic extent is
snapped to a coarse grid so it changes rarely.

Example::

    >>> import numpy as np
    >>> from vservo_gym.vision.camera import CameraIntrinsics
    >>> cam = CameraIntrinsics(fu=700., fv=700., u0=340., v0=210., width=680, height=420)
    >>> pts = np.array([[2.0, 0.3, -0.4], [2.5, -0.2, -0.3]])
    >>> img = render_frame(cam, pts, np.array([-1.0, 0.2, 0.1]), np.zeros((0, 2)),
    ...                    np.array([[300., 300.], [400., 320.]]), np.array([True, True]),
    ...                    np.array([[250., 330.], [420., 300.]]), text="t = 0.0 s")
    >>> img.shape, img.dtype
    ((420, 1100, 3), dtype('uint8'))
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from vservo_gym.vision.camera import CameraIntrinsics

__all__ = [
    "PANEL_H",
    "MAP_W",
    "PALETTE",
    "feature_color",
    "frame_shape",
    "image_to_panel",
    "auto_map_extent",
    "render_frame",
]

PANEL_H = 420
"""Height in pixels of both panels (and of the output frame)."""
MAP_W = 420
"""Width in pixels of the map panel."""

# RGB, tab10 followed by six more distinct hues; feature i gets PALETTE[i % 16].
PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
    (0, 0, 128), (128, 0, 0), (0, 128, 128), (255, 215, 0), (0, 0, 0), (128, 128, 0),
)

_BG = (250, 250, 250)        # camera image background
_MARGIN = (222, 222, 228)    # shaded margin band
_MAP_BG = (255, 255, 255)
_GRID = (228, 228, 228)
_AXIS = (170, 170, 170)
_TEXT = (20, 20, 20)
_ROBOT = (30, 30, 30)
_GOAL = (0, 150, 0)
_TRAIL = (60, 90, 200)
_FOV = (255, 200, 120)
_SHIFT = 4                   # sub-pixel bits for cv2 drawing
_ONE = 1 << _SHIFT
_AA = cv2.LINE_AA
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def feature_color(i: int) -> tuple[int, int, int]:
    """RGB colour of feature ``i`` (the same in both panels and in every frame)."""
    return PALETTE[i % len(PALETTE)]


def _left_width(camera: CameraIntrinsics) -> int:
    w = int(round(camera.width * PANEL_H / camera.height))
    return max(2, w + (w % 2))


def frame_shape(camera: CameraIntrinsics) -> tuple[int, int, int]:
    """Shape ``(H, W, 3)`` of every frame :func:`render_frame` returns for ``camera``."""
    return (PANEL_H, _left_width(camera) + MAP_W, 3)


def image_to_panel(camera: CameraIntrinsics, uv: np.ndarray) -> np.ndarray:
    """Camera pixels ``(..., 2)`` to (column, row) float coordinates in the output frame."""
    uv = np.asarray(uv, dtype=float)
    s = np.array([_left_width(camera) / camera.width, PANEL_H / camera.height])
    return uv * s


def _nice_step(span: float, target_lines: float = 6.0) -> float:
    raw = max(span, 1e-9) / target_lines
    mag = 10.0 ** np.floor(np.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * mag >= raw:
            return float(m * mag)
    return float(10.0 * mag)


def auto_map_extent(
    points: np.ndarray,
    poses: np.ndarray | None = None,
    pad: float = 0.15,
    snap: float = 0.5,
) -> tuple[float, float, float, float]:
    """Extent ``(xmin, xmax, ymin, ymax)`` in metres covering the points' ``(x, y)``, the given
    ``poses``/trail ``(..., >=2)`` and the goal ``(0, 0)``, padded by ``pad`` (fraction, at least
    0.3 m) and snapped outwards to multiples of ``snap`` metres. Non-finite rows are ignored."""
    xy = [np.zeros((1, 2))]
    for arr in (points, poses):
        if arr is None:
            continue
        a = np.asarray(arr, dtype=float)
        if a.size == 0 or a.shape[-1] < 2:
            continue
        a = a.reshape(-1, a.shape[-1])[:, :2]
        xy.append(a[np.all(np.isfinite(a), axis=1)])
    xy = np.concatenate(xy)
    # keep absurdly far positions (a diverged run) from squashing the map to nothing
    xy = np.clip(xy, -1e3, 1e3)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    p = np.maximum(pad * (hi - lo).max(), 0.3)
    lo, hi = lo - p, hi + p
    if snap > 0:
        lo, hi = np.floor(lo / snap) * snap, np.ceil(hi / snap) * snap
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def _valid_extent(ext) -> tuple[float, float, float, float] | None:
    if ext is None:
        return None
    try:
        e = tuple(float(v) for v in ext)
    except (TypeError, ValueError):
        return None
    if len(e) != 4 or not all(np.isfinite(e)) or e[1] <= e[0] or e[3] <= e[2]:
        return None
    return e


class _MapView:
    """Metric (x*, y*) to map-panel pixels: x* up, y* left, isotropic, centred."""

    def __init__(self, ext: tuple[float, float, float, float], x0: int) -> None:
        xmin, xmax, ymin, ymax = ext
        m = 12  # pixel border
        self.scale = min((PANEL_H - 2 * m) / (xmax - xmin), (MAP_W - 2 * m) / (ymax - ymin))
        self.xc, self.yc = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
        self.col0 = x0 + 0.5 * MAP_W
        self.row0 = 0.5 * PANEL_H
        self.x0 = x0

    def px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        out = np.empty(xy.shape[:-1] + (2,))
        out[..., 0] = self.col0 - (xy[..., 1] - self.yc) * self.scale
        out[..., 1] = self.row0 - (xy[..., 0] - self.xc) * self.scale
        return out

    def metric_bounds(self) -> tuple[float, float, float, float]:
        hx, hy = 0.5 * PANEL_H / self.scale, 0.5 * MAP_W / self.scale
        return (self.xc - hx, self.xc + hx, self.yc - hy, self.yc + hy)


def _fix(p: np.ndarray) -> np.ndarray:
    """Float pixel coords to the int32 fixed-point cv2 wants (with ``shift=_SHIFT``)."""
    return np.round(np.asarray(p, dtype=float) * _ONE).astype(np.int32)


def _pt(p) -> tuple[int, int]:
    return (int(round(p[0] * _ONE)), int(round(p[1] * _ONE)))


@lru_cache(maxsize=8)
def _camera_background(camera: CameraIntrinsics) -> np.ndarray:
    w = _left_width(camera)
    img = np.empty((PANEL_H, w, 3), np.uint8)
    img[:] = _BG
    sx, sy = w / camera.width, PANEL_H / camera.height
    mu, mv = camera.margin_px
    cu, cv = int(round(mu * sx)), int(round(mv * sy))
    if cu > 0:
        img[:, :cu] = _MARGIN
        img[:, w - cu:] = _MARGIN
    if cv > 0:
        img[:cv] = _MARGIN
        img[PANEL_H - cv:] = _MARGIN
    pc = (camera.u0 * sx, camera.v0 * sy)
    r = 8
    cv2.line(img, _pt((pc[0] - r, pc[1])), _pt((pc[0] + r, pc[1])), _AXIS, 1, _AA, _SHIFT)
    cv2.line(img, _pt((pc[0], pc[1] - r)), _pt((pc[0], pc[1] + r)), _AXIS, 1, _AA, _SHIFT)
    cv2.rectangle(img, (0, 0), (w - 1, PANEL_H - 1), (90, 90, 90), 1)
    # legend
    y = PANEL_H - 12
    cv2.circle(img, _pt((14, y - 4)), 5 * _ONE, (90, 90, 90), -1, _AA, _SHIFT)
    cv2.putText(img, "current", (24, y), _FONT, 0.4, _TEXT, 1, _AA)
    d = 6
    diamond = _fix([[90, y - 4 - d], [90 + d, y - 4], [90, y - 4 + d], [90 - d, y - 4]])
    cv2.polylines(img, [diamond], True, (90, 90, 90), 2, _AA, _SHIFT)
    cv2.putText(img, "desired", (100, y), _FONT, 0.4, _TEXT, 1, _AA)
    img.setflags(write=False)
    return img


@lru_cache(maxsize=16)
def _map_background(ext: tuple[float, float, float, float]) -> np.ndarray:
    view = _MapView(ext, 0)
    img = np.empty((PANEL_H, MAP_W, 3), np.uint8)
    img[:] = _MAP_BG
    bx0, bx1, by0, by1 = view.metric_bounds()
    step = _nice_step(max(bx1 - bx0, by1 - by0))
    for xv in np.arange(np.ceil(bx0 / step) * step, bx1, step):   # rows of constant x*
        r = view.px(np.array([xv, 0.0]))[1]
        col = _AXIS if abs(xv) < 1e-9 else _GRID
        cv2.line(img, _pt((0, r)), _pt((MAP_W, r)), col, 1, _AA, _SHIFT)
    for yv in np.arange(np.ceil(by0 / step) * step, by1, step):   # columns of constant y*
        c = view.px(np.array([0.0, yv]))[0]
        col = _AXIS if abs(yv) < 1e-9 else _GRID
        cv2.line(img, _pt((c, 0)), _pt((c, PANEL_H)), col, 1, _AA, _SHIFT)
    # scale bar, bottom right
    L = step * view.scale
    x1, y1 = MAP_W - 14, PANEL_H - 14
    cv2.line(img, _pt((x1 - L, y1)), _pt((x1, y1)), _TEXT, 2, _AA, _SHIFT)
    for xe in (x1 - L, x1):
        cv2.line(img, _pt((xe, y1 - 4)), _pt((xe, y1 + 4)), _TEXT, 1, _AA, _SHIFT)
    label = f"{step:g} m"
    (tw, _), _ = cv2.getTextSize(label, _FONT, 0.4, 1)
    cv2.putText(img, label, (int(x1 - L / 2 - tw / 2), y1 - 7), _FONT, 0.4, _TEXT, 1, _AA)
    # axis key, bottom left: x* up, y* left
    o = np.array([40.0, PANEL_H - 16.0])
    cv2.arrowedLine(img, _pt(o), _pt(o + (0, -26)), _TEXT, 1, _AA, _SHIFT, 0.25)
    cv2.arrowedLine(img, _pt(o), _pt(o + (-26, 0)), _TEXT, 1, _AA, _SHIFT, 0.25)
    cv2.putText(img, "x*", (int(o[0]) + 4, int(o[1]) - 20), _FONT, 0.4, _TEXT, 1, _AA)
    cv2.putText(img, "y*", (int(o[0]) - 34, int(o[1]) - 4), _FONT, 0.4, _TEXT, 1, _AA)
    cv2.putText(img, "top view of F*", (8, 16), _FONT, 0.45, _TEXT, 1, _AA)
    cv2.line(img, (0, 0), (0, PANEL_H - 1), (90, 90, 90), 1)
    img.setflags(write=False)
    return img


def _triangle(center: np.ndarray, heading_px: float, size: float) -> np.ndarray:
    """Isoceles triangle in panel pixels pointing along the screen angle ``heading_px``."""
    c, s = np.cos(heading_px), np.sin(heading_px)
    fwd, left = np.array([c, s]), np.array([-s, c])
    return np.stack([
        center + 1.4 * size * fwd,
        center - 0.8 * size * fwd + 0.8 * size * left,
        center - 0.5 * size * fwd,
        center - 0.8 * size * fwd - 0.8 * size * left,
    ])


def _as_xy(a, n_cols: int) -> np.ndarray:
    a = np.asarray(a, dtype=float) if a is not None else np.zeros((0, n_cols))
    if a.size == 0:
        return np.zeros((0, n_cols))
    return a.reshape(-1, a.shape[-1])


def _screen_dir(h: float) -> np.ndarray:
    """Screen direction (col, row) of the metric heading ``h`` (x* up, y* left)."""
    return np.array([-np.sin(h), -np.cos(h)])


def render_frame(
    camera: CameraIntrinsics,
    points: np.ndarray,
    pose: np.ndarray,
    trail: np.ndarray,
    uv: np.ndarray,
    visible: np.ndarray,
    uv_desired: np.ndarray,
    text: str = "",
    map_extent: tuple[float, float, float, float] | None = None,
) -> np.ndarray:
    """Draw one frame: camera image (left) and top-down map of ``F*`` (right).

    Args:
        camera: intrinsics; fixes the output size (:func:`frame_shape`).
        points: ``(N, 3)`` feature points in ``F*`` (metres).
        pose: ``(3,)`` camera pose ``(x, y, h)`` in ``F*``; not drawn if non-finite.
        trail: ``(T, 2)`` (or ``(T, 3)``) past camera positions in ``F*``; may be empty.
        uv: ``(N, 2)`` current measured pixels ``(u, v)``.
        visible: ``(N,)`` bool; features with ``False`` are not drawn in the image.
        uv_desired: ``(N, 2)`` desired pixels (hollow diamonds).
        text: overlay in the image's top-left corner, ``"\\n"`` separates lines.
        map_extent: ``(xmin, xmax, ymin, ymax)`` in metres of ``F*``; ``None`` (or an invalid
            extent) -> :func:`auto_map_extent` of points, trail, pose and goal.

    Returns:
        ``(PANEL_H, W, 3)`` uint8 RGB, ``W`` even and constant for a given camera.
    """
    left_w = _left_width(camera)
    out = np.empty((PANEL_H, left_w + MAP_W, 3), np.uint8)
    left = out[:, :left_w]
    right = out[:, left_w:]
    left[:] = _camera_background(camera)

    pts = _as_xy(points, 3)
    trail_xy = _as_xy(trail, 2)
    pose = np.asarray(pose, dtype=float).reshape(-1)
    pose_ok = pose.size >= 3 and bool(np.all(np.isfinite(pose[:3])))

    # ---- camera image -------------------------------------------------------------------
    sx, sy = left_w / camera.width, PANEL_H / camera.height
    lim = np.array([camera.width, camera.height], dtype=float)

    def _in_image(q: np.ndarray) -> np.ndarray:
        if q.size == 0:
            return np.zeros(len(q), bool)
        return np.all(np.isfinite(q), axis=1) & np.all(q >= -8, axis=1) & np.all(q <= lim + 8, axis=1)

    uvd = _as_xy(uv_desired, 2)[:, :2]
    d = 7.0
    for i in np.flatnonzero(_in_image(uvd)):
        c = uvd[i] * (sx, sy)
        dia = _fix(c + np.array([[0, -d], [d, 0], [0, d], [-d, 0]]))
        cv2.polylines(left, [dia], True, feature_color(int(i)), 2, _AA, _SHIFT)

    uvc = _as_xy(uv, 2)[:, :2]
    vis = np.zeros(len(uvc), bool)
    if visible is not None:
        v = np.asarray(visible).reshape(-1).astype(bool)
        n = min(len(v), len(uvc))
        vis[:n] = v[:n]
    for i in np.flatnonzero(vis & _in_image(uvc)):
        c = _pt(uvc[i] * (sx, sy))
        cv2.circle(left, c, 6 * _ONE, feature_color(int(i)), -1, _AA, _SHIFT)
        cv2.circle(left, c, 6 * _ONE, (40, 40, 40), 1, _AA, _SHIFT)

    if text:
        for k, line in enumerate(str(text).split("\n")):
            cv2.putText(left, line, (8, 18 + 17 * k), _FONT, 0.45, _TEXT, 1, _AA)

    # ---- map ----------------------------------------------------------------------------
    ext = _valid_extent(map_extent)
    if ext is None:
        extra = [trail_xy[:, :2]] if len(trail_xy) else []
        if pose_ok:
            extra.append(pose[None, :2])
        ext = auto_map_extent(pts, np.concatenate(extra) if extra else None)
    right[:] = _map_background(ext)
    view = _MapView(ext, 0)
    big = 4.0 * max(PANEL_H, MAP_W)  # clip far-away geometry to keep cv2 ints small

    if pose_ok:  # field-of-view wedge, translucent, drawn first (under everything else)
        c = view.px(pose[:2])
        if np.all(np.abs(c) < big):
            h = pose[2]
            a_left = np.arctan2(camera.u0, camera.fu)
            a_right = np.arctan2(camera.width - camera.u0, camera.fu)
            R = 2.0 * max(PANEL_H, MAP_W)
            poly = np.stack([c, c + R * _screen_dir(h + a_left), c + R * _screen_dir(h - a_right)])
            overlay = right.copy()
            cv2.fillPoly(overlay, [_fix(poly)], _FOV, _AA, _SHIFT)
            cv2.addWeighted(overlay, 0.35, right, 0.65, 0.0, dst=right)
            for e in poly[1:]:
                cv2.line(right, _pt(c), _pt(e), (230, 150, 60), 1, _AA, _SHIFT)

    # trail
    if len(trail_xy):
        tp = view.px(trail_xy[:, :2])
        ok = np.all(np.isfinite(tp), axis=1) & np.all(np.abs(tp) < big, axis=1)
        if ok.sum() >= 2:
            cv2.polylines(right, [_fix(tp[ok])], False, _TRAIL, 2, _AA, _SHIFT)

    # features
    if len(pts) and pts.shape[1] >= 2:
        fp = view.px(pts[:, :2])
        for i in range(len(fp)):
            if np.all(np.isfinite(fp[i])) and np.all(np.abs(fp[i]) < big):
                cv2.circle(right, _pt(fp[i]), 5 * _ONE, feature_color(i), -1, _AA, _SHIFT)
                cv2.circle(right, _pt(fp[i]), 5 * _ONE, (40, 40, 40), 1, _AA, _SHIFT)

    # robot
    if pose_ok:
        c = view.px(pose[:2])
        if np.all(np.abs(c) < big):
            dvec = _screen_dir(pose[2])
            tri = _fix(_triangle(c, np.arctan2(dvec[1], dvec[0]), 11.0))
            cv2.fillPoly(right, [tri], _ROBOT, _AA, _SHIFT)
            cv2.circle(right, _pt(c), 2 * _ONE, (255, 255, 255), -1, _AA, _SHIFT)

    # goal pose: outlined triangle at the origin, heading 0 (on top,
    # so that it stays visible when the robot parks on it)
    g = view.px(np.zeros(2))
    if np.all(np.abs(g) < big):
        tri = _triangle(g, np.arctan2(*_screen_dir(0.0)[::-1]), 11.0)
        cv2.polylines(right, [_fix(tri)], True, _GOAL, 2, _AA, _SHIFT)

    return out
