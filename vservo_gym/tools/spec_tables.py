"""The README's table of the env keywords, generated from the field specs
(:mod:`vservo_gym.core.fields`) of :class:`~vservo_gym.sim.ParkingConfig` (its ``limits`` as the
:class:`~vservo_gym.sim.kinematics.RobotLimits` keywords) and
:class:`~vservo_gym.envs.observation.ObservationConfig`, so that it cannot drift from the checks.

``python -m vservo_gym.tools.spec_tables --write`` rewrites the table between the README's
``<!-- spec-table:begin -->`` and ``<!-- spec-table:end -->`` lines; ``--check`` (what
``tests/test_readme.py`` runs) exits 1 when they differ.
"""
from __future__ import annotations

import argparse
import pathlib
import sys

from vservo_gym.core import fields as F
from vservo_gym.envs.observation import ObservationConfig
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim.kinematics import RobotLimits

__all__ = ["README", "BEGIN", "END", "table", "updated"]

README = pathlib.Path(__file__).resolve().parents[2] / "README.md"
BEGIN, END = "<!-- spec-table:begin -->", "<!-- spec-table:end -->"
#: the env's own keywords (not config fields; checked by the env and the TimeLimit)
_ENV_ROWS = ["| `max_episode_steps` | `1000` | int >= 1 (the `TimeLimit`; the vector env's own limit) |",
             '| `render_mode` | `None` | `None` or `"rgb_array"` |']


def table() -> str:
    """The markdown table: every spec'd keyword, its default and what it accepts."""
    cfg = ParkingConfig()
    names = list(F.specs(ParkingConfig))
    at = names.index("limits")
    rows = (F.markdown_rows(cfg, names[:at]) + F.markdown_rows(RobotLimits()) + F.markdown_rows(cfg, names[at + 1:])
            + F.markdown_rows(ObservationConfig()) + _ENV_ROWS)
    return "\n".join(["| keyword | default | accepts |", "|---|---|---|", *rows])


def updated(text: str) -> str:
    """``text`` (the README) with the table between the markers regenerated."""
    if text.count(BEGIN) != 1 or text.count(END) != 1:
        raise ValueError(f"README must hold exactly one {BEGIN} ... {END} block")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{table()}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vservo_gym.tools.spec_tables", description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", action="store_true", help="rewrite the README's table")
    g.add_argument("--check", action="store_true", help="exit 1 if the README's table differs from the specs")
    args = p.parse_args(argv)
    text = README.read_text()
    new = updated(text)
    if args.write:
        if new != text:
            README.write_text(new)
        return 0
    if new != text:
        print("README.md's keyword table differs from the field specs: run python -m vservo_gym.tools.spec_tables --write",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
