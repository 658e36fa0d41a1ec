"""The fuzzing harness (package benchmarks/fuzz) runs end to end at a tiny scale and reports every input once."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CATS = ("clear", "unclear", "silent_bad", "crash", "ok")


def _run(cmd: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def test_tiny_fuzz_run_reports_counts_per_target(tmp_path):
    out = tmp_path / "fuzz.json"
    cmd = [sys.executable, "-m", "benchmarks.fuzz", "--scale", "0.005", "--targets", "config,estimator", "--json", str(out)]
    proc = _run(cmd, ROOT, {**os.environ, "PYTHONPATH": str(ROOT)})
    assert "| target | inputs tried | clear errors | unclear errors | silent bad | crashes |" in proc.stdout
    report = json.loads(out.read_text())
    assert report["seed"] == 0 and set(report["targets"]) == {"config", "estimator"}
    assert "clear error" in report["categories"] and "silent bad" in report["categories"]
    for name, t in report["targets"].items():
        assert t["error"] is None, (name, t["error"])
        assert t["tried"] == sum(t[c] for c in CATS) > 0, name
        assert all(set(x) >= {"cat", "where", "value", "detail"} and x["cat"] in CATS for x in t["examples"])
    assert report["targets"]["estimator"]["tried"] == 100  # 20000 calls x 0.005


def test_fuzz_runs_as_a_directory_script_from_elsewhere(tmp_path):
    """``python benchmarks/fuzz`` (no PYTHONPATH, another cwd): the spawned workers still import the package."""
    out = tmp_path / "fuzz.json"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    _run([sys.executable, str(ROOT / "benchmarks" / "fuzz"), "--scale", "0.001", "--targets", "estimator", "--json", str(out)], tmp_path, env)
    t = json.loads(out.read_text())["targets"]["estimator"]
    assert t["error"] is None and t["tried"] == 20
