"""The v1 leaderboard (vservo_gym.rl.compare.leaderboard) and the paired statistics behind it."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from vservo_gym.tools.stats import mcnemar_exact, paired_bootstrap_diff, wilson_ci

pytest.importorskip("matplotlib")
pytest.importorskip("torch")
from vservo_gym.rl.compare import leaderboard  # noqa: E402

CANDIDATES = Path(__file__).resolve().parents[1] / "baselines" / "candidates"


@pytest.mark.parametrize("n10,n01", [(0, 0), (3, 0), (7, 2), (12, 30), (50, 49)])
def test_mcnemar_exact_is_the_two_sided_binomial_test_of_the_discordant_pairs(n10, n01):
    a = [True] * n10 + [False] * n01 + [True] * 5 + [False] * 4
    b = [False] * n10 + [True] * n01 + [True] * 5 + [False] * 4
    r = mcnemar_exact(a, b)
    assert (r["n10"], r["n01"]) == (n10, n01)
    ref = 1.0 if n10 + n01 == 0 else sps.binomtest(n10, n10 + n01, 0.5).pvalue
    assert r["p_value"] == pytest.approx(ref, rel=1e-9)
    assert r["difference"] == pytest.approx((n01 - n10) / len(a))
    with pytest.raises(ValueError, match="one length"):
        mcnemar_exact([True], [True, False])


def test_paired_bootstrap_resamples_pairs():
    rng = np.random.default_rng(0)
    x = rng.normal(size=300)
    y = x + 0.5  # a constant paired shift: every resample of the pairs gives exactly 0.5
    v, lo, hi = paired_bootstrap_diff(x, y)
    assert v == pytest.approx(0.5) and lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    v, lo, hi = paired_bootstrap_diff(x, x[::-1])  # unpaired noise: the interval straddles 0
    assert lo < 0 < hi
    assert wilson_ci(0, 10)[0] == 0.0 and wilson_ci(10, 10)[1] == 1.0


def test_leaderboard_writes_its_table_with_paired_tests(tmp_path, capsys):
    out = tmp_path / "lb"
    agent = str(CANDIDATES / "ppo_park.zip")
    assert leaderboard.main(["--policies", f"planner,analytic,{agent}", "--settings", "benchmark,dropout_0.3",
                             "--episodes", "6", "--out", str(out)]) == 0
    md = (out / "leaderboard.md").read_text()
    assert "| planner |" in md and "| analytic |" in md and "McNemar" in md
    with open(out / "leaderboard.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 2 and {r["setting"] for r in rows} == {"benchmark", "dropout_0.3"}
    board = json.loads((out / "leaderboard.json").read_text())
    by = {(r["policy"], r["setting"]): r for r in board["rows"]}
    for setting in ("benchmark", "dropout_0.3"):
        ref, other = board["parked"]["planner"][setting], board["parked"]["analytic"][setting]
        assert len(ref) == len(other) == 6
        m = mcnemar_exact(ref, other)  # the table's paired test is the one on the stored flags
        assert by[("analytic", setting)]["vs_planner_p"] == pytest.approx(m["p_value"])
        assert by[("analytic", setting)]["parked_rate"] == pytest.approx(np.mean(other))
        assert "vs_planner_p" not in by[("planner", setting)]
        r = by[(agent, setting)]
        assert r["train_steps"] > 3_000_000 and r["train_wall_s"] > 60  # a fine-tuned agent counts its start
    assert (out / "leaderboard.png").read_bytes()[:4] == b"\x89PNG"


def test_leaderboard_refuses_bad_options_before_any_work(tmp_path, capsys):
    for argv, msg in ((["--settings", "nope"], "unknown"), (["--policies", "nope"], "unknown"),
                      (["--episodes", "0"], "--episodes"), (["--agents-dir", str(tmp_path / "missing")], "no such folder")):
        with pytest.raises(SystemExit) as exc:
            leaderboard.main(argv + ["--out", str(tmp_path / "x")])
        assert exc.value.code == 2 and msg in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
