"""The comparison study (vservo_gym.rl.compare; the notebook from baselines/notebook.py) on a tiny grid."""
from __future__ import annotations

import csv
import math

import gymnasium as gym
import numpy as np
import pytest
from helpers import rollout

from vservo_gym.policies import OraclePolicy

pytest.importorskip("matplotlib")
torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from baselines import notebook as notebook_report  # noqa: E402
from vservo_gym.rl.compare import grid as compare, report, study  # noqa: E402


class DummyAgent:
    """A learned-agent stand-in with the zoo's predict on raw batched obs: drive forward
    slowly, steer towards the mean image offset."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        f = np.asarray(obs["features"])
        d = np.asarray(obs["desired"])
        vis = np.asarray(obs["visible"])[..., None]
        err = ((f - d) * vis).sum(1) / np.maximum(vis.sum(1), 1)
        a = np.stack([np.full(len(f), 0.1), np.clip(2.0 * err[:, 0], -1, 1)], axis=1).astype(np.float32)
        return a, state


def test_bootstrap_known_cases():
    v, lo, hi = compare.bootstrap_ci(np.ones(50), "mean")
    assert (v, lo, hi) == (1.0, 1.0, 1.0)
    # Bernoulli(0.5), n = 400: normal-theory 95 % CI half-width = 1.96 * 0.5 / 20 = 0.049
    x = np.r_[np.ones(200), np.zeros(200)]
    v, lo, hi = compare.bootstrap_ci(x, "mean", n_boot=2000, seed=1)
    assert v == 0.5
    assert abs((hi - lo) / 2 - 0.049) < 0.008 and lo < 0.5 < hi
    # median of N(0, 1), n = 1000: SE = sqrt(pi/2) / sqrt(n) = 0.0396, half-width ~ 0.078
    z = np.random.default_rng(3).standard_normal(1000)
    v, lo, hi = compare.bootstrap_ci(z, "median", n_boot=1000, seed=0)
    assert lo <= v <= hi and abs((hi - lo) / 2 - 0.078) < 0.025
    # reproducible with the fixed seed; NaNs ignored; all-NaN -> NaN
    assert compare.bootstrap_ci(z, "p95") == compare.bootstrap_ci(z, "p95")
    assert compare.bootstrap_ci([1.0, np.nan, 3.0], "mean")[0] == 2.0
    assert all(math.isnan(t) for t in compare.bootstrap_ci([np.nan, np.nan], "median"))


def test_grid_and_seeds():
    cells = compare.grid_cells("default")
    assert len(cells) == 24 and len(set(cells)) == 24
    assert len(compare.grid_cells("small")) == 2
    narrow = compare.Cell(0.3, 0.1, "narrow").env_kwargs()
    assert narrow["camera"].margin_px == compare.NARROW_MARGIN_PX
    assert compare.SEED_BASE >= 20_000_000


def test_single_pass_matches_terminate_on_success():
    """The trajectory up to the first success of the non-terminating run is the episode
    that terminate_on_success=True runs: same success flags and times."""
    cell, E, T = compare.Cell(0.3, 0.1), 6, 600
    batch = compare.CellBatch([cell], E, max_steps=T)
    ep = compare.run_policy(compare.make_policy("oracle", batch), batch)
    kw = cell.env_kwargs(max_steps=T)
    kw["terminate_on_success"] = True
    envs = gym.make_vec("vservo/Parking-v1", num_envs=E, vectorization_mode="vector_entry_point", **kw)
    ro = rollout(envs, policy=OraclePolicy.from_env(envs), seed=compare.SEED_BASE, steps=T, until_done=True)
    end = np.argmax(ro.done, axis=0)  # the step that ended each env's first episode
    succ = ro.stacked("is_success")[end, np.arange(E)]
    t = (end + 1) * 0.1
    assert succ.any(), "the oracle should park some episodes within 60 s"
    np.testing.assert_array_equal(ep["success"].astype(bool), succ)
    np.testing.assert_allclose(ep["t_success"][succ], t[succ])


@pytest.mark.slow
def test_compare_end_to_end(tmp_path, monkeypatch):
    orig = compare.make_policy
    monkeypatch.setattr(compare, "make_policy",
                        lambda name, batch, agents_dir=compare.AGENTS_DIR: DummyAgent() if name == "dummy" else orig(name, batch, agents_dir))
    res = study.run_comparison(["analytic", "oracle", "dummy"], grid="small", episodes=3, max_steps=120,
                                 out=tmp_path, n_boot=100, progress=False)
    for name in ("summary.csv", "summary.md", "meta.json", "success_vs_noise.png", "success_vs_dropout.png",
                 "precision_vs_noise.png", "trajectories.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporary files left behind"
    with open(tmp_path / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 2  # policies x cells
    assert set(rows[0]) == set(report.CSV_COLUMNS)
    assert {r["policy"] for r in rows} == {"analytic", "oracle", "dummy"}
    for r in rows:
        assert int(r["n_episodes"]) == 3
        for col, *_ in compare.METRICS:
            v, lo, hi = (float(r[c]) for c in (col, f"{col}_ci_low", f"{col}_ci_high"))
            if not math.isnan(v):
                assert lo <= v <= hi, (r["policy"], col, lo, v, hi)
    # each row is the mean over its own cell's episodes (a row written for the wrong cell or
    # policy fails: the two cells differ in dropout, so in the measured-feature counts)
    cells = compare.grid_cells("small")
    for r in rows:
        ep = res["episodes"][r["policy"]]
        sel = ep["cell"] == cells.index(compare.Cell(float(r["noise_px"]), float(r["dropout"]), r["fov"]))
        assert float(r["success_rate"]) == pytest.approx(np.mean(ep["success"][sel]), abs=1e-6), r
        assert float(r["frac_lt3_visible"]) == pytest.approx(np.mean(ep["frac_lt3"][sel]), abs=1e-6), r  # the CSV keeps 6 digits
    # the dummy creeps forward at 0.1 for 12 s: it never parks
    assert [float(r["success_rate"]) for r in rows if r["policy"] == "dummy"] == [0.0, 0.0]
    md = (tmp_path / "summary.md").read_text()
    assert "| noise px | dropout | FOV | analytic | oracle | dummy |" in md
    assert "**dummy** (learned agent) vs **analytic**" in md
    parsed = report.read_csv(tmp_path / "summary.csv")
    assert parsed[0]["noise_px"] == 0.3 and isinstance(parsed[0]["success_rate"], float)
    # the same seeds for every policy: oracle ignores noise, so its two cells differ only by dropout
    # (which the oracle does not see): identical episodes
    ep = res["episodes"]["oracle"]
    a, b = ep["settled_pos"][ep["cell"] == 0], ep["settled_pos"][ep["cell"] == 1]
    np.testing.assert_allclose(a, b)


def test_available_agents(tmp_path):
    (tmp_path / "x.zip").write_bytes(b"")
    (tmp_path / "x.json").write_text("{}")
    (tmp_path / "y.zip").write_bytes(b"")  # no sidecar: not an agent
    (tmp_path / "bc.pt").write_bytes(b"")
    assert compare.available_agents(tmp_path) == ["x", "bc"]
    assert compare.available_agents(tmp_path / "missing") == []


@pytest.mark.slow
def test_notebook_executes_small(tmp_path, monkeypatch):
    """notebooks/02_rl_vs_analytic.ipynb runs with VSERVO_NOTEBOOK_SMALL=1 (a 2-cell grid,
    a few short episodes), and the committed notebook is what baselines.notebook builds."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    committed = root / "notebooks" / "02_rl_vs_analytic.ipynb"
    built = notebook_report.build_notebook(tmp_path / "nb.ipynb")
    assert committed.read_text() == built.read_text(), "rebuild with: python -m baselines.notebook --notebook notebooks/02_rl_vs_analytic.ipynb"
    try:
        from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

        KernelSpecManager().get_kernel_spec("python3")
    except (ImportError, NoSuchKernel) as e:  # pragma: no cover
        pytest.skip(f"no python3 Jupyter kernel ({e}); install one with `python -m ipykernel install --user`")
    monkeypatch.setenv("VSERVO_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("VSERVO_NOTEBOOK_EPISODES", "2")
    monkeypatch.setenv("VSERVO_NOTEBOOK_STEPS", "80")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(str(built), as_version=4)
    nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(root / "notebooks")}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "small run: 4 rows" in text
    shown = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "display_data"]
    assert any("image/png" in o["data"] for o in shown) and any("text/markdown" in o["data"] for o in shown)


def test_the_zero_and_random_floors_are_reported_as_baselines_not_learned_agents():
    from vservo_gym.rl.compare.report import is_learned

    assert not is_learned("zero") and not is_learned("random") and not is_learned("planner")
    assert is_learned("ppo_park")
