"""Agent files: no plain key that SB3 acts on, bounded memory, every JSON failure named,
sha256sum's formats, only the algorithm's torch variables, strict literals (issue 19,
defects 1, 11 and the file parts of 15)."""
import json
import os
import shutil
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from vservo_gym.rl import zoo  # noqa: E402
from vservo_gym.rl.safe_io import UnsafeFileError, parse_literal, read_checksums, verify_checksum  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
INIT = REPO / "baselines" / "init"
PLANTED = "from pathlib import Path\nPath(__file__).with_name('ran.txt').write_text('ran')\n"


def _agent(folder: Path, edit=None, entries=None) -> Path:
    """``folder/agent.zip`` + ``.json``: ppo_motion with its ``data`` edited and entries replaced."""
    shutil.copy(INIT / "ppo_motion.json", folder / "agent.json")
    dst = folder / "agent.zip"
    with zipfile.ZipFile(INIT / "ppo_motion.zip") as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            raw = zin.read(name)
            if name == "data" and edit is not None:
                d = json.loads(raw)
                edit(d)
                raw = json.dumps(d).encode()
            if name in (entries or {}):
                entries[name](zout, name)
                continue
            zout.writestr(name, raw)
    return dst


def _planted(tmp_path, monkeypatch) -> Path:
    (tmp_path / "plantedmod.py").write_text(PLANTED)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("plantedmod", None)
    return tmp_path / "ran.txt"


def test_a_stored_env_id_does_not_import_its_module(tmp_path, monkeypatch):
    marker = _planted(tmp_path, monkeypatch)
    path = _agent(tmp_path, lambda d: d.update(env="plantedmod:X-v0"))
    with pytest.raises(UnsafeFileError, match=r"\['env'\]") as exc:
        zoo.load("agent", path)
    assert not marker.exists() and "plantedmod" not in sys.modules, "loading the agent imported the module it names"
    assert "\n" not in str(exc.value) and str(path) in str(exc.value)


@pytest.mark.parametrize("key, value", [
    ("env_id", "plantedmod:X-v0"),           # a key SB3 does not save: it would still become a model attribute
    ("_setup_model", "plantedmod"),          # one that shadows a method SB3 calls
    ("policy_class", "plantedmod.Policy"),   # a pickled entry made plain
    ("observation_space", "plantedmod"),
    ("seed", "plantedmod:X-v0"),             # a string where SB3 saves a number
    ("learning_rate", float("nan")),         # json writes NaN; SB3 would train on it
    ("n_envs", [1, "plantedmod"]),
])
def test_other_plain_keys_are_refused_naming_the_key(tmp_path, monkeypatch, key, value):
    marker = _planted(tmp_path, monkeypatch)
    path = _agent(tmp_path, lambda d: d.update({key: value}))
    with pytest.raises(UnsafeFileError, match=key):
        zoo.load("agent", path)
    assert not marker.exists() and "plantedmod" not in sys.modules


def test_strings_where_sb3_takes_them_load_without_importing(tmp_path, monkeypatch):
    marker = _planted(tmp_path, monkeypatch)
    path = _agent(tmp_path, lambda d: d.update(tensorboard_log="plantedmod:X-v0"))
    agent = zoo.load("agent", path)
    assert agent.model.env is None and not marker.exists() and "plantedmod" not in sys.modules


@pytest.mark.slow  # a subprocess that imports torch and SB3 (~7 s)
def test_evaluate_cli_does_not_run_a_module_named_by_the_agent(tmp_path):
    _agent(tmp_path, lambda d: d.update(env="this:X-v0"))  # importing the stdlib `this` prints the Zen of Python
    env = {**os.environ, "PYTHONPATH": str(REPO)}  # the package under test, not whichever one is installed
    r = subprocess.run([sys.executable, "-m", "vservo_gym.cli", "evaluate", "--policy", "agent.zip", "--episodes", "1",
                        "--no-progress"], cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert "Beautiful is better than ugly" not in r.stdout + r.stderr, "the agent file ran `import this`"
    assert r.returncode != 0 and "'env'" in r.stderr, r.stderr[-2000:]


# --------------------------------------------------------------------------- zip bombs
def _zeros(mb: int, level: int = 1):
    def write(z: zipfile.ZipFile, name: str) -> None:
        info = zipfile.ZipInfo(name)
        info.compress_type = zipfile.ZIP_DEFLATED
        info._compresslevel = level
        with z.open(info, "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(mb):
                f.write(chunk)
    return write


def _load_bounded(path: Path, *, trust: bool = False) -> str:
    tracemalloc.start()
    try:
        with pytest.raises(ValueError) as exc:
            zoo.load("agent", path, trust=trust)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 30e6, f"{peak / 1e6:.0f} MB allocated before the file was refused"
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


@pytest.mark.parametrize("entry, mb", [("data", 40), ("policy.pth", 300)])
def test_an_entry_over_its_cap_is_refused_before_it_is_unpacked(tmp_path, entry, mb):
    path = _agent(tmp_path, entries={entry: _zeros(mb)})
    assert path.stat().st_size < 2e6  # the bomb is small on disk
    msg = _load_bounded(path)
    assert repr(entry) in msg and "MB" in msg


def test_the_size_check_applies_with_trust_too(tmp_path):
    path = _agent(tmp_path, entries={"policy.pth": _zeros(300)})
    assert "'policy.pth'" in _load_bounded(path, trust=True)


def test_a_highly_compressed_entry_under_the_cap_is_refused(tmp_path):
    path = _agent(tmp_path, entries={"policy.optimizer.pth": _zeros(100, level=9)})
    assert "compressed" in _load_bounded(path)


def _torch_bomb(mb: int):
    """A torch file (itself a zip) whose tensor record is ``mb`` MB of deflated zeros."""
    def write(z: zipfile.ZipFile, name: str) -> None:
        import io

        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as inner:
            _zeros(mb)(inner, "archive/data/0")
        z.writestr(name, buf.getvalue())
    return write


def test_a_bomb_inside_a_torch_entry_is_refused(tmp_path):
    path = _agent(tmp_path, entries={"policy.pth": _torch_bomb(300)})
    msg = _load_bounded(path)
    assert "policy.pth" in msg and "archive/data/0" in msg


def test_a_bc_file_bomb_is_refused_before_torch_reads_it(tmp_path):
    from vservo_gym.rl.bc import load_bc

    path = tmp_path / "bc.pt"
    with zipfile.ZipFile(path, "w") as z:
        _zeros(300)(z, "archive/data/0")
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="archive/data/0") as exc:
            load_bc(path)
    finally:
        tracemalloc.stop()
    assert str(path) in str(exc.value)


# --------------------------------------------------------------------------- JSON failures
_DEEP = '{"algo": ' + "[" * 100_000 + "]" * 100_000 + "}"
_HUGE_INT = '{"algo": 1' + "0" * 5000 + "}"


@pytest.mark.parametrize("text", [_DEEP, _HUGE_INT], ids=["deep", "5000_digits"])
def test_bad_json_in_a_sidecar_is_one_line_naming_the_file(tmp_path, text):
    path = _agent(tmp_path)
    path.with_suffix(".json").write_text(text)
    with pytest.raises(ValueError, match="not valid JSON") as exc:
        zoo.load("agent", path)
    assert str(path.with_suffix(".json")) in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("text", [_DEEP, _HUGE_INT], ids=["deep", "5000_digits"])
def test_bad_json_in_a_pixel_agents_sidecar_is_one_line_naming_the_file(tmp_path, text):
    from vservo_gym.rl.pixels import load_pixel_agent

    path = _agent(tmp_path)
    path.with_suffix(".json").write_text(text)
    with pytest.raises(ValueError, match="not valid JSON") as exc:
        load_pixel_agent(path)
    assert str(path.with_suffix(".json")) in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("text", [_DEEP, _HUGE_INT], ids=["deep", "5000_digits"])
def test_bad_json_in_the_data_entry_is_one_line_naming_the_file(tmp_path, text):
    path = _agent(tmp_path, entries={"data": lambda z, name: z.writestr(name, text)})
    with pytest.raises(ValueError, match="'data' entry: not valid JSON") as exc:
        zoo.load("agent", path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


# --------------------------------------------------------------------------- SHA256SUMS
def test_checksums_in_the_formats_sha256sum_writes_are_read(tmp_path):
    path = _agent(tmp_path)
    digest = __import__("hashlib").sha256(path.read_bytes()).hexdigest()
    for line in (f"{digest.upper()}  agent.zip", f"{digest} *agent.zip", f"{digest.upper()} *agent.zip",
                 f"SHA256 (agent.zip) = {digest}"):
        (tmp_path / "SHA256SUMS").write_text(line + "\n")
        assert read_checksums(tmp_path) == {"agent.zip": digest}, line
        assert verify_checksum(path, required=True)
    if shutil.which("sha256sum"):  # the real tool's binary mode, as written
        out = subprocess.run(["sha256sum", "-b", "agent.zip"], cwd=tmp_path, capture_output=True, text=True, check=True).stdout
        (tmp_path / "SHA256SUMS").write_text(out)
        assert verify_checksum(path, required=True)


@pytest.mark.parametrize("line", ["abc  agent.zip", "0" * 64 + " agent.zip", "0" * 64, "# comment", "0" * 63 + "g  agent.zip"])
def test_malformed_checksum_lines_are_refused_naming_the_line(tmp_path, line):
    (tmp_path / "SHA256SUMS").write_text("0" * 64 + "  other.zip\n" + line + "\n")
    with pytest.raises(ValueError, match=r"SHA256SUMS, line 2: ") as exc:
        read_checksums(tmp_path)
    assert "\n" not in str(exc.value)


# --------------------------------------------------------------------------- torch variables
def _variables(names: dict):
    def write(z: zipfile.ZipFile, name: str) -> None:
        import io

        buf = io.BytesIO()
        torch.save(names, buf)
        z.writestr(name, buf.getvalue())
    return write


def test_pytorch_variables_the_algorithm_does_not_define_are_refused(tmp_path):
    import gymnasium as gym

    path = _agent(tmp_path, entries={"pytorch_variables.pth": _variables({"observation_space.__class__": torch.zeros(1)})})
    try:
        try:
            zoo.load("agent", path)
            err = ""
        except UnsafeFileError as exc:
            err = str(exc)
        assert not hasattr(gym.spaces.Box, "data"), "the file set .data on gymnasium's Box class"
        assert "pytorch_variables ['observation_space.__class__'] are not variables of a PPO model" in err, err
    finally:
        if "data" in vars(gym.spaces.Box):
            delattr(gym.spaces.Box, "data")


def test_sac_keeps_its_entropy_coefficient_and_refuses_other_variables(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import SAC

    from vservo_gym.rl.safe_io import load_model

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), buffer_size=10, learning_starts=0, seed=0, device="cpu")
    with torch.no_grad():
        model.log_ent_coef.fill_(-0.25)
    model.save(tmp_path / "sac.zip")
    back = load_model(SAC, tmp_path / "sac.zip", env=gym.make("Pendulum-v1"))
    assert back.log_ent_coef.item() == -0.25
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(tmp_path / "sac.zip") as zin, zipfile.ZipFile(bad, "w") as zout:
        for name in zin.namelist():
            if name == "pytorch_variables.pth":
                _variables({"log_ent_coef": torch.zeros(1), "policy.actor.mu.weight": torch.zeros(1)})(zout, name)
            else:
                zout.writestr(name, zin.read(name))
    with pytest.raises(UnsafeFileError, match=r"\['policy.actor.mu.weight'\] are not variables of a SAC model"):
        load_model(SAC, bad, env=gym.make("Pendulum-v1"))


# --------------------------------------------------------------------------- dict(...) literals
@pytest.mark.parametrize("text, message", [
    ("dict(lr=1e999)", "not a finite number"),
    ("dict(lr=-1e999)", "not a finite number"),
    ("dict(net_arch=[64, 1e999])", "not a finite number"),
    ("dict(a=1, a=2)", "key 'a' is given twice"),
    ("dict(net_arch={'pi': [64], 'pi': [32]})", "key 'pi' is given twice"),
    ("dict(a=" + "[" * 1000 + "]" * 1000 + ")", "nested too deeply|not a valid"),
    ("dict(a=1" + "0" * 5000 + ")", "not a valid"),
])
def test_literals_refuse_non_finite_numbers_and_duplicate_keys(text, message):
    with pytest.raises(ValueError, match=message) as exc:
        parse_literal(text)
    assert "\n" not in str(exc.value)


def test_finite_literals_still_parse():
    assert parse_literal("dict(lr=1e-3, clip=-0.2, arch={'pi': [64], 'vf': [64]})") == {
        "lr": 1e-3, "clip": -0.2, "arch": {"pi": [64], "vf": [64]}}
    assert np.isfinite(parse_literal("dict(x=1e308)")["x"])


@pytest.mark.parametrize("entry", ["data", "policy.pth"])
def test_a_damaged_compressed_entry_is_one_line_naming_it(tmp_path, entry):
    src = _agent(tmp_path)
    path = tmp_path / "bad" / "agent.zip"
    path.parent.mkdir()
    shutil.copy(src.with_suffix(".json"), path.with_suffix(".json"))
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in zin.namelist():
            zout.writestr(name, zin.read(name))
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(entry)
    raw = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + 10
    raw[start:start + 64] = bytes(range(64))  # a broken deflate stream
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=f"entry '{entry}' cannot be unpacked") as exc:
        zoo.load("agent", path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)
