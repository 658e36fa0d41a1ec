"""Training that survives kills and resumes honestly (issue 10, defects 1 and 2), exactly (issue 19, defects 2-5)."""
import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import checkpoints, train  # noqa: E402
from baselines.checkpoints import EvalHistory, latest_complete  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = """vservo/Parking-v1:
  n_timesteps: 2048
  policy: MirrorPolicy
  n_envs: 8
  n_steps: 32
  batch_size: 128
  n_epochs: 1
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.99)"
  learning_rate: lin_3e-4
  env_kwargs:
    scene: random
    max_episode_steps: 40
  eval_n_envs: 2
"""
SAC_CONFIG = """vservo/Parking-v1:
  n_timesteps: 600
  policy: MlpPolicy
  n_envs: 2
  learning_starts: 100
  buffer_size: 5000
  batch_size: 32
  normalize: true
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.ReLU)"
  env_kwargs:
    scene: random
    max_episode_steps: 40
  eval_n_envs: 2
"""


def _args(cfg: Path, out: Path, steps: int, algo: str = "ppo", resume: bool = False, freq: int = 256, save: int = 512):
    a = ["--algo", algo, "--config", str(cfg), "--out", str(out), "--timesteps", str(steps), "--eval-freq", str(freq),
         "--save-freq", str(save), "--eval-episodes", "2"]
    return train.parse_args(a + (["--resume"] if resume else []))


@pytest.fixture
def cfg(tmp_path):
    p = tmp_path / "ppo.yml"
    p.write_text(CONFIG)
    return p


def _evaluations(out: Path) -> dict:
    with np.load(out / "evaluations.npz") as z:
        return {k: z[k] for k in z.files}


def _progress_steps(out: Path) -> list[float]:
    with open(out / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [float(r["time/total_timesteps"]) for r in rows]


def check_run(out: Path, total: int, freq: int) -> None:
    """The artefacts of a finished run, however often it was killed and resumed."""
    ev = _evaluations(out)
    assert ev["timesteps"].tolist() == list(range(freq, total + 1, freq)), "one evaluation per grid step, none lost or repeated"
    assert ev["results"].shape == (len(ev["timesteps"]), 2)
    steps = _progress_steps(out)
    assert steps == sorted(set(steps)) and total - freq < steps[-1] <= total, "progress.csv: each logged step once, in order, to the end"
    best = json.loads((out / "best" / "best_model.json").read_text())
    means = ev["results"].mean(axis=1)
    assert best["best_mean_reward"] == pytest.approx(means.max())
    assert best["eval_timestep"] == int(ev["timesteps"][int(np.argmax(means))])
    assert json.loads((out / "final.json").read_text())["num_timesteps"] >= total
    assert not list(out.rglob("*.pkl")), "no pickles written"
    assert not list(out.rglob(".*.tmp")), "no temporaries left"


def test_resume_continues_as_if_never_stopped(tmp_path, cfg):
    out = tmp_path / "run"
    train.train(_args(cfg, out, 1024))
    m = train.train(_args(cfg, out, 2048, resume=True))
    assert m.num_timesteps == 2048
    check_run(out, 2048, 256)
    # a run that is already finished: nothing changes
    before = {p.name: p.read_bytes() for p in (out / "evaluations.npz", out / "progress.csv")}
    train.train(_args(cfg, out, 2048, resume=True))
    assert {p.name: p.read_bytes() for p in (out / "evaluations.npz", out / "progress.csv")} == before


def test_a_worse_evaluation_after_resume_does_not_replace_the_best(tmp_path, cfg, monkeypatch):
    """The reported case: best -4.71 before the kill, -6.75 at the first evaluation after the
    resume.  Scripted returns per step; the evaluation at 768 (after the last complete
    checkpoint) is dropped with the steps that are trained again."""
    script = {256: -5.0, 512: -4.71, 768: -1.0, 1024: -6.0}
    after = {768: -6.75, 1024: -6.0}

    def fake_evaluator(eval_env, n):
        def evaluate(model):
            r = (after if resumed else script)[model.num_timesteps]
            return [r, r], [40, 40], [False, False]
        return evaluate

    monkeypatch.setattr(train, "_evaluator", fake_evaluator)
    out, resumed = tmp_path / "run", False
    train.train(_args(cfg, out, 1024))
    assert json.loads((out / "best" / "best_model.json").read_text())["eval_timestep"] == 768
    (out / "checkpoints" / "checkpoint_1024.json").unlink()  # killed while saving at 1024
    resumed = True
    train.train(_args(cfg, out, 1024, resume=True))
    best = json.loads((out / "best" / "best_model.json").read_text())
    assert (best["best_mean_reward"], best["eval_timestep"]) == (-4.71, 512)
    assert (out / "best" / "best_model.zip").read_bytes() == (out / "checkpoints" / "best_model_at_512.zip").read_bytes()
    ev = _evaluations(out)
    assert ev["timesteps"].tolist() == [256, 512, 768, 1024] and ev["results"][:, 0].tolist() == [-5.0, -4.71, -6.75, -6.0]
    check_run(out, 1024, 256)


def test_interrupted_checkpoint_is_skipped_and_the_run_rewound(tmp_path, cfg, capsys):
    """A kill during a save leaves no manifest (it is written last); a damaged file fails
    its checksum.  Resume takes the newest complete checkpoint and rewinds the artefacts."""
    out = tmp_path / "run"
    train.train(_args(cfg, out, 1536))
    ck = out / "checkpoints"
    (ck / "checkpoint_1536.json").unlink()  # killed while saving step 1536
    (ck / "model_1536_steps.zip").write_bytes(b"")  # what SB3's in-place save left in that case
    (ck / ".model_1536_steps.zip.x1.tmp").write_bytes(b"half")
    (ck / "model_vecnormalize_1024_steps.json").write_text('{"norm_obs": tr')  # truncated
    manifest = latest_complete(out, log=print)
    assert manifest["num_timesteps"] == 512
    err = capsys.readouterr().out
    assert "step 1536: it has no manifest" in err and "step 1024: model_vecnormalize_1024_steps.json does not match its checksum" in err
    model = train.train(_args(cfg, out, 2048, resume=True))
    assert model.num_timesteps == 2048
    assert "resumed from the checkpoint at step 512" in capsys.readouterr().out
    check_run(out, 2048, 256)


def test_fresh_start_refuses_a_folder_with_an_earlier_run(tmp_path, cfg):
    out = tmp_path / "run"
    train.train(_args(cfg, out, 512))
    with pytest.raises(SystemExit, match="--resume"):
        train.train(_args(cfg, out, 512))


def test_off_policy_resume_restores_the_replay_buffer_without_pickles(tmp_path):
    cfg = tmp_path / "sac.yml"
    cfg.write_text(SAC_CONFIG)
    out = tmp_path / "run"
    m1 = train.train(_args(cfg, out, 400, algo="sac", freq=100, save=200))
    rb = sorted((out / "checkpoints").glob("model_replay_buffer_*_steps.npz"))
    assert [p.name for p in rb] == ["model_replay_buffer_200_steps.npz", "model_replay_buffer_400_steps.npz"]
    (out / "checkpoints" / "checkpoint_400.json").unlink()  # resume from 200
    m2 = train.train(_args(cfg, out, 600, algo="sac", resume=True, freq=100, save=200))
    assert m2.num_timesteps == 600 and m2.replay_buffer.size() == 300  # 600 steps / 2 envs, the 200 before the checkpoint kept
    np.testing.assert_array_equal(m2.replay_buffer.observations[:100], m1.replay_buffer.observations[:100])
    check_run(out, 600, 100)


@pytest.mark.slow
def test_random_sigkills_then_resume(tmp_path, cfg):
    """Kill ``python -m baselines.train`` with SIGKILL at random moments (saves included)
    until a run finishes; the artefacts are those of an uninterrupted run's structure.  The
    budget keeps the first run longer than the first kill times (4-9 s) on a quiet machine
    with a warm numba cache, so that at least one kill lands while the process is alive."""
    out, total = tmp_path / "run", 16384
    cmd = [sys.executable, "-m", "baselines.train", "--algo", "ppo", "--config", str(cfg), "--out", str(out), "--timesteps", str(total),
           "--eval-freq", "256", "--save-freq", "512", "--eval-episodes", "2"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    rng = np.random.default_rng(7)
    kills = 0
    for attempt in range(12):
        proc = subprocess.Popen(cmd + (["--resume"] if attempt else []), cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            proc.wait(timeout=float(rng.uniform(4.0, 9.0)) if attempt < 6 else 120)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
            time.sleep(0.1)
            continue
        text = proc.stdout.read().decode()
        assert proc.returncode == 0, text
        break
    else:
        pytest.fail("the run never finished")
    assert kills >= 1
    check_run(out, total, 256)


@pytest.mark.parametrize("argv, message", [
    (["--timesteps", "-1"], "--timesteps: expected an integer >= 1, got '-1'"),
    (["--eval-freq", "0"], "--eval-freq: expected an integer >= 1, got '0'"),
    (["--seed", "1.5"], "expected an integer"),
    (["--config", "/no/such.yml"], "no such file"),
    (["--env", "vservo/Nope-v0"], "'vservo/Nope-v0' not in"),
    (["--ship", "../evil"], "--ship '../evil'"),
])
def test_train_cli_rejects_bad_arguments_with_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        train.parse_args(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_train_config_that_is_not_rl_zoo_yaml_is_named(tmp_path, capsys):
    bad = tmp_path / "bad.yml"
    for text in ("a: [1\n", "- just a list\n", "vservo/Parking-v1: 3\n"):
        bad.write_text(text)
        with pytest.raises(SystemExit):
            train.parse_args(["--config", str(bad)])
        assert str(bad) in capsys.readouterr().err


def test_her_resume_restores_its_episode_bookkeeping(tmp_path):
    cfg = tmp_path / "her.yml"
    cfg.write_text("""vservo/ParkingGoal-v1:
  policy: MultiInputPolicy
  n_envs: 2
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(n_sampled_goal=2, goal_selection_strategy='future', copy_info_dict=True)"
  buffer_size: 2000
  batch_size: 32
  learning_starts: 60
  policy_kwargs: "dict(net_arch=[16, 16])"
  env_kwargs:
    scene: random
    max_episode_steps: 30
  eval_n_envs: 2
""")
    out = tmp_path / "run"
    m1 = train.train(_args(cfg, out, 200, algo="sac", freq=100, save=100))
    (out / "checkpoints" / "checkpoint_200.json").unlink()
    m2 = train.train(_args(cfg, out, 300, algo="sac", resume=True, freq=100, save=100))
    rb1, rb2 = m1.replay_buffer, m2.replay_buffer
    np.testing.assert_array_equal(rb2.observations["observation"][:40], rb1.observations["observation"][:40])
    i1, i2 = rb1.infos[5][1], rb2.infos[5][1]
    assert set(i2) == set(i1) and "penalty" in i2 and i2["penalty"] == pytest.approx(float(i1["penalty"]))
    np.testing.assert_array_equal(rb2.ep_start[:40], rb1.ep_start[:40])
    assert _evaluations(out)["timesteps"].tolist() == [100, 200, 300]


# --------------------------------------------------------------------------- exact resume (issue 19)
SMALL_SAC = SAC_CONFIG.replace("learning_starts: 100", "learning_starts: 60").replace("n_timesteps: 600", "n_timesteps: 300")
#: the training env changes during the run: per-episode configs (DummyVecEnv), tolerance stages, shaped rewards
DR_CURRICULUM = CONFIG + """  domain_randomization:
    noise_px: [0.0, 2.0]
    dropout: [0.0, 0.3]
  curriculum:
    - [0.0, {position_tol: 0.30, heading_tol: 0.26}]
    - [0.5, {position_tol: 0.12, heading_tol: 0.087}]
"""
SHAPED = CONFIG + "  reward_shaping: {k: 0.5, r0: 0.1}\n"
STATE = CONFIG + "  motion_obs: true\n  state_obs: true\n  action_deadband: 0.1\n"  # the planner's filter in the inputs
#: (algo, config, total steps, eval every, save every): save < eval and save > eval for each algorithm
CASES = {"ppo-save<eval": ("ppo", CONFIG, 1280, 512, 256), "ppo-save>eval": ("ppo", CONFIG, 1280, 256, 512),
         "sac-save<eval": ("sac", SMALL_SAC, 300, 100, 50), "sac-save>eval": ("sac", SMALL_SAC, 300, 50, 100),
         "ppo-dr-curriculum": ("ppo", DR_CURRICULUM, 1280, 256, 512), "ppo-shaped": ("ppo", SHAPED, 1280, 256, 512),
         "ppo-state-inputs": ("ppo", STATE, 1280, 256, 512)}
WALL = ("time/fps", "time/time_elapsed")  # wall-clock columns: the only ones a resumed run may differ in


class _Kill(Exception):
    """A simulated SIGKILL: nothing after it runs in this 'process'."""


def _run(tmp: Path, out: Path, case: str, resume: bool = False, kill_step: int | None = None, kill_after_save: int | None = None):
    """Train ``case`` into ``out``; stop dead at the first env step >= ``kill_step`` (mid-rollout)
    or right after the checkpoint at ``kill_after_save`` is complete.  The model, or None if killed."""
    algo, config, total, ev, sv = CASES[case]
    cfg = tmp / f"{algo}.yml"
    cfg.write_text(config)
    on_step, save = checkpoints.RunRecorder.on_step, checkpoints.RunRecorder.save_checkpoint

    def killing_step(self, model, logger=None):
        on_step(self, model, logger)
        if kill_step is not None and model.num_timesteps >= kill_step:
            raise _Kill

    def killing_save(self, model):
        path = save(self, model)
        if model.num_timesteps == kill_after_save:
            raise _Kill
        return path

    checkpoints.RunRecorder.on_step, checkpoints.RunRecorder.save_checkpoint = killing_step, killing_save
    try:
        return train.train(_args(cfg, out, total, algo=algo, resume=resume, freq=ev, save=sv))
    except _Kill:
        return None
    finally:
        checkpoints.RunRecorder.on_step, checkpoints.RunRecorder.save_checkpoint = on_step, save


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run of each case (made once per module)."""
    made: dict[str, tuple[Path, object]] = {}

    def get(case: str):
        if case not in made:
            tmp = tmp_path_factory.mktemp(case.replace("<", "lt").replace(">", "gt"))
            made[case] = tmp / "run", _run(tmp, tmp / "run", case)
        return made[case]

    return get


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "progress.csv", newline="") as f:  # compared as dicts: SB3 orders new columns by a set
        return [{k: v for k, v in r.items() if k not in WALL} for r in csv.DictReader(f)]


def _same_tensors(a, b, what: str) -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), what
        for k in a:
            _same_tensors(a[k], b[k], f"{what}[{k}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), what
        for i, (x, y) in enumerate(zip(a, b)):
            _same_tensors(x, y, f"{what}[{i}]")
    elif hasattr(a, "dtype") and hasattr(a, "shape"):
        assert a.dtype == b.dtype and a.shape == b.shape and bool((a == b).all()), f"{what} differs"
    else:
        assert a == b, f"{what}: {a!r} != {b!r}"


def _best_weights(out: Path) -> dict:
    import zipfile

    import torch

    with zipfile.ZipFile(out / "best" / "best_model.zip") as z:
        return torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)


def assert_same_run(ref: tuple[Path, object], out: Path, model) -> None:
    """Bit-identical: every tensor of the policy and of the optimizers (``get_parameters``), the
    torch variables (SAC's log_ent_coef), ``_n_updates``, evaluations.npz, progress.csv rows
    (without the wall-clock columns), the best model's weights and record."""
    ref_out, ref_model = ref
    assert model is not None and model.num_timesteps == ref_model.num_timesteps
    assert model._n_updates == ref_model._n_updates
    _same_tensors(ref_model.get_parameters(), model.get_parameters(), "parameters")
    for name in ref_model._get_torch_save_params()[1]:
        _same_tensors(getattr(ref_model, name), getattr(model, name), name)
    ev_a, ev_b = _evaluations(ref_out), _evaluations(out)
    assert set(ev_a) == set(ev_b) and all(np.array_equal(ev_a[k], ev_b[k]) for k in ev_a), "evaluations.npz"
    assert _rows(out) == _rows(ref_out), "progress.csv"
    rec = [{k: json.loads((o / "best" / "best_model.json").read_text())[k] for k in ("best_mean_reward", "eval_timestep")}
           for o in (ref_out, out)]
    assert rec[0] == rec[1]
    _same_tensors(_best_weights(ref_out), _best_weights(out), "best model")


@pytest.mark.parametrize("case", [c if c in ("ppo-save<eval", "ppo-save>eval") else pytest.param(c, marks=pytest.mark.slow) for c in CASES])
def test_killed_and_resumed_run_is_bit_identical(tmp_path, reference, case):
    """Defect 3: killed twice mid-rollout (once before any evaluation when save < eval),
    resumed each time with the same seed; the end is the uninterrupted run's, bit for bit."""
    algo, _, total, ev, sv = CASES[case]
    out = tmp_path / "run"
    first, second = (sv + (8 if algo == "ppo" else 2)), (total * 2 // 3 + 3)  # past a checkpoint, inside a rollout
    assert _run(tmp_path, out, case, kill_step=first) is None
    assert _run(tmp_path, out, case, resume=True, kill_step=second) is None
    assert_same_run(reference(case), out, _run(tmp_path, out, case, resume=True))


def test_resume_before_the_first_evaluation(tmp_path, reference):
    """Defect 2: the newest checkpoint (256) comes before the first evaluation (512)."""
    assert EvalHistory().npz_bytes()  # no evaluation yet: (0, 0) arrays, no reshape error
    with np.load(io.BytesIO(EvalHistory().npz_bytes())) as z:
        assert z["results"].shape == (0, 0) and z["timesteps"].shape == (0,)
    out = tmp_path / "run"
    assert _run(tmp_path, out, "ppo-save<eval", kill_step=300) is None
    assert latest_complete(out)["history"]["timesteps"] == []
    assert_same_run(reference("ppo-save<eval"), out, _run(tmp_path, out, "ppo-save<eval", resume=True))


def test_kill_right_after_a_checkpoint_loses_no_progress_row(tmp_path, reference):
    """Defect 4: a kill just after the manifest of step 512 is written; the resumed
    progress.csv has every row of the uninterrupted run, none lost or repeated."""
    out = tmp_path / "run"
    assert _run(tmp_path, out, "ppo-save>eval", kill_after_save=512) is None
    assert (out / "checkpoints" / "checkpoint_512.json").is_file()
    model = _run(tmp_path, out, "ppo-save>eval", resume=True)
    assert [r["time/total_timesteps"] for r in _rows(out)] == [str(s) for s in range(256, 1281, 256)]
    assert _rows(out) == _rows(reference("ppo-save>eval")[0])
    assert_same_run(reference("ppo-save>eval"), out, model)


def test_a_better_model_found_after_the_checkpoint_is_found_again(tmp_path, reference):
    """Defect 5: the kill lands after an evaluation that set a new best after the newest
    checkpoint; the resume rewinds the best to the checkpoint's, and the exact re-run finds
    the same better model again: best/best_model.zip and evaluations.npz end as uninterrupted."""
    ref_out, _ = ref = reference("ppo-save>eval")
    ev = _evaluations(ref_out)
    means = ev["results"].mean(axis=1)
    new_best = [int(t) for i, t in enumerate(ev["timesteps"]) if means[i] > means[:i].max(initial=-np.inf)]
    after = [t for t in new_best if t > 512 and t % 512]  # checkpoints every 512: a best between two of them
    assert after, f"the reference run has no new best between checkpoints ({new_best})"
    out = tmp_path / "run"
    assert _run(tmp_path, out, "ppo-save>eval", kill_step=after[0] + 8) is None
    killed = json.loads((out / "best" / "best_model.json").read_text())["eval_timestep"]
    assert killed == after[0]
    model = _run(tmp_path, out, "ppo-save>eval", resume=True)
    best = [json.loads((o / "best" / "best_model.json").read_text()) for o in (ref_out, out)]
    assert (best[1]["eval_timestep"], best[1]["best_mean_reward"]) == (best[0]["eval_timestep"], best[0]["best_mean_reward"])
    _same_tensors(_best_weights(ref_out), _best_weights(out), "best model")
    assert_same_run(ref, out, model)


def test_resume_with_other_n_envs_is_refused_in_one_line(tmp_path, cfg):
    """The run state (env state, rollout counts) is for the checkpoint's number of envs."""
    out = tmp_path / "run"
    train.train(_args(cfg, out, 512))
    argv = ["--algo", "ppo", "--config", str(cfg), "--out", str(out), "--timesteps", "1024", "--eval-freq", "256",
            "--save-freq", "512", "--eval-episodes", "2", "--resume", "--n-envs", "4"]
    with pytest.raises(ValueError, match=r"model_runstate_512_steps\.npz: it was saved with 8 training envs, this run has 4") as exc:
        train.train(train.parse_args(argv))
    assert "\n" not in str(exc.value)


def test_run_state_values_keep_their_types_and_run_nothing():
    """float32 stays float32 (its CSV text differs from a float's), generators continue, arrays
    are restored into the env's own (shared) arrays; a file cannot name a callable."""
    from collections import deque

    from baselines.run_state import _dec, _enc

    arrays: dict = {}
    shared = np.zeros(3)
    g = np.random.default_rng(5)
    g.random(7)
    value = {"r": np.float32(0.1), "q": deque([np.int32(3)], maxlen=4), "g": g, "a": np.arange(3.0), "t": (1, 2.5)}
    enc = json.loads(json.dumps(_enc(value, arrays, "x")))
    out = _dec(enc, arrays, {"a": shared})
    assert type(out["r"]) is np.float32 and str(out["r"]) == "0.1" and out["q"] == deque([3], maxlen=4)
    assert out["a"] is shared and shared.tolist() == [0.0, 1.0, 2.0] and out["t"] == (1, 2.5)
    assert out["g"].random() == g.random()
    bad = {"@g": {**g.bit_generator.state, "bit_generator": "seed"}}
    with pytest.raises(ValueError, match="bit generator 'seed' is not one of"):
        _dec(bad, arrays)


def test_a_retried_sweep_seed_resumes_and_a_used_folder_is_refused_before_any_run(cfg, tmp_path):
    """A sweep task rerun after its Ray worker died finds its own checkpoints: it continues
    them (resume is exact) instead of stopping at "pass --resume"; a sweep started on an earlier
    sweep's folders is refused before any run."""
    from baselines import sweep

    argv = sweep.seed_argv(0, str(cfg), "ppo", 512, tmp_path / "s", ["--eval-freq", "256", "--save-freq", "256", "--eval-episodes", "2"])
    first = sweep.train_seed(argv)
    again = sweep.train_seed(argv)  # what the retry runs
    assert first["num_timesteps"] == again["num_timesteps"] == 512
    assert again["final_mean_return"] == first["final_mean_return"]
    with pytest.raises(ValueError, match=r"holds checkpoints of an earlier run: pass -- --resume"):
        sweep.run_sweep(str(cfg), [0], 512, tmp_path / "s", extra=["--eval-freq", "256"])
    assert sweep.RETRIES >= 1


def test_a_resume_removes_the_temporaries_a_kill_left_anywhere_in_the_run(cfg, tmp_path):
    """A kill inside an atomic write leaves ``.<name>.<8 random>.tmp`` beside the target: in the
    run folder (progress.csv, evaluations.npz), in best/ or in checkpoints/; the resume, the
    folder's only writer, removes them, with or without a checkpoint to resume from."""
    out = tmp_path / "run"
    train.train(_args(cfg, out, 512, save=256))
    left = [out / ".progress.csv.abcd1234.tmp", out / "best" / ".best_model.zip.x1y2z3w4.tmp",
            out / "checkpoints" / ".model_768_steps.zip.qqqqqqqq.tmp"]
    for p in left:
        p.write_bytes(b"partial")
    keep = out / "notes.tmp"  # not the writer's pattern: the user's
    keep.write_text("mine")
    train.train(_args(cfg, out, 768, resume=True, save=256))
    assert not any(p.exists() for p in left) and keep.exists()
    fresh = tmp_path / "fresh"  # killed before its first checkpoint
    fresh.mkdir()
    (fresh / ".evaluations.npz.abcdefgh.tmp").write_bytes(b"partial")
    train.train(_args(cfg, fresh, 256, resume=True, save=256))
    assert not list(fresh.rglob(".*.tmp"))
