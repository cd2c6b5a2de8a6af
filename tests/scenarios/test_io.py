"""Result files: whole or not at all, readable like any file the user writes."""

import os
import stat

import pytest

from scenarios.io import atomic_write, write_json


def test_atomic_write_replaces_whole_and_honours_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        path = write_json(tmp_path / "sub" / "result.json", {"a": 1})
    finally:
        os.umask(old)
    assert path.read_text() == '{\n  "a": 1\n}\n'
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    atomic_write(path, b"new")
    assert path.read_bytes() == b"new" and sorted(p.name for p in path.parent.iterdir()) == \
        ["result.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    path = atomic_write(tmp_path / "result.json", b"old")
    with pytest.raises(TypeError):
        write_json(path, {"x": object()})              # not JSON: fails before any write
    with pytest.raises(TypeError):
        atomic_write(path, "text, not bytes")          # fails inside the temp-file write
    assert path.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["result.json"]
