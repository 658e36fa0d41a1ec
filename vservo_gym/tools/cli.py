"""``vservo-gym`` command line: one subcommand per module, imported only when used.

Each subcommand module exposes ``main(argv: list[str] | None = None, agents=None) -> int``;
``agents`` (the hook of :class:`vservo_gym.rl.zoo.AgentPolicies`, passed in by
:mod:`vservo_gym.cli`) adds trained agents to the ``--policy`` choices where a command takes a policy;
``commands`` adds subcommands from layers above this one (``compare``, from :mod:`vservo_gym.rl`).
"""
from __future__ import annotations

import importlib
import sys
from typing import Any

COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("vservo_gym.tools.demo", "roll out a policy and write camera/map frames (PNG) or a video"),
    "evaluate": ("vservo_gym.tools.evaluation", "evaluate a policy over many seeded episodes"),
    "reproduce": ("vservo_gym.tools.reproduce", "reproduce the paper's figures and a markdown summary"),
    "warmup": ("vservo_gym.tools.warmup", "compile the simulation kernels now (a fresh install compiles them at first use)"),
}


def _usage(commands: dict[str, tuple[str, str]]) -> str:
    lines = ["usage: vservo-gym [--version] <command> [options]", "", "commands:"]
    lines += [f"  {name:<10} {doc}" for name, (_, doc) in commands.items()]
    lines += ["", "vservo-gym <command> --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None, agents: Any = None, commands: dict[str, tuple[str, str]] | None = None) -> int:
    """Run one subcommand; ``commands`` (name -> (module, one-line doc)) adds to :data:`COMMANDS`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {**COMMANDS, **(commands or {})}
    if argv and argv[0] in ("-h", "--help"):
        print(_usage(commands))
        return 0
    if argv and argv[0] in ("-V", "--version"):
        from vservo_gym import __version__

        print(f"vservo-gym {__version__}")
        return 0
    if not argv:  # a command is required: like argparse, usage on stderr and exit 2
        print(_usage(commands) + "\nvservo-gym: error: a command is required", file=sys.stderr)
        return 2
    name = argv.pop(0)
    if name not in commands:
        print(f"vservo-gym: error: unknown command {name!r}; choose from {sorted(commands)}", file=sys.stderr)
        return 2
    module = importlib.import_module(commands[name][0])
    if name in ("evaluate", "demo"):
        return int(module.main(argv, agents=agents) or 0)
    return int(module.main(argv) or 0)


if __name__ == "__main__":
    sys.exit(main())
