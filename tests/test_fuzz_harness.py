"""The fuzzing harness (package benchmarks/fuzz): end to end at a tiny scale, and each target's classification on a
known-bad input (a stand-in for the defective 0.5.0 code where the current code is fixed) and a known-good one."""
import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.fuzz import agent_target, estimator_target, kill_target, scene_targets, state_targets  # noqa: E402
from benchmarks.fuzz.harness import CATS  # noqa: E402


def _run(cmd: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def test_tiny_fuzz_run_reports_counts_per_target(tmp_path):
    out = tmp_path / "fuzz.json"
    cmd = [sys.executable, "-m", "benchmarks.fuzz", "--scale", "0.005", "--targets", "config,estimator", "--json", str(out)]
    proc = _run(cmd, ROOT, {**os.environ, "PYTHONPATH": str(ROOT)})
    assert "| target | inputs tried | clear errors | unclear errors | silent bad | crashes | ok | kills not landed |" in proc.stdout
    report = json.loads(out.read_text())
    assert report["seed"] == 0 and set(report["targets"]) == {"config", "estimator"}
    assert "clear error" in report["categories"] and "silent bad" in report["categories"] and "not landed" in report["categories"]
    for name, t in report["targets"].items():
        assert t["error"] is None, (name, t["error"])
        assert t["tried"] == sum(t[c] for c in CATS) > 0, name
        assert all(set(x) >= {"cat", "where", "value", "detail"} and x["cat"] in CATS for x in t["examples"])
    assert report["targets"]["estimator"]["tried"] == 100 + 10  # 20000 calls + 2000 outlier cases, x 0.005


def test_fuzz_runs_as_a_directory_script_from_elsewhere(tmp_path):
    """``python benchmarks/fuzz`` (no PYTHONPATH, another cwd): the spawned workers still import the package."""
    out = tmp_path / "fuzz.json"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    _run([sys.executable, str(ROOT / "benchmarks" / "fuzz"), "--scale", "0.001", "--targets", "estimator", "--json", str(out)], tmp_path, env)
    t = json.loads(out.read_text())["targets"]["estimator"]
    assert t["error"] is None and t["tried"] == 20 + 2


# --------------------------------------------------------------------------- kill: landing and the resume comparison
def test_a_kill_lands_only_on_a_live_process():
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    assert kill_target.kill_at(live, 0.2) and live.returncode == -9
    done = subprocess.Popen([sys.executable, "-c", "pass"])
    done.wait()
    assert not kill_target.kill_at(done, 0.0) and done.returncode == 0  # ended first: not landed, not "survived"


def _fake_run(d: Path, w: float, rows: list[dict], evals: list[float], best: float = 1.0) -> Path:
    import torch

    for zpath in (d / "final.zip", d / "best" / "best_model.zip"):
        zpath.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        torch.save({"w": torch.tensor([w, 2.0])}, buf)
        with zipfile.ZipFile(zpath, "w") as z:
            z.writestr("policy.pth", buf.getvalue())
    (d / "best" / "best_model.json").write_text(json.dumps({"best_mean_reward": best, "eval_timestep": 256}))
    np.savez(d / "evaluations.npz", timesteps=np.arange(1, len(evals) + 1) * 256, results=np.array(evals)[:, None])
    keys = list(rows[0])
    (d / "progress.csv").write_text(",".join(keys) + "\n" + "".join(",".join(str(r[k]) for k in keys) + "\n" for r in rows))
    return d


def test_compare_runs_ignores_wall_time_and_reports_every_difference(tmp_path):
    rows = [{"time/total_timesteps": 256, "time/fps": 100, "time/time_elapsed": 1, "train/loss": 0.5}]
    ref = _fake_run(tmp_path / "ref", 1.0, rows, [0.1, 0.2])
    same = _fake_run(tmp_path / "same", 1.0, [{**rows[0], "time/fps": 999, "time/time_elapsed": 7}], [0.1, 0.2])
    assert kill_target.compare_runs(ref, same) is None
    bad = _fake_run(tmp_path / "bad", 1.0 + 1e-7, rows + rows, [0.1], best=0.9)
    msg = kill_target.compare_runs(ref, bad)
    for part in ("final weights, optimizers or update count differ", "evaluations.npz differs", "best model", "progress.csv: 2 rows vs 1"):
        assert part in msg, (part, msg)


# --------------------------------------------------------------------------- agent
@pytest.fixture(scope="module")
def agent_ctx():
    ctx = agent_target.setup_agent()
    yield ctx
    import shutil

    shutil.rmtree(ctx["tmp"], ignore_errors=True)


def _gym_loader(name, path):
    """Stand-in for 0.5.0's loader: it hands SB3 the zip's plain ``env`` key, so gym.make imports the module it names."""
    import gymnasium as gym

    with zipfile.ZipFile(path) as z:
        gym.make(json.loads(z.read("data"))["env"])


def test_agent_plain_env_key_counts_as_code_ran(agent_ctx):
    case = ("plain", "data env 'MOD:X-v0'")
    rec = agent_target.run_agent(case, {**agent_ctx, "load": _gym_loader})
    assert rec["code_ran"] and rec["cat"] == "silent_bad", rec


def test_agent_valid_file_ok_and_shared_class_data_is_silent_bad(agent_ctx):
    from stable_baselines3 import PPO

    good = agent_target.run_agent(("sums", "*name lines"), agent_ctx)
    assert good["cat"] == "ok" and not good["code_ran"], good

    def leaky(name, path):  # a loader that sets .data on the algorithm's class (0.5.0's pytorch_variables names)
        agent = agent_ctx["load"]("ppo", path)
        PPO.data = 1
        return agent
    rec = agent_target.run_agent(("raw", "JSON missing"), {**agent_ctx, "load": lambda n, p: leaky(n, agent_ctx["src"] / "ppo_motion.zip")})
    assert rec["cat"] == "silent_bad" and "PPO" in rec["detail"] and "data" not in vars(PPO), rec


# --------------------------------------------------------------------------- estimator
def test_outlier_case_classification(monkeypatch):
    import vservo_gym.vision.estimation as est

    m, ms, truth, i, _ = estimator_target._outlier_case(3)
    assert np.abs(np.r_[m[i], ms[i]]).max() >= 10  # the wild row
    answer = {}

    def stand_in(m, ms):  # answer["theta"] with the wild row, answer["inliers"] without it
        wild = np.abs(np.r_[m, ms]).max() >= 10
        return SimpleNamespace(ok=True, status="ok", theta=answer["theta" if wild else "inliers"])
    monkeypatch.setattr(est, "estimate_motion", stand_in)
    answer.update(theta=truth + np.deg2rad(20), inliers=truth)
    assert estimator_target.run_outlier(3)["cat"] == "silent_bad"  # the outlier spoiled a good answer
    answer.update(theta=truth + np.deg2rad(0.5))
    assert estimator_target.run_outlier(3)["cat"] == "ok"
    answer.update(theta=truth + np.deg2rad(20), inliers=truth + np.deg2rad(20))
    rec = estimator_target.run_outlier(3)  # an ill-conditioned scene: the inliers alone are as far off
    assert rec["cat"] == "ok" and "ill-conditioned" in rec["detail"]


# --------------------------------------------------------------------------- frontend, spec
class _LateFail:
    """An env that make accepts and whose reset raises (0.5.0's front-end palettes, marginal specs)."""

    unwrapped = SimpleNamespace(render_mode=None)

    def reset(self, **kw):
        raise ValueError("extract colours 0 and 4 differ in hue by 0 deg")

    def close(self):
        pass


def test_frontend_and_spec_late_failures_are_silent_bad(monkeypatch):
    assert scene_targets.run_frontend(("frontend", 4, "default"), {})["cat"] == "ok"
    assert scene_targets.run_spec(("fixed", scene_targets._SPECS.index({})), {})["cat"] == "ok"
    import gymnasium as gym

    monkeypatch.setattr(gym, "make", lambda *a, **k: _LateFail())
    assert scene_targets.run_frontend(("frontend", 6, "default"), {})["cat"] == "silent_bad"
    rec = scene_targets.run_spec(("fixed", 0), {})
    assert rec["cat"] == "silent_bad" and "50 of 50 seeds" in rec["detail"]


# --------------------------------------------------------------------------- state loaders, literal, atomic
@pytest.fixture()
def sctx(tmp_path):
    return {"tmp": tmp_path}


def test_vecnorm_nan_count_accepted_is_silent_bad(monkeypatch, sctx):
    from stable_baselines3.common.vec_env import VecNormalize

    import vservo_gym.rl.safe_io as safe_io

    nan_case = ("obs_rms.count", state_targets._vn_fields()["obs_rms.count"][0].index(next(v for v in state_targets._BAD_NUM if v != v)))
    assert state_targets.run_vecnorm(("original", 0), sctx)["cat"] == "ok"

    def naive(venv, st, training=True):  # no value checks (0.5.0)
        vn = VecNormalize(venv, gamma=st["gamma"], epsilon=st["epsilon"], clip_obs=st["clip_obs"])
        vn.obs_rms.mean, vn.obs_rms.var, vn.obs_rms.count = (np.asarray(st["obs_rms"][k], float) for k in ("mean", "var", "count"))
        return vn
    monkeypatch.setattr(safe_io, "vecnormalize_from_state", naive)
    rec = state_targets.run_vecnorm(nan_case, sctx)
    assert rec["cat"] == "silent_bad" and "non-finite observation" in rec["detail"], rec


def test_replay_pos_out_of_range_accepted_is_silent_bad(monkeypatch, sctx):
    import vservo_gym.rl.safe_io as safe_io

    assert state_targets.run_replay(("original", 0), sctx)["cat"] == "ok"

    def naive(buffer, path):
        with np.load(path) as z:
            buffer.pos = z["pos"].item()
    monkeypatch.setattr(safe_io, "load_replay_buffer", naive)
    assert state_targets.run_replay(("pos", 65), sctx)["cat"] == "silent_bad"


def test_bc_std_inf(monkeypatch, sctx):
    import vservo_gym.rl.bc as bc

    assert state_targets.run_bc(("original", ""), sctx)["cat"] == "ok"
    monkeypatch.setattr(bc, "load_bc", _bc_unchecked)
    assert state_targets.run_bc(("std", "inf"), sctx)["cat"] == "silent_bad"


def _bc_unchecked(path):
    import torch

    from vservo_gym.rl.bc import BCAgent, make_net
    from vservo_gym.rl.obs import ObsSpec

    d = torch.load(path, weights_only=True)
    spec = ObsSpec(**d["spec"])
    net = make_net(spec.dim, d["hidden"])
    net.load_state_dict(d["state_dict"])
    return BCAgent(net, spec, d["mean"].numpy(), d["std"].numpy())


def test_literal_and_atomic(monkeypatch, sctx):
    assert state_targets.run_literal("dict(net_arch=[64, 64])", sctx)["cat"] == "ok"
    assert state_targets.run_atomic(("mode", 0o600), sctx)["cat"] == "ok"
    assert state_targets.run_atomic(("name", 255), sctx)["cat"] == "ok"
    import vservo_gym.tools.atomic as atomic

    def naive(path, text):  # a new file renamed over the old one: the mode is lost; the umask read by setting it; '/' dropped
        os.umask(os.umask(0))
        path = str(path).rstrip("/")
        Path(path + ".t").write_text(text)
        os.replace(path + ".t", path)
    monkeypatch.setattr(atomic, "write_text", naive)
    assert state_targets.run_atomic(("mode", 0o600), sctx)["cat"] == "silent_bad"
    assert state_targets.run_atomic(("umask", 0), sctx)["cat"] == "silent_bad"
    assert state_targets.run_atomic(("slash", "missing/"), sctx)["cat"] == "silent_bad"
