"""``vservo-gym``: the command line, composed here at the top of the package.

The subcommands live in :mod:`vservo_gym.tools` (see :mod:`vservo_gym.tools.cli`); this
module adds what the tools layer cannot import: trained agents from :mod:`vservo_gym.rl`
as ``--policy`` choices of ``evaluate`` and ``demo`` (shipped names or a path to a ``.zip``), and
the ``compare`` and ``leaderboard`` commands (:mod:`vservo_gym.rl.compare`).
"""
from __future__ import annotations

import sys

from vservo_gym.tools import cli as _tools_cli

RL_COMMANDS = {"compare": ("vservo_gym.rl.compare.study",
                           "compare policies and agents over a noise x dropout x FOV grid (tables, plots; --ray)"),
               "leaderboard": ("vservo_gym.rl.compare.leaderboard",
                               "the benchmark-v1 leaderboard: parked rates with CIs, paired tests against the planner")}


def main(argv: list[str] | None = None) -> int:
    from vservo_gym.rl.zoo import AgentPolicies  # no torch or SB3 until an agent is loaded

    return _tools_cli.main(argv, agents=AgentPolicies, commands=RL_COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
