"""Collection rules: the RL layer's doctests need the ``rl`` extra (torch, Stable-Baselines3)."""
import importlib.util

collect_ignore_glob = [] if importlib.util.find_spec("stable_baselines3") else ["vservo_gym/rl/*.py"]
