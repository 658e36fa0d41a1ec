"""The simulator: configuration, kinematics, scenes, counter-based noise, the reward and
the compiled kernel that advances every env.

:mod:`~vservo_gym.sim.simulator` (:class:`ParkingConfig`, :class:`ParkingSim`) over
:mod:`~vservo_gym.sim.kernel`, which uses :mod:`~vservo_gym.sim.kinematics`,
:mod:`~vservo_gym.sim.noise` and :mod:`~vservo_gym.sim.reward`; scenes in
:mod:`~vservo_gym.sim.scenes`.
"""
from vservo_gym.sim.simulator import FAILURE_NAMES, ParkingConfig, ParkingSim, wrap_angle

__all__ = ["ParkingConfig", "ParkingSim", "FAILURE_NAMES", "wrap_angle"]
