"""Moved to :mod:`vservo_gym.rl.motion` (the installed package); re-exported here for old imports."""
from vservo_gym.rl.motion import MotionTracker

__all__ = ["MotionTracker"]
