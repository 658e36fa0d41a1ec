"""Settings of :class:`~vservo_gym.policies.analytic.AnalyticPolicy`: :class:`AnalyticOptions`."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from vservo_gym.policies._checks import _check_fields, _int, _real, _reals
from vservo_gym.vision.checks import boolean

__all__ = ["AnalyticOptions"]


@dataclasses.dataclass(frozen=True)
class AnalyticOptions:
    """Settings of :class:`AnalyticPolicy`'s mechanisms 1-10 (its class docstring); ``None``
    switches a mechanism off.  The defaults are the shipped policy; :meth:`paper` is the
    paper's plain law with every addition off.

    :param error_from_motion: the error ``e`` from the motion estimate (1).
    :param structure_refine: refine with the known structure once the scale is known (2).
    :param theta_gain, t_gain, rho_gain: filter gains in (0, 1] (1 = no filtering) (3).
    :param accel_limits: ``(a_v, a_w)`` the commands respect (4); ``None``: off.
    :param dock_lateral, dock_heading, dock_window, dock_lever, dock_restart: docking (5).
    :param freeze_band: clock freeze band (6).
    :param latch_stop, pos_hold, hold_window, hold_excitation: the latched stop and hold (7-8).
    :param stop_heading, stop_window, release_factor, release_window: the stop rule (9).
    :param clock_cap: cap of the clock ``t`` of (49)/(52) (10).
    :param scale_min: ``sum (v dt)^2`` (m^2) before the online ``1/X_i*`` is used.
    :param depth_weight_min: weight ``sum |T/X*|^2`` before the averaged depth ratios are used.

    Every field is checked on construction (``TypeError`` for a wrong type, ``ValueError`` out of range, naming
    the field; numpy values are stored as float, int, bool, tuple): the five switches bools; the gains in (0, 1];
    the windows ints in [1, 10000] frames; ``pos_hold``, ``dock_lateral`` None or in (0, 1] m; ``stop_heading``
    None or in (0, pi] rad, ``dock_heading`` in (0, pi] rad; ``release_factor`` in (1, 1000], ``dock_restart``
    None or in (1, 1000]; ``accel_limits`` None or two in (0, 1000] (m/s^2, rad/s^2); ``freeze_band`` None or in
    (0, 1000]; ``clock_cap`` None or in (0, 1e6] s; ``scale_min`` (m^2), ``depth_weight_min`` in [0, 1000].
    """

    error_from_motion: bool = True
    structure_refine: bool = True
    theta_gain: float = 0.05
    t_gain: float = 0.03
    rho_gain: float = 0.5
    latch_stop: bool = True
    pos_hold: float | None = 0.002
    hold_window: int = 3
    stop_heading: float | None = 0.003
    stop_window: int = 5
    release_factor: float = 3.0
    release_window: int = 10
    hold_excitation: bool = False
    accel_limits: tuple[float, float] | None = (0.5, float(np.deg2rad(100.0)))
    freeze_band: float | None = 3.0
    dock_lateral: float | None = 0.003
    dock_heading: float = 0.02
    dock_window: int = 3
    dock_lever: bool = True
    dock_restart: float | None = 10.0
    clock_cap: float | None = None
    scale_min: float = 1e-3
    depth_weight_min: float = 0.5

    def __post_init__(self) -> None:
        _check_fields(self, _OPTION_CHECKS)

    @classmethod
    def paper(cls) -> "AnalyticOptions":
        """The paper's plain law: ``rho`` from the image, no filters, no latch, no limits."""
        return cls(error_from_motion=False, structure_refine=False, latch_stop=False, hold_excitation=False,
                   theta_gain=1.0, t_gain=1.0, rho_gain=1.0, pos_hold=None, stop_heading=None, accel_limits=None,
                   freeze_band=None, dock_lateral=None, clock_cap=None)


#: the check of each :class:`AnalyticOptions` field (its docstring); flags: ``(`` low end open, ``N`` None allowed
_OPTION_CHECKS = {
    **dict.fromkeys(("error_from_motion", "structure_refine", "latch_stop", "hold_excitation", "dock_lever"), boolean),
    **dict.fromkeys(("theta_gain", "t_gain", "rho_gain"), _real(0.0, 1.0, "(")), "release_factor": _real(1.0, 1e3, "("),
    **dict.fromkeys(("hold_window", "stop_window", "release_window", "dock_window"), _int(1, 10_000, "frames")),
    "pos_hold": _real(0.0, 1.0, "(N", "m"), "dock_lateral": _real(0.0, 1.0, "(N", "m"), "dock_restart": _real(1.0, 1e3, "(N"),
    "stop_heading": _real(0.0, math.pi, "(N", "rad"), "dock_heading": _real(0.0, math.pi, "(", "rad"), "freeze_band": _real(0.0, 1e3, "(N"),
    "accel_limits": _reals(0.0, 1e3, (2, 2), "(N", "m/s^2, rad/s^2"), "clock_cap": _real(0.0, 1e6, "(N", "s"),
    "scale_min": _real(0.0, 1e3, "", "m^2"), "depth_weight_min": _real(0.0, 1e3)}
