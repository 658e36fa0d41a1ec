"""The atomic writer keeps permissions, never touches the process umask, takes names up to
NAME_MAX and refuses a path that names a folder (issue 19, defect 9)."""
import os
import stat
import threading
import time

import pytest

from vservo_gym.tools import atomic
from vservo_gym.tools.atomic import save_figure, write_text


@pytest.mark.parametrize("mode", [0o600, 0o755, 0o640])
def test_overwrite_keeps_the_files_mode(tmp_path, mode):
    dest = tmp_path / "secret.json"
    dest.write_text("old")
    os.chmod(dest, mode)
    write_text(dest, "new")
    assert dest.read_text() == "new" and stat.S_IMODE(os.stat(dest).st_mode) == mode


def test_overwrite_through_a_symlink_keeps_the_targets_mode(tmp_path):
    target = tmp_path / "real.sh"
    target.write_text("old")
    os.chmod(target, 0o700)
    (tmp_path / "link.sh").symlink_to(target)
    write_text(tmp_path / "link.sh", "new")
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o700 and target.read_text() == "new"


def test_new_file_gets_0666_less_the_umask_without_calling_os_umask(tmp_path, monkeypatch):
    old = os.umask(0o027)  # the test sets it; the writer must only read its effect
    try:
        def forbidden(*a):
            raise AssertionError("os.umask changes the umask of every thread; the writer must not call it")

        monkeypatch.setattr(os, "umask", forbidden)
        write_text(tmp_path / "new.txt", "x")
        assert stat.S_IMODE(os.stat(tmp_path / "new.txt").st_mode) == 0o640
    finally:
        monkeypatch.undo()
        os.umask(old)


def test_other_threads_files_keep_the_umask_while_the_writer_runs(tmp_path, monkeypatch):
    old = os.umask(0o022)
    real_umask = os.umask

    def slow_umask(mask):  # widens the window in which a writer that sets the umask exposes it
        prev = real_umask(mask)
        time.sleep(0.002)
        return prev

    monkeypatch.setattr(os, "umask", slow_umask)
    stop, made = threading.Event(), []
    other = tmp_path / "other"
    other.mkdir()

    def create():
        i = 0
        while not stop.is_set():
            p = other / f"f{i}"
            with open(p, "w"):
                pass
            made.append(p)
            i += 1

    t = threading.Thread(target=create)
    t.start()
    try:
        for i in range(100):
            write_text(tmp_path / "out.txt", str(i))
    finally:
        stop.set()
        t.join()
        monkeypatch.undo()
        os.umask(old)
    modes = {stat.S_IMODE(os.stat(p).st_mode) for p in made}
    assert made and modes == {0o644}, f"another thread's files got modes {sorted(map(oct, modes))}"


@pytest.mark.parametrize("length", [241, 250, 255])
def test_names_up_to_name_max_are_written(tmp_path, length):
    dest = tmp_path / ("n" * (length - 5) + ".json")
    write_text(dest, "x")
    assert dest.read_text() == "x" and os.listdir(tmp_path) == [dest.name]


def test_figure_with_a_long_name_keeps_its_format(tmp_path):
    plt = pytest.importorskip("matplotlib.pyplot")  # an optional third-party extra
    fig = plt.figure()
    dest = tmp_path / ("f" * 250 + ".png")
    save_figure(fig, dest)
    plt.close(fig)
    assert dest.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("tail", ["/", "/.", "/.."])
def test_a_path_that_names_a_folder_is_refused(tmp_path, tail):
    dest = str(tmp_path / "out") + tail
    with pytest.raises(ValueError, match="names a folder"):
        write_text(dest, "x")
    assert not (tmp_path / "out").exists() and os.listdir(tmp_path) == []


def test_check_destination_refuses_a_trailing_slash_before_any_work(tmp_path):
    with pytest.raises(ValueError, match=r"out/' names a folder"):
        atomic.check_destination(str(tmp_path / "out") + "/")


@pytest.mark.parametrize("name", ["a.json", "n" * 250 + ".json", "é" * 120 + ".json"])
def test_temporaries_keep_mkstemps_pattern_and_fit_name_max(tmp_path, name):
    import re

    with atomic.atomic_path(tmp_path / name) as tmp:
        base = os.path.basename(tmp)
        assert len(base.encode()) <= 255 and re.fullmatch(r"\..+\.[a-z0-9_]{8}\.tmp", base), base
        if len(name.encode()) < 200:  # what outputs.remove_stale_temps looks for: '.<name>.<8 random>.tmp'
            assert base.startswith(f".{name}.")
        open(tmp, "w").write("x")
    assert (tmp_path / name).read_text() == "x"


def test_a_secret_is_not_readable_by_others_while_it_is_rewritten(tmp_path):
    dest = tmp_path / "token"
    dest.write_text("old")
    os.chmod(dest, 0o600)
    old = os.umask(0o022)
    try:
        with atomic.atomic_path(dest) as tmp:
            open(tmp, "w").write("new secret")
            assert stat.S_IMODE(os.stat(tmp).st_mode) & 0o077 == 0, oct(os.stat(tmp).st_mode)
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(dest).st_mode) == 0o600 and dest.read_text() == "new secret"


def test_a_read_only_file_is_replaced_and_stays_read_only(tmp_path):
    dest = tmp_path / "ro.json"
    dest.write_text("old")
    os.chmod(dest, 0o444)
    write_text(dest, "new")
    assert dest.read_text() == "new" and stat.S_IMODE(os.stat(dest).st_mode) == 0o444
