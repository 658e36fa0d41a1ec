"""Moved to :mod:`vservo_gym.rl.compare.stats`; re-exported for the repository's scripts."""
from vservo_gym.rl.compare.stats import *  # noqa: F401,F403
from vservo_gym.rl.compare.stats import __all__  # noqa: F401
