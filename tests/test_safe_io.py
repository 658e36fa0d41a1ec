"""Loading runs no foreign code; corrupted agent files give errors that name them (issue 10, defect 3)."""
import base64
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from baselines import train  # noqa: E402
from vservo_gym.rl import bc, safe_io, zoo  # noqa: E402
from vservo_gym.rl.obs import ObsSpec  # noqa: E402
from vservo_gym.rl.safe_io import UnsafeFileError, parse_literal  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CANDIDATES = REPO / "baselines" / "candidates"  # 0.6.0 ships no agent (none parks 90 % on v1): the repo's agent files
AGENT_FILES = sorted([*CANDIDATES.glob("*.zip"), *(REPO / "baselines" / "init").glob("*.zip"), *zoo.AGENTS_DIR.glob("*.zip")])


class _Payload:
    """Unpickling this writes a marker file: proof that code from the file ran."""

    marker = ""

    def __reduce__(self):
        return (Path(self.marker).write_text, ("ran",))


def _payload(marker: Path) -> bytes:
    _Payload.marker = str(marker)
    return pickle.dumps(_Payload())


def _rewrite_zip(src: Path, dst: Path, edit) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "data":
                d = json.loads(data)
                edit(d)
                data = json.dumps(d).encode()
            zout.writestr(name, data)


def _copy_agent(name: str, folder: Path) -> Path:
    for ext in (".zip", ".json"):
        shutil.copy(CANDIDATES / f"{name}{ext}", folder / f"{name}{ext}")
    return folder / f"{name}.zip"


@pytest.mark.parametrize("path", AGENT_FILES, ids=lambda p: p.name)
def test_safe_load_equals_sb3_load_for_every_agent_file(path):
    agent = zoo.load(path.stem, path)
    trusted = zoo.load(path.stem, path, trust=True)
    shape = agent.spec.space().shape
    x = np.random.default_rng(0).normal(size=(16, *shape)).astype(np.float32) if len(shape) == 1 else \
        np.random.default_rng(0).integers(0, 256, (16, *shape), dtype=np.uint8)  # a pixel agent: images
    np.testing.assert_array_equal(agent.model.predict(x, deterministic=True)[0], trusted.model.predict(x, deterministic=True)[0])


@pytest.mark.parametrize("key", ["policy_class", "observation_space", "_last_obs", "evil_extra"])
def test_pickled_entries_in_an_agent_zip_do_not_run(tmp_path, key):
    marker = tmp_path / "ran.txt"
    src = _copy_agent("ppo_park", tmp_path)
    bad = tmp_path / "bad" / "ppo_park.zip"
    bad.parent.mkdir()
    shutil.copy(src.with_suffix(".json"), bad.with_suffix(".json"))

    def edit(d):
        keep = {k: v for k, v in d.get(key, {}).items() if k != ":serialized:"} if isinstance(d.get(key), dict) else {}
        d[key] = {**keep, ":serialized:": base64.b64encode(_payload(marker)).decode()}

    _rewrite_zip(src, bad, edit)
    try:
        agent = zoo.load("ppo_park", bad)
    except UnsafeFileError as exc:  # an entry it cannot rebuild: refused, named
        assert key in str(exc) and "trust=True" in str(exc)
    else:
        assert agent.spec.dim == 42
    assert not marker.exists(), "code from the file ran"


def test_corrupted_and_inconsistent_agent_files_are_named(tmp_path):
    src = _copy_agent("ppo_park", tmp_path)
    cases = {
        "truncated": lambda z, j: z.write_bytes(z.read_bytes()[:1000]),
        "empty": lambda z, j: z.write_bytes(b""),
        "json": lambda z, j: j.write_text("{not json"),
        "no_spec": lambda z, j: j.write_text(json.dumps({k: v for k, v in json.loads(j.read_text()).items() if k != "obs_spec"})),
        "n_features": lambda z, j: j.write_text(json.dumps({**json.loads(j.read_text()),
                                                            "obs_spec": {**json.loads(j.read_text())["obs_spec"], "n_features": 6}})),
        "algo": lambda z, j: j.write_text(json.dumps({**json.loads(j.read_text()), "algo": "sac"})),
        "rms": lambda z, j: j.write_text(json.dumps({**json.loads(j.read_text()), "obs_rms": {"mean": [0.0], "var": [1.0]}})),
    }
    expect = {"truncated": "not an SB3 model zip", "empty": "not an SB3 model zip", "json": "not valid JSON", "no_spec": "missing ['obs_spec']",
              "n_features": "the network in", "algo": "does not load as a SAC model", "rms": "obs_rms must hold 42"}
    for case, damage in cases.items():
        d = tmp_path / case
        d.mkdir()
        z = d / "ppo_park.zip"
        shutil.copy(src, z)
        shutil.copy(src.with_suffix(".json"), z.with_suffix(".json"))
        damage(z, z.with_suffix(".json"))
        with pytest.raises(ValueError) as exc:
            zoo.load("ppo_park", z)
        assert expect[case] in str(exc.value) and str(d) in str(exc.value), (case, str(exc.value))


def test_shipped_agents_are_checked_against_their_checksums(tmp_path, monkeypatch):
    shipped = tmp_path / "agents"
    shutil.copytree(CANDIDATES, shipped)  # a shipped folder with its SHA256SUMS
    from vservo_gym.rl import shipped as rl_shipped

    monkeypatch.setattr(rl_shipped, "AGENTS_DIR", shipped)  # where load looks, and what counts as shipped
    assert zoo.load("ppo_park").spec.dim == 42
    data = bytearray((shipped / "ppo_park.zip").read_bytes())
    data[-100] ^= 1
    (shipped / "ppo_park.zip").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="does not match its checksum"):
        zoo.load("ppo_park")
    shutil.copy(shipped / "ppo_park.json", shipped / "extra.json")
    shutil.copy(CANDIDATES / "ppo_park.zip", shipped / "extra.zip")
    with pytest.raises(ValueError, match="not listed"):
        zoo.load("extra")


def test_bc_files_load_weights_only(tmp_path):
    marker = tmp_path / "ran.txt"
    spec = ObsSpec(4, log_diff=0.01, motion=True)
    good = bc.BCAgent(bc.make_net(spec.dim, (16,)), spec, np.zeros(spec.dim), np.ones(spec.dim),
                             {"hidden": [16]}).save(tmp_path / "good.pt")
    agent = bc.load_bc(good)
    bad = tmp_path / "bc.pt"
    d = torch.load(good, weights_only=True)
    _Payload.marker = str(marker)
    d["meta"] = _Payload()
    torch.save(d, bad)
    with pytest.raises(ValueError, match="trust=True"):
        bc.load_bc(bad)
    assert not marker.exists()
    (tmp_path / "cut.pt").write_bytes(good.read_bytes()[:500])
    with pytest.raises(ValueError, match="cut.pt"):
        bc.load_bc(tmp_path / "cut.pt")
    assert agent.spec.dim > 0


@pytest.mark.parametrize("text", [
    "dict(x=().__class__.__base__.__subclasses__())",
    "dict(x=__import__('os').system('true'))",
    "dict(f=open('/etc/passwd'))",
    "dict(a=nn.Module)",
    "dict(a=lambda: 1)",
    "dict(**{'a': 1})",
])
def test_yaml_literals_are_parsed_not_evaluated(text):
    with pytest.raises(ValueError, match="not allowed|not a valid"):
        parse_literal(text)


def test_yaml_literals_of_the_shipped_configs_parse():
    assert parse_literal("dict(n_sampled_goal=4, goal_selection_strategy='future', copy_info_dict=True)") == {
        "n_sampled_goal": 4, "goal_selection_strategy": "future", "copy_info_dict": True}
    assert parse_literal("dict(net_arch=[16, 16], activation_fn=nn.ReLU)")["activation_fn"] is torch.nn.ReLU
    for cfg in sorted((Path(train.__file__).parent / "configs").glob("*.yml")):
        env_id, block = train.load_config(cfg)
        train._hyperparams(block)  # every dict(...) string parses


def test_vecnormalize_state_roundtrip_and_shape_check():
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines.common import make_train_env

    block = {"n_envs": 2, "normalize": True, "env_kwargs": {"scene": "random"}}
    vn = make_train_env(block, 0)
    assert isinstance(vn, VecNormalize)
    vn.reset()
    for _ in range(5):
        vn.step(np.zeros((2, 2), np.float32))
    state = json.loads(json.dumps(safe_io.vecnormalize_state(vn)))
    back = safe_io.vecnormalize_from_state(vn.venv, state)
    np.testing.assert_array_equal(back.obs_rms.mean, vn.obs_rms.mean)
    np.testing.assert_array_equal(back.ret_rms.var, vn.ret_rms.var)
    state["obs_rms"]["mean"] = state["obs_rms"]["mean"][:-1]
    with pytest.raises(ValueError, match="obs_rms: shape"):
        safe_io.vecnormalize_from_state(vn.venv, state)


@pytest.mark.parametrize("field, value, message", [
    ("dt", "x", "dt must be a real number"),
    ("v_max", float("nan"), "v_max must be finite"),
    ("command", "no", "command must be a bool"),
    ("n_features", 4.0, "n_features must be an int"),
])
def test_sidecar_obs_spec_fields_are_checked(tmp_path, field, value, message):
    z = _copy_agent("ppo_park", tmp_path)
    meta = json.loads(z.with_suffix(".json").read_text())
    meta["obs_spec"][field] = value
    z.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=message):
        zoo.load("ppo_park", z)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["obs_rms"].update(epsilon=-1.0), "obs_rms.epsilon must be in"),
    (lambda m: m["obs_rms"].update(clip_obs=0), "obs_rms.clip_obs must be in"),
    (lambda m: m["obs_rms"].update(clip_obs="x"), "obs_rms.clip_obs must be a real number"),
    (lambda m: m.update(env_kwargs="scene=random"), "env_kwargs must be a dict"),
    (lambda m: m.update(policy_kwargs={"activation_fn": "nn.Evil"}), "not a known activation"),
])
def test_sidecar_values_are_checked_naming_the_file(tmp_path, edit, message):
    z = _copy_agent("ppo_park", tmp_path)
    meta = json.loads(z.with_suffix(".json").read_text())
    edit(meta)
    z.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=message) as exc:
        zoo.load("ppo_park", z)
    assert str(z.with_suffix(".json")) in str(exc.value)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_pickle_in_a_weights_entry_is_refused_naming_the_file(tmp_path):
    marker = tmp_path / "ran.txt"
    src = _copy_agent("ppo_park", tmp_path)
    bad = tmp_path / "bad" / "ppo_park.zip"
    bad.parent.mkdir()
    shutil.copy(src.with_suffix(".json"), bad.with_suffix(".json"))
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name, _payload(marker) if name == "policy.pth" else zin.read(name))
    with pytest.raises(ValueError, match=str(bad)):
        zoo.load("ppo_park", bad)
    assert not marker.exists()
