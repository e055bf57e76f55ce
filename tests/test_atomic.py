"""Atomic writes: a result appears whole or not at all; temporaries of dead writers are cleaned."""

import os
import subprocess
import sys

import pytest

from edgegrasp.atomic import atomic_write_bytes, clean_stale_temporaries, output_dir, stale, temp_prefix


def test_a_failed_folder_write_leaves_the_old_result_and_no_temporary(tmp_path):
    final = tmp_path / "result"
    with output_dir(final) as tmp:
        (tmp / "a.txt").write_text("first")
    with pytest.raises(RuntimeError), output_dir(final) as tmp:
        (tmp / "a.txt").write_text("half")
        raise RuntimeError("the stage failed")
    assert (final / "a.txt").read_text() == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]
    with output_dir(final) as tmp:  # a success replaces the old result whole
        (tmp / "b.txt").write_text("second")
    assert sorted(p.name for p in final.iterdir()) == ["b.txt"]


def test_a_failed_file_write_leaves_nothing(tmp_path):
    (tmp_path / "x").mkdir()  # the target is a folder: the rename must fail
    with pytest.raises(OSError):
        atomic_write_bytes(tmp_path / "x", b"data")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"] and not list((tmp_path / "x").iterdir())
    atomic_write_bytes(tmp_path / "y.bin", b"data")
    assert (tmp_path / "y.bin").read_bytes() == b"data" and len(list(tmp_path.iterdir())) == 2


def test_temporaries_name_their_writer_and_only_a_dead_writers_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    mine = tmp_path / f"{temp_prefix('out')}x.tmp"
    mine.write_text("live")
    theirs = tmp_path / mine.name.replace(f".{os.getpid()}@", f".{pid}@")
    theirs.write_text("dead")
    assert not stale(mine.name) and stale(theirs.name)
    removed = clean_stale_temporaries(tmp_path / "out")
    assert removed == [theirs] and mine.exists() and not theirs.exists()
