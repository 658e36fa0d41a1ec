"""Moved to :mod:`vservo_gym.rl.compare.ray_tasks`; re-exported for the repository's scripts."""
from vservo_gym.rl.compare.ray_tasks import *  # noqa: F401,F403
from vservo_gym.rl.compare.ray_tasks import __all__  # noqa: F401
