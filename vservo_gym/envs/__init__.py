"""Gymnasium environments: :class:`ParkingEnv`, :class:`ParkingGoalEnv` and the batched
:class:`ParkingVectorEnv`."""
from vservo_gym.envs.parking import ParkingEnv, ParkingGoalEnv

__all__ = ["ParkingEnv", "ParkingGoalEnv"]
