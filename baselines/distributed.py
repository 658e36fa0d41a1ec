"""Moved to :mod:`vservo_gym.rl.distributed`; re-exported for the repository's scripts."""
from vservo_gym.rl.distributed import *  # noqa: F401,F403
from vservo_gym.rl.distributed import __all__  # noqa: F401
