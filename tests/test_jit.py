"""vservo_gym.core.jit and the first run: the compile notice, compile time left out of progress
bars, a cache that cannot be written, ``vservo-gym warmup``."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from vservo_gym.core import jit
from vservo_gym.tools import progress
from vservo_gym.tools.warmup import main as warmup_main
from vservo_gym.tools.warmup import warmup

ROOT = Path(__file__).resolve().parents[1]

NO_LOCATOR = "import numba.core.caching as c; c.CacheImpl._locator_classes = []  # as where no folder is writable\n"


def _python(code: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k != "VSERVO_GYM_QUIET"}
    full.update(PYTHONPATH=f"{ROOT}{os.pathsep}{cwd}", **env)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, env=full, capture_output=True, text=True,
                          timeout=300)


def test_the_first_compile_shows_one_notice_and_a_warm_cache_none(tmp_path):
    code = """
        from vservo_gym.core.jit import compile_seconds
        from vservo_gym.sim.noise import hash_base, uniform64
        hash_base(1, 2, 3); uniform64(hash_base(1, 2, 3), 4)  # two compiles
        print("compiled", compile_seconds() > 0)
    """
    cache = str(tmp_path / "cache")
    cold = _python(code, tmp_path, NUMBA_CACHE_DIR=cache)
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count("vservo-gym: compiling the simulation kernels") == 1 and cache in cold.stderr
    assert "compiled True" in cold.stdout
    warm = _python(code, tmp_path, NUMBA_CACHE_DIR=cache)
    assert warm.returncode == 0 and "compiling" not in warm.stderr and "compiled False" in warm.stdout
    quiet = _python(code, tmp_path, NUMBA_CACHE_DIR=str(tmp_path / "other"), VSERVO_GYM_QUIET="1")
    assert quiet.returncode == 0 and "compiling" not in quiet.stderr and "compiled True" in quiet.stdout


def test_no_writable_cache_warns_once_and_compiles_instead_of_a_traceback(tmp_path):
    (tmp_path / "kern.py").write_text(textwrap.dedent("""
        from vservo_gym.core.jit import njit

        @njit
        def add(x):
            return x + 1

        @njit(inline="always")
        def twice(x):
            return 2 * x
    """))
    ours = _python(NO_LOCATOR + "import warnings\nwarnings.simplefilter('always')\nimport kern\nprint(kern.add(1), kern.twice(2))\n",
                   tmp_path)
    assert ours.returncode == 0, ours.stderr
    assert ours.stdout.split() == ["2", "4"]
    assert ours.stderr.count("CacheUnavailableWarning") == 1 and "NUMBA_CACHE_DIR" in ours.stderr and "Traceback" not in ours.stderr
    # the same decorator from numba itself: the traceback this module turns into a warning
    (tmp_path / "plain.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef add(x):\n    return x + 1\n")
    plain = _python(NO_LOCATOR + "import plain\n", tmp_path)
    assert plain.returncode != 0 and "no locator available" in plain.stderr


def test_progress_bars_leave_the_compile_time_out_of_their_clock(monkeypatch):
    import io

    clock = {"s": 1.0}
    monkeypatch.setattr(progress, "compile_seconds", lambda: clock["s"])
    bar = progress.progress_bar(total=10, file=io.StringIO(), mininterval=0)
    start, last = bar.start_t, bar.last_print_t
    clock["s"] = 31.0  # 30 s compiled since the bar started
    bar.update(1)
    assert bar.start_t == pytest.approx(start + 30.0) and bar.last_print_t >= last + 30.0
    bar.update(1)  # no compile since: the clock stays
    assert bar.start_t == pytest.approx(start + 30.0)
    bar.close()
    off = progress.progress_bar(total=1, disable=True)
    clock["s"] = 50.0
    off.update(1)  # a disabled bar has no clock to move, and does not fail
    off.close()


def test_warmup_runs_the_first_session_and_refuses_unknown_policies(capsys):
    out = warmup(policies=())
    assert out["seconds"] >= out["compile_seconds"] >= 0.0
    with pytest.raises(ValueError, match="unknown policies.*'nope'"):
        warmup(policies=("nope",))
    assert warmup_main(["--policies", "nope"]) == 2
    assert "vservo-gym warmup: error: warmup: unknown policies" in capsys.readouterr().err
    assert jit.compile_seconds() >= 0.0
