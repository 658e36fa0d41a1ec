"""``python -m baselines.compare``: the comparison study, now in the package as
:mod:`vservo_gym.rl.compare` (``vservo-gym compare``); this name stays for the repository's scripts."""
from __future__ import annotations

from vservo_gym.rl.compare.grid import *  # noqa: F401,F403
from vservo_gym.rl.compare.grid import __all__, run_cli  # noqa: F401


def main(argv: list[str] | None = None):
    """The command line of :func:`vservo_gym.rl.compare.grid.run_cli`; returns its result."""
    return run_cli(argv, prog="python -m baselines.compare")


if __name__ == "__main__":
    main()
