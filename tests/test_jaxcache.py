"""The persistent compilation cache: whole entries renamed into place, no lock, no eviction (issue 12)."""

import os
import pickle

import jax
import pytest
from jax._src import compilation_cache as cc
from jax._src import lru_cache

from bayes_sideswipe import _jaxcache, inference


def test_the_package_cache_is_installed_without_eviction(monkeypatch):
    folder = inference.enable_compilation_cache()
    cache = cc._cache
    assert isinstance(cache, lru_cache.LRUCache) and type(cache).__name__ == "AtomicFileCache"
    assert str(cache.path) == str(folder) and not cache.eviction_enabled  # no lock, no folder scan
    used = []
    for name in ("get", "put"):
        method = getattr(cache, name)
        monkeypatch.setattr(cache, name, lambda *a, _m=method, _n=name: used.append(_n) or _m(*a))
    jax.jit(lambda v: v * 7.25 + 0.5).lower(jax.numpy.arange(3.0)).compile()  # a compile goes through it
    assert used[0] == "get" and set(used) <= {"get", "put"}
    assert cache.get("no-such-key") is None


def test_an_entry_is_written_whole_once_and_a_failed_write_leaves_nothing(tmp_path, monkeypatch):
    cache = _jaxcache.atomic_file_cache(lru_cache, tmp_path)
    cache.put("k1", b"first")
    cache.put("k1", b"second")  # an existing key is kept, as JAX's cache does
    assert cache.get("k1") == b"first"
    assert sorted(os.listdir(tmp_path)) == ["k1-cache"]
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(tmp_path / "k1-cache").st_mode & 0o777 == 0o666 & ~umask  # readable as JAX's own entries

    def killed(src, dst):
        raise KeyboardInterrupt  # interrupted between writing and renaming

    monkeypatch.setattr(_jaxcache.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        cache.put("k2", b"x" * 100_000)
    assert cache.get("k2") is None and sorted(os.listdir(tmp_path)) == ["k1-cache"]
    with pytest.raises(ValueError, match="key cannot be empty"):
        cache.put("", b"v")


def test_without_the_private_api_jaxs_locked_cache_is_used(monkeypatch):
    before = jax.config.jax_compilation_cache_max_size
    monkeypatch.delattr(lru_cache, "LRUCache")
    try:
        assert _jaxcache.install("/nonexistent/never-created") is False
        assert jax.config.jax_compilation_cache_max_size == 8 * 2**30
    finally:
        jax.config.update("jax_compilation_cache_max_size", before)


def _program_args(n=3):
    import jax.numpy as jnp

    def fn(x, d):
        return {"y": x * d["a"] + 1.0, "total": x.sum()}, d["a"]

    args = (jnp.arange(float(n)), {"a": jnp.asarray(2.5)})
    return fn, args


def _same(a, b):
    return jax.tree.structure(a) == jax.tree.structure(b) and all(
        (x == y).all() for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_an_exported_program_is_saved_once_and_found_by_its_key(tmp_path, monkeypatch):
    fn, args = _program_args()
    first = _jaxcache.exported("t", lambda: fn, args, ("shape", 1), tmp_path)
    (saved,) = (tmp_path / _jaxcache.EXPORTED).iterdir()
    assert _same(first(*args), fn(*args))
    with monkeypatch.context() as m:  # a later call reads the file: nothing is traced or exported again
        m.setattr(jax.export, "export", lambda *a, **k: pytest.fail("exported again"))
        again = _jaxcache.exported("t", lambda: pytest.fail("made again"), args, ("shape", 1), tmp_path)
        assert _same(again(*args), first(*args))
    # Another key, other argument shapes, or other package sources: another program, never the saved one.
    _jaxcache.exported("t", lambda: fn, args, ("shape", 2), tmp_path)
    _jaxcache.exported("t", lambda: fn, _program_args(4)[1], ("shape", 1), tmp_path)
    with monkeypatch.context() as m:
        m.setattr(_jaxcache, "_SOURCE_HASH", "an edited package")
        _jaxcache.exported("t", lambda: fn, args, ("shape", 1), tmp_path)
    with monkeypatch.context() as m:  # a program is lowered for one platform: another backend, another file
        m.setattr(jax, "default_backend", lambda: "gpu")
        _jaxcache.exported("t", lambda: fn, args, ("shape", 1), tmp_path)
    assert len(list((tmp_path / _jaxcache.EXPORTED).iterdir())) == 5
    # A damaged file is exported afresh and replaced.
    monkeypatch.undo()
    saved.write_bytes(b"not a program" * 10)
    assert _same(_jaxcache.exported("t", lambda: fn, args, ("shape", 1), tmp_path)(*args), fn(*args))
    out_tree, blob = pickle.loads(saved.read_bytes())  # the result's structure kept beside the program
    assert out_tree == jax.tree.structure(fn(*args)) and jax.export.deserialize(bytearray(blob))


def test_without_serialisation_the_caller_is_told_to_jit(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "jax._src.export.serialization", None)  # as without flatbuffers
    fn, args = _program_args()
    assert _jaxcache.exported("t", lambda: fn, args, ("shape", 1), tmp_path) is None
    assert not (tmp_path / _jaxcache.EXPORTED).exists()
