"""Generate ``notebooks/01_paper_reproduction.ipynb`` (run: ``python notebooks/make_01.py``).

The notebook calls :func:`vservo_gym.tools.reproduce.reproduce`; with ``VSERVO_NOTEBOOK_SMALL=1``
it uses 5 noise seeds (the tests run it so); ``VSERVO_NOTEBOOK_OUT`` sets the output folder.
"""
from __future__ import annotations

import argparse
import os
import pathlib

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = pathlib.Path(__file__).resolve().parent


def cells() -> list:
    md, code = new_markdown_cell, new_code_cell
    return [
        md("# Reproducing Zhang, Fang, Liu (T-RO 2011), Section VI\n\n"
           "*Motion-Estimation-Based Visual Servoing of Nonholonomic Mobile Robots.*  This notebook runs "
           "`vservo_gym.tools.reproduce` and shows each figure next to what the paper reports.\n\n"
           "**Sign errata** (`docs/conventions.md`): frames are x forward, y left, **z up**. The "
           "estimator's angle of Eq. (7) is `theta = -h` (minus the heading), so the controller is fed "
           "`e0 = -theta_hat = h`, not `e0 = theta` as printed in (43).  The printed gains (67) are not "
           "stabilizing for either sign of `Z_i`; we keep their magnitudes and take the signs from the "
           "corrected Theorem 1 (features below the camera: `k1 = -0.0995, k2 = -0.105, lambda = +0.10`).\n\n"
           "Set `VSERVO_NOTEBOOK_SMALL=1` for a fast run (5 noise seeds instead of 100)."),
        code("import os\n"
             "from IPython.display import Image, Markdown, display\n"
             "from vservo_gym.tools.reproduce import reproduce\n\n"
             "SMALL = os.environ.get('VSERVO_NOTEBOOK_SMALL', '0') == '1'\n"
             "OUT = os.environ.get('VSERVO_NOTEBOOK_OUT', 'outputs/paper_notebook')\n"
             "res = reproduce(OUT, seeds=5 if SMALL else 100, progress=not SMALL)\n"
             "fig = lambda name: display(Image(filename=os.path.join(OUT, name)))\n"
             "sim, st, rot, ex = res['simulation'], res['statistics'], res['rotation'], res['experiment']\n"
             "print(f\"done in {res['wall_time_s']:.0f} s\")"),
        md("## Fig. 2: trajectory of the robot (simulation (66)-(67))\n\n"
           "Start `(-3.8 m, -0.5 m, 0)`, goal `(0, 0, 0)`, three features below the camera that are not on "
           "one vertical plane, 10 Hz, 680x420 pixels, 0.3 px noise.  The paper shows a smooth path; with the "
           "time-varying controller the robot first turns (the `lambda exp(-alpha t)` term of (49) pushes it "
           "off the singular manifold `e0 = 0`), then drives in and straightens up."),
        code("fig('fig2_trajectory.png')\n"
             "print(f\"final position error {100 * sim['final_position_error_m']:.2f} cm, heading error \"\n"
             "      f\"{sim['final_heading_error_deg']:.3f} deg, convergence time {sim['convergence_time_s']} s\")"),
        md("## Fig. 3: image trajectories\n\n"
           "Circles: initial image; diamonds: desired image.  As in the paper, **one feature leaves the "
           "field of view** for a while; the estimator keeps working on the two remaining points, picking "
           "the root of (25)-(26) nearer the previous estimate (motion continuity).  Dotted lines are the "
           "true projections, also outside the image."),
        code("fig('fig3_image.png')\n"
             "print('features that left the image:', [j + 1 for j in sim['features_left_image']],\n"
             "      'time outside (s):', sim['time_outside_image_s'])"),
        md("## Figs. 8 and 9 for the simulation: system errors and control inputs\n\n"
           "`e0` is plotted with the corrected sign (`e0 = -theta_hat`, the estimated heading) against the "
           "true heading.  `e1`, `e2` are the errors (42) of the controlled point.  Remark 3's practice, "
           "since `r2 = e1 exp(alpha t)` amplifies noise: once the estimated lateral offset is at its noise "
           "floor (3 mm) the amplification is switched off (docking), the translation is held once the "
           "estimated remaining motion is below 3 mm, and the control is set to zero once the heading is "
           "aligned too (see `AnalyticPolicy`)."),
        code("fig('fig8_errors.png'); fig('fig9_controls.png')"),
        md("## Statistics over noise seeds\n\n"
           "Target of this benchmark: with 0.3 px noise on every frame, final position error <= 1 cm and "
           "heading error <= 0.5 deg in at least 95 of 100 seeds (100 s each, no early stop).  The desired "
           "image is noise-free (an off-line reference, e.g. averaged over many frames): with a desired image "
           "measured once at 0.3 px the goal pose itself moves, and the pose that best matches it is within "
           "the tolerances for only ~94 of 100 seeds.  The count with such a noisy desired image is printed too."),
        code("fig('stats_final_errors.png')\n"
             "print(f\"{st['count']}/{st['seeds']} seeds within 1 cm and 0.5 deg (needed {st['needed']}): \"\n"
             "      f\"{'met' if st['met'] else 'NOT met'}  (desired image: {st['desired_noise_px']} px)\")\n"
             "nd = res['statistics_noisy_desired']\n"
             "print(f\"desired image measured once at {nd['noise_px']} px: {nd['count']}/{nd['seeds']}\")"),
        md("## Fig. 5: rotation experiment\n\n"
           "The robot is still; the camera pans about the vertical axis, 10 deg amplitude at 0.25 Hz, 4 "
           "features about 1.5 m ahead, the experiment's intrinsics (780x582, f = 800 px), 0.3 px noise on "
           "both images.  The estimated angle is that between the current and the initial (desired) image; "
           "the true `theta` of Eq. (7) is minus the pan.  The paper reports an error below 0.3 deg.  The "
           "estimator selects between the planar model and a rotation-only one (near-zero translation); "
           "without that selection the planar fit traded rotation for a spurious lateral translation on "
           "some frames (up to ~1.8 deg)."),
        code("fig('fig5_rotation.png')\n"
             "print(f\"max error {rot['max_error_deg']:.3f} deg, median {rot['median_error_deg']:.3f} deg, \"\n"
             "      f\"{100 * rot['frames_within_target']:.1f} % of frames within 0.3 deg\")"),
        md("## Second experiment (Figs. 6-9)\n\n"
           "`experiment` scene: start about 1 m in front of a 4-feature target, goal `(2.2 m, 0.4 m, 3 deg)` "
           "from it (the robot must back away).  Features are lost when `u < 30` or `u > 750` px, as in the "
           "paper; **two features leave the image** during the manoeuvre (Fig. 7, dash-dotted bounds, dashed: "
           "desired `u`)."),
        code("fig('exp_fig6_image.png'); fig('exp_fig7_u.png')\n"
             "print('features that left the image:', [j + 1 for j in ex['features_left_image']])"),
        code("fig('exp_fig8_errors.png'); fig('exp_fig9_controls.png')\n"
             "print(f\"final position error {100 * ex['final_position_error_m']:.2f} cm, heading error \"\n"
             "      f\"{ex['final_heading_error_deg']:.3f} deg, convergence time {ex['convergence_time_s']} s\")"),
        md("## Summary"),
        code("display(Markdown(res['summary_markdown']))"),
    ]


def build() -> nbformat.NotebookNode:
    nb = new_notebook(cells=cells())
    for k, cell in enumerate(nb.cells):  # fixed ids: the committed notebook is checked against this build
        cell["id"] = f"cell-{k:02d}"
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    return nb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(HERE / "01_paper_reproduction.ipynb"))
    args = ap.parse_args()
    nb = build()
    tmp = args.out + ".tmp"
    nbformat.write(nb, tmp)
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
