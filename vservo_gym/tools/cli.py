"""``vservo-gym`` command line: one subcommand per module, imported only when used.

Each subcommand module exposes ``main(argv: list[str] | None = None) -> int``.
"""
from __future__ import annotations

import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("vservo_gym.tools.demo", "roll out a policy and write camera/map frames (PNG) or a video"),
    "evaluate": ("vservo_gym.tools.evaluation", "evaluate a policy over many seeded episodes"),
    "reproduce": ("vservo_gym.tools.reproduce", "reproduce the paper's figures and a markdown summary"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: vservo-gym <command> [options]\n\ncommands:")
        for name, (_, doc) in COMMANDS.items():
            print(f"  {name:<10} {doc}")
        return 0
    name = argv.pop(0)
    if name not in COMMANDS:
        print(f"vservo-gym: unknown command {name!r}; choose from {sorted(COMMANDS)}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(argv) or 0)


if __name__ == "__main__":
    sys.exit(main())
