"""The agent files committed with the repository load outside it (issue 18, defect 1): their
pickled policy class names the package (``vservo_gym.rl.sb3.MirrorPolicy``), not ``baselines``,
so SB3's own loader (``trust=True``) works where ``baselines/`` is not importable."""
import base64
import json
import os
import pickletools
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
AGENT_ZIPS = sorted([*(ROOT / "baselines").glob("*/*.zip"), *(ROOT / "vservo_gym" / "rl" / "agents").glob("*.zip")])
INIT = ROOT / "baselines" / "init"
OLD_ZIP_SHA256 = "c728a492af499024d57852d635715a71273510f5c7be71195b14310c3e4f5100"  #: ppo_motion.zip of 0.6.1 and before


def _policy_class(path: Path) -> dict:
    with zipfile.ZipFile(path) as z:
        return json.loads(z.read("data"))["policy_class"]


def _as_old_file(new: Path, out: Path) -> Path:
    """``new`` with its policy class pointed back at ``baselines.common``: the file as 0.6.1 shipped it."""
    from vservo_gym.rl.safe_zip import repoint_policy_class

    return repoint_policy_class(new, out, "baselines.common")


@pytest.mark.parametrize("path", AGENT_ZIPS, ids=lambda p: str(p.relative_to(ROOT)))
def test_committed_agent_zips_name_their_policy_class_in_the_package(path):
    pc = _policy_class(path)
    # the strings of the pickled reference (read with pickletools: nothing is unpickled): module, class name
    strings = [arg for op, arg, _ in pickletools.genops(base64.b64decode(pc[":serialized:"])) if isinstance(arg, str)]
    modules = {pc["__module__"], strings[0]}
    assert not {m for m in modules if m.split(".")[0] == "baselines"}, (path, modules)


def test_the_old_file_is_rebuilt_byte_for_byte(tmp_path):
    """Only the policy class changed in the re-saved file: pointing it back gives the old bytes
    (so its weights, and its actions, are the old file's), and a file already in the package is
    rewritten to itself."""
    from vservo_gym.rl.safe_io import sha256
    from vservo_gym.rl.safe_zip import repoint_policy_class

    old = _as_old_file(INIT / "ppo_motion.zip", tmp_path / "ppo_motion.zip")
    assert sha256(old) == OLD_ZIP_SHA256 and _policy_class(old)["__module__"] == "baselines.common"
    assert sha256(repoint_policy_class(old, tmp_path / "new.zip")) == sha256(INIT / "ppo_motion.zip")
    for path in AGENT_ZIPS:
        assert sha256(repoint_policy_class(path, tmp_path / "same.zip")) == sha256(path), path


_OUTSIDE = r'''
import json, sys
import numpy as np
import torch
torch.set_num_threads(1)
from vservo_gym.rl.zoo import load
folder, old_folder = sys.argv[1], sys.argv[2]
x = np.random.default_rng(0).normal(size=(300, load("ppo_motion", folder).spec.dim)).astype(np.float32) * 2
trusted, safe = load("ppo_motion", folder, trust=True), load("ppo_motion", folder)
out = {"baselines_imported": "baselines" in sys.modules, "policy": type(trusted.model.policy).__module__,
       "same": bool(np.array_equal(trusted.model.predict(x, deterministic=True)[0], safe.model.predict(x, deterministic=True)[0]))}
try:
    load("ppo_motion", old_folder, trust=True)
    out["old"] = "loaded"
except ModuleNotFoundError as exc:
    out["old"] = str(exc)
print(json.dumps(out))
'''


@pytest.mark.slow
def test_trusted_load_outside_the_repository_imports_no_baselines(tmp_path):
    pytest.importorskip("stable_baselines3")
    import shutil

    old = tmp_path / "old"
    old.mkdir()
    _as_old_file(INIT / "ppo_motion.zip", old / "ppo_motion.zip")
    shutil.copy(INIT / "ppo_motion.json", old / "ppo_motion.json")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # -I: no cwd, script folder or PYTHONPATH on sys.path; only the installed vservo_gym
    r = subprocess.run([sys.executable, "-I", "-c", _OUTSIDE, str(INIT), str(old)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["policy"] == "vservo_gym.rl.sb3" and out["same"] and not out["baselines_imported"], out
    assert out["old"] == "No module named 'baselines'", out  # the file 0.6.1 shipped fails there
