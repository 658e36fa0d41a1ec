"""The package's layers: imports point down only, and nothing imports ``baselines``."""
import ast
import pathlib

import pytest

PKG = pathlib.Path(__file__).resolve().parents[1] / "vservo_gym"
# each layer may import the layers listed after it (and itself); rl (the RL glue and the
# shipped agents, optional extra) sits on top and is imported by no other layer
ORDER = ["rl", "tools", "envs", "policies", "control", "sim", "vision", "core"]
ALLOWED = {
    "rl": {"rl", "tools", "envs", "policies", "control", "sim", "vision", "root", "core"},
    "tools": {"tools", "envs", "policies", "control", "sim", "vision", "root", "core"},
    "envs": {"envs", "sim", "vision", "root", "core"},
    "policies": {"policies", "control", "vision", "sim", "core"},
    "control": {"control", "vision", "core"},
    "sim": {"sim", "vision", "core"},
    "vision": {"vision", "core"},
    "core": {"core"},  # geometry, named parameter layouts, field specs: numpy/numba only
}


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in ALLOWED else "root"


def _imports(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            yield node.module if node.level == 0 else "." * node.level + node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_imports_point_down(path):
    rel = path.relative_to(PKG)
    layer = rel.parts[0] if len(rel.parts) > 1 else "root"
    for mod in _imports(path):
        assert not mod.startswith("."), f"{rel}: relative import {mod} (use vservo_gym.<layer>...)"
        assert not mod.startswith("baselines"), f"{rel} imports {mod}: the package must not depend on baselines/"
        if mod.startswith("vservo_gym") and layer != "root":
            assert _layer(mod) in ALLOWED[layer], f"{rel} ({layer}) imports {mod} ({_layer(mod)}): imports point down only"


def test_importing_the_package_and_rl_loads_neither_torch_nor_sb3():
    import subprocess
    import sys

    code = ("import sys, vservo_gym, vservo_gym.rl, vservo_gym.rl.zoo, vservo_gym.rl.safe_io; "
            "assert not {'torch', 'stable_baselines3'} & set(sys.modules), sorted({'torch', 'stable_baselines3'} & set(sys.modules))")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=PKG.parent)
