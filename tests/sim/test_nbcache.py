"""sim._nbcache: the package's numba cache is cleared exactly when a source changes."""

from __future__ import annotations

from sim._nbcache import clear_if_sources_changed


def test_cache_cleared_once_per_source_change(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    cached = pkg / "sub" / "__pycache__" / "b.f-3.py311.1.nbc"
    other = pkg / "sub" / "__pycache__" / "b.cpython-311.pyc"
    cached.write_bytes(b"stale")
    other.write_bytes(b"bytecode")
    assert clear_if_sources_changed(pkg)  # first sight: no digest yet
    assert not cached.exists() and other.exists()
    cached.write_bytes(b"fresh")
    assert not clear_if_sources_changed(pkg)  # nothing changed: kept
    assert cached.exists()
    (pkg / "a.py").write_text("x = 3\n")  # an edit in ANOTHER file than b's
    assert clear_if_sources_changed(pkg)
    assert not cached.exists()
