"""The atomic writer: regular files only, write through symlinks, fsync before rename (issue 10, defect 5)."""
import os
import stat

import pytest

from vservo_gym.tools import atomic, evaluation
from vservo_gym.tools.atomic import check_destination, write_text


def test_symlink_is_written_through_to_its_target(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_text(link, "new")
    assert link.is_symlink(), "the link must survive"
    assert target.read_text() == "new"


def test_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "sub" / "made.json")
    write_text(link, "x")
    assert link.is_symlink() and (tmp_path / "sub" / "made.json").read_text() == "x"


def test_named_pipe_is_refused_and_kept(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="named pipe"):
        write_text(fifo, "x")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_device_is_refused_and_kept():
    with pytest.raises(ValueError, match="device"):
        write_text("/dev/null", "x")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.parametrize("bad", ["", None])
def test_empty_path_is_refused(bad):
    with pytest.raises(ValueError, match="empty"):
        check_destination(bad)


def test_folder_and_file_in_the_way_are_refused(tmp_path):
    with pytest.raises(ValueError, match="is a folder"):
        write_text(tmp_path, "x")
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match="not a folder"):
        write_text(tmp_path / "f" / "out.json", "x")


def test_data_is_fsynced_before_the_rename(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(atomic.os, "replace", lambda a, b: (events.append("replace"), real_replace(a, b))[1])
    write_text(tmp_path / "a.txt", "data")
    assert events[:2] == ["fsync", "replace"]


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    dest = tmp_path / "a.txt"
    dest.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(dest) as tmp:
            open(tmp, "w").write("half")
            raise RuntimeError("killed")
    assert dest.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]


@pytest.mark.parametrize("dest", ["", "/dev/null", "."])
def test_evaluate_refuses_a_bad_json_destination_before_any_work(dest, monkeypatch, capsys):
    def must_not_run(*a, **k):
        raise AssertionError("the evaluation ran before the destination was checked")

    monkeypatch.setattr(evaluation, "evaluate", must_not_run)
    with pytest.raises(SystemExit) as exc:
        evaluation.main(["--policy", "analytic", "--episodes", "1", "--json", dest, "--no-progress"])
    assert exc.value.code == 2 and "error: --json: " in capsys.readouterr().err
