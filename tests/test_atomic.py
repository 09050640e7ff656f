"""AtomicGroup: all files of one output appear together, or none changes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cloud2grid.core.errors import OutputError
from cloud2grid.io import atomic
from cloud2grid.io.atomic import atomic_group


def test_commit_writes_all(tmp_path: Path) -> None:
    with atomic_group() as g:
        g.write_bytes(tmp_path / "a.pgm", b"A")
        g.write_bytes(tmp_path / "sub" / "a.yaml", b"Y")
    assert (tmp_path / "a.pgm").read_bytes() == b"A"
    assert (tmp_path / "sub" / "a.yaml").read_bytes() == b"Y"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.pgm", "a.yaml", "sub"]


def test_error_inside_block_leaves_nothing(tmp_path: Path) -> None:
    (tmp_path / "a.pgm").write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_group() as g:
        g.write_bytes(tmp_path / "a.pgm", b"new")
        raise RuntimeError("boom")
    assert [p.name for p in tmp_path.iterdir()] == ["a.pgm"]
    assert (tmp_path / "a.pgm").read_bytes() == b"old"


def test_failed_second_rename_restores_the_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "m.pgm").write_bytes(b"old pgm")
    (tmp_path / "m.yaml").write_bytes(b"old yaml")
    real_replace = os.replace

    def failing_replace(src: str | Path, dst: str | Path) -> None:
        if Path(dst).name == "m.yaml" and str(src).endswith(".tmp"):
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", failing_replace)
    with (
        pytest.raises(OutputError, match=r"m\.yaml: cannot write: No space left on device"),
        atomic_group() as g,
    ):
        g.write_bytes(tmp_path / "m.pgm", b"new pgm")
        g.write_bytes(tmp_path / "m.yaml", b"new yaml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pgm", "m.yaml"]
    assert (tmp_path / "m.pgm").read_bytes() == b"old pgm"
    assert (tmp_path / "m.yaml").read_bytes() == b"old yaml"


def test_directory_target_is_refused(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").mkdir()
    with pytest.raises(OutputError, match="target is a directory"), atomic_group() as g:
        g.write_bytes(tmp_path / "m.pgm", b"x")
        g.write_bytes(tmp_path / "m.yaml", b"y")
    assert [p.name for p in tmp_path.iterdir()] == ["m.yaml"]
