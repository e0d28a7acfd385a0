"""Atomic writes: whole or nothing, and the permissions of a plain open under the process's umask."""

import os
import stat

import pytest

from gamut.io.atomic import atomic_write, current_umask


@pytest.fixture
def umask():
    def set_mask(mask):
        old = os.umask(mask)
        restore.append(old)
        return mask

    restore = []
    yield set_mask
    for old in reversed(restore):
        os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_mode_follows_the_umask_like_open(tmp_path, umask, mask):
    umask(mask)
    assert current_umask() == mask
    with atomic_write(tmp_path / "a.bin") as fh:
        fh.write(b"x")
    with open(tmp_path / "b.bin", "wb") as fh:  # what a plain open makes
        fh.write(b"x")
    assert stat.S_IMODE((tmp_path / "a.bin").stat().st_mode) == stat.S_IMODE((tmp_path / "b.bin").stat().st_mode)
    assert stat.S_IMODE((tmp_path / "a.bin").stat().st_mode) == 0o666 & ~mask


def test_under_umask_022_others_can_read(tmp_path, umask):
    umask(0o022)
    with atomic_write(tmp_path / "recipe.json", "w") as fh:
        fh.write("{}")
    assert stat.S_IMODE((tmp_path / "recipe.json").stat().st_mode) == 0o644


def test_an_error_leaves_no_file_and_keeps_the_old_one(tmp_path):
    target = tmp_path / "t.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(target, "w") as fh:
        fh.write("new, half written")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]
