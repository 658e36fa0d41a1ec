"""Tests of ``vservo-gym reproduce`` and the paper-reproduction notebook."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from vservo_gym.tools import cli
from vservo_gym.tools.reproduce import ROTATION_TARGET_DEG, rotation_experiment, simulate

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIGS = ["fig2_trajectory.png", "fig3_image.png", "fig8_errors.png", "fig9_controls.png", "stats_final_errors.png",
        "fig5_rotation.png", "exp_fig6_image.png", "exp_fig7_u.png", "exp_fig8_errors.png", "exp_fig9_controls.png"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    rc = cli.main(["reproduce", "--quick", "--out", str(out), "--no-progress"])
    assert rc == 0
    return out


@pytest.mark.slow
def test_reproduce_quick_writes_figures_and_summary(quick_run):
    for name in FIGS:
        data = (quick_run / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    md = (quick_run / "summary.md").read_text()
    assert "final position error" in md and "/5**" in md and "Max estimation error" in md
    res = json.loads((quick_run / "results.json").read_text())
    # the count is the seeds whose final errors are within the paper's 1 cm / 0.5 deg, recomputed
    # here from the per-seed errors; seeds 0-4 all make it (100/100 on seeds 0-99, noise-free desired)
    for key in ("statistics", "statistics_noisy_desired"):
        st = res[key]
        within = (np.asarray(st["position_error_m"]) <= 0.01) & (np.abs(np.asarray(st["heading_error_deg"])) <= 0.5)
        assert st["seeds"] == len(within) == 5 and st["needed"] == 5, key
        assert st["count"] == int(within.sum()) == 5 and st["met"], (key, st["count"], within)
    assert f"**{res['statistics']['count']}/5**" in md
    # the statistics target uses an off-line (noise-free) desired image, and says why
    assert res["statistics"]["desired_noise_px"] == 0.0 and "goal pose itself moves" in md
    assert res["statistics_noisy_desired"]["desired_noise_px"] is None
    assert np.isfinite(res["simulation"]["final_position_error_m"])
    assert not [p for p in quick_run.iterdir() if p.name.startswith(".tmp-")]


@pytest.mark.slow
def test_paper_scene_one_feature_leaves_the_image(quick_run):
    res = json.loads((quick_run / "results.json").read_text())
    assert len(res["simulation"]["features_left_image"]) == 1
    assert res["simulation"]["min_features_in_image"] == 2


def test_experiment_scene_two_features_leave_the_image():
    # the controller's path on the true state (noise free): features 2 and 4 leave (u > 750)
    tr = simulate("experiment", "oracle", noise_px=0.0, steps=400)
    assert tr.features_left() == [1, 3] and tr.in_fov[0].all()
    assert tr.in_fov.sum(axis=1).min() == 2


def test_paper_scene_visibility_record_noise_free():
    tr = simulate("paper", "oracle", noise_px=0.0, steps=400)
    assert tr.features_left() == [1] and tr.in_fov[0].all() and tr.in_fov[-1].all()
    assert np.isnan(tr.uv[~tr.in_fov]).all()


def test_rotation_experiment_typical_error_within_target():
    rot = rotation_experiment(seed=0)
    assert rot["all_visible"] and rot["n_frames"] == 401
    assert rot["median_error_deg"] <= ROTATION_TARGET_DEG


def test_rotation_experiment_error_within_target_at_every_frame():
    # with the estimator's rotation-only model selection (planar vs pure rotation): max ~0.04 deg
    # on seeds 0-4; before it, the planar fit traded rotation for a spurious lateral translation
    # on some frames (max ~1.8 deg)
    assert rotation_experiment(seed=0)["max_error_deg"] <= ROTATION_TARGET_DEG


def test_reproduce_bad_out(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(SystemExit):
        cli.main(["reproduce", "--quick", "--out", str(f)])
    assert "not a directory" in capsys.readouterr().err


@pytest.mark.slow
def test_notebook_executes(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        pytest.skip("no 'python3' Jupyter kernel installed (pip install ipykernel)")
    nb_path = ROOT / "notebooks" / "01_paper_reproduction.ipynb"
    subprocess.run([sys.executable, str(ROOT / "notebooks" / "make_01.py"), "--out", str(tmp_path / "nb.ipynb")],
                   check=True)
    assert nb_path.read_text() == (tmp_path / "nb.ipynb").read_text(), \
        "rebuild with: python notebooks/make_01.py --out notebooks/01_paper_reproduction.ipynb"
    nb = nbformat.read(tmp_path / "nb.ipynb", as_version=4)
    env = {**os.environ, "VSERVO_NOTEBOOK_SMALL": "1", "VSERVO_NOTEBOOK_OUT": str(tmp_path / "out"),
           "MPLBACKEND": "Agg"}
    old = dict(os.environ)
    os.environ.update(env)
    try:
        client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                         resources={"metadata": {"path": str(tmp_path)}})
        client.execute()
    finally:
        os.environ.clear()
        os.environ.update(old)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert any("image/png" in o.get("data", {}) for o in outputs)
    assert (tmp_path / "out" / "summary.md").exists()
