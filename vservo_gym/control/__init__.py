"""Control: the error system and the time-varying controller of Sections IV-V
(:mod:`~vservo_gym.control.law`), with the gain conditions that the printed gains violate."""
from vservo_gym.control.law import *  # noqa: F401,F403
from vservo_gym.control.law import __all__  # noqa: F401
