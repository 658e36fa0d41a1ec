"""The agents shipped with the package (package data in :data:`AGENTS_DIR`), below every loader
(:mod:`vservo_gym.rl.zoo`, :mod:`vservo_gym.rl.bc`, :mod:`vservo_gym.rl.pixels`): a shipped file
must match ``AGENTS_DIR/SHA256SUMS``, a user's is checked when its folder has one."""
from __future__ import annotations

from pathlib import Path

__all__ = ["AGENTS_DIR", "shipped_agents", "shipped_bc_agents", "is_shipped"]

AGENTS_DIR = Path(__file__).resolve().parent / "agents"  #: the shipped agents (package data)


def shipped_agents() -> list[str]:
    """Names of the SB3 agents in :data:`AGENTS_DIR` (``<name>.zip`` with its ``<name>.json``)."""
    return sorted(p.stem for p in AGENTS_DIR.glob("*.zip") if p.with_suffix(".json").is_file()) if AGENTS_DIR.is_dir() else []


def shipped_bc_agents() -> list[str]:
    """Names of the behaviour-cloned agents in :data:`AGENTS_DIR` (``<name>.pt``, :mod:`vservo_gym.rl.bc`)."""
    return sorted(p.stem for p in AGENTS_DIR.glob("*.pt")) if AGENTS_DIR.is_dir() else []


def is_shipped(path: str | Path) -> bool:
    """Whether ``path`` lies in :data:`AGENTS_DIR` (its checksum is then required)."""
    return Path(path).resolve().parent == AGENTS_DIR.resolve()
