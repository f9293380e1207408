"""Atomic writes: all or nothing, and the modes a plain write would give."""

import os

import pytest

from otpipe.io import DIR_MODE, FILE_MODE, atomic_dir, atomic_path, write_text_atomic


def mode(path):
    return path.stat().st_mode & 0o777


def test_renamed_file_and_folder_get_the_umask_modes_not_the_temporary_ones(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    written = write_text_atomic(tmp_path / "atomic.txt", "x")
    assert mode(written) == mode(plain) == FILE_MODE
    with atomic_dir(tmp_path / "folder") as tmp:
        (tmp / "inside").write_text("x")
    os.mkdir(tmp_path / "plain-folder")
    assert mode(tmp_path / "folder") == mode(tmp_path / "plain-folder") == DIR_MODE


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = write_text_atomic(tmp_path / "kept.txt", "old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.txt"]
