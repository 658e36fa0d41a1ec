"""Settings of :class:`~vservo_gym.policies.analytic.AnalyticPolicy`: :class:`AnalyticOptions`."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from vservo_gym.core import fields as F

__all__ = ["AnalyticOptions"]


_GAIN = {"low": 0.0, "high": 1.0, "low_open": True}  # filter gains: 1 = no filtering
_WINDOW = {"low": 1, "high": 10_000, "unit": "frames"}


@F.specified()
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
    the field; numpy values are stored as float, int, bool, tuple), from the field specs:

    {spec_table}
    """

    error_from_motion: bool = F.boolean(True)
    structure_refine: bool = F.boolean(True)
    theta_gain: float = F.real(0.05, **_GAIN)
    t_gain: float = F.real(0.03, **_GAIN)
    rho_gain: float = F.real(0.5, **_GAIN)
    latch_stop: bool = F.boolean(True)
    pos_hold: float | None = F.real(0.002, 0.0, 1.0, low_open=True, none_ok=True, unit="m")
    hold_window: int = F.integer(3, **_WINDOW)
    stop_heading: float | None = F.real(0.003, 0.0, math.pi, low_open=True, none_ok=True, unit="rad")
    stop_window: int = F.integer(5, **_WINDOW)
    release_factor: float = F.real(3.0, 1.0, 1e3, low_open=True)
    release_window: int = F.integer(10, **_WINDOW)
    hold_excitation: bool = F.boolean(False)
    accel_limits: tuple[float, float] | None = F.reals((0.5, float(np.deg2rad(100.0))), 0.0, 1e3, (2, 2), low_open=True,
                                                       none_ok=True, unit="m/s^2, rad/s^2")
    freeze_band: float | None = F.real(3.0, 0.0, 1e3, low_open=True, none_ok=True)
    dock_lateral: float | None = F.real(0.003, 0.0, 1.0, low_open=True, none_ok=True, unit="m")
    dock_heading: float = F.real(0.02, 0.0, math.pi, low_open=True, unit="rad")
    dock_window: int = F.integer(3, **_WINDOW)
    dock_lever: bool = F.boolean(True)
    dock_restart: float | None = F.real(10.0, 1.0, 1e3, low_open=True, none_ok=True)
    clock_cap: float | None = F.real(None, 0.0, 1e6, low_open=True, none_ok=True, unit="s")
    scale_min: float = F.real(1e-3, 0.0, 1e3, unit="m^2")
    depth_weight_min: float = F.real(0.5, 0.0, 1e3)

    def __post_init__(self) -> None:
        F.validate(self)

    @classmethod
    def paper(cls) -> "AnalyticOptions":
        """The paper's plain law: ``rho`` from the image, no filters, no latch, no limits."""
        return cls(error_from_motion=False, structure_refine=False, latch_stop=False, hold_excitation=False,
                   theta_gain=1.0, t_gain=1.0, rho_gain=1.0, pos_hold=None, stop_heading=None, accel_limits=None,
                   freeze_band=None, dock_lateral=None, clock_cap=None)
