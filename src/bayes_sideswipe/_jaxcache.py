"""JAX's persistent compilation cache as a folder of whole files: no lock, no scan (issue 12).

JAX's own file cache (``jax._src.lru_cache.LRUCache``) either writes entries in
place, unlocked (no size limit), so that a process reading an entry another is
still writing deserialises a partial file and aborts, or (a size limit) holds a
file lock around every read and write and, before every write, lists the whole
folder and reads every entry's access-time file to decide what to evict. With
the few thousand entries this package compiles, that scan took 0.27 s per
write: 84 s of a 144 s test module, serialised across processes by the lock.

Here each entry is written to a temporary file in the folder and renamed into
place (atomic on one file system), so readers see a whole entry or none, and
nothing is ever evicted: delete the folder to reclaim its space. The cache is
installed through JAX's private module; should that module change, JAX's own
cache with its lock and size limit is used instead.
"""

import contextlib
import os
import uuid
from pathlib import Path


def install(folder):
    """Use an :func:`atomic_file_cache` in ``folder`` as this process's persistent cache; False if JAX's is used.

    Called at every fit (inference.enable_compilation_cache): the cache already installed for ``folder`` is kept.
    """
    import jax

    try:  # private API: see the module docstring
        from jax._src import compilation_cache as cc
        from jax._src import lru_cache

        with cc._cache_initialized_mutex:
            current = cc._cache
            if not (type(current).__name__ == "AtomicFileCache" and current.path == Path(folder)):
                cc._cache = atomic_file_cache(lru_cache, folder)
                cc._cache_initialized = True
        return True
    except (ImportError, AttributeError, TypeError):
        # A size limit makes JAX hold its file lock (the filelock package) around each cache read and write.
        # 8 GiB: far above what this package compiles, so in practice nothing is evicted.
        jax.config.update("jax_compilation_cache_max_size", 8 * 2**30)
        return False


def atomic_file_cache(lru_cache, folder):
    """JAX's ``LRUCache`` without eviction (so without its lock), each new entry renamed into place whole."""
    suffix = lru_cache._CACHE_SUFFIX  # looked up here: a JAX without it falls back in install()

    class AtomicFileCache(lru_cache.LRUCache):
        def put(self, key, value):
            if not key:
                raise ValueError("key cannot be empty")
            path = self.path / f"{key}{suffix}"
            if not path.exists():
                _write_whole(path, value)

    return AtomicFileCache(str(folder), max_size=-1)


# --------------------------------------------------------------------------
# traced programs kept across processes (jax.export)

EXPORTED = "exported"
"""Sub-folder of the cache folder holding serialised traced programs (``*.jaxexport``)."""


def exported(name, make, args, key, folder, *, compiler_options=None):
    """``make()``'s function as a ``jax.export`` of its jit for ``args``' shapes, loaded from ``folder`` if a process
    saved it.

    The persistent cache stores XLA's executables, but every process still
    traces and lowers a program before it can look one up: for the pickup
    case's NUTS loop that is about 4 s of a 6.5 s warm start (issue 12). An
    exported program is already traced and lowered, so a later process only
    deserialises it (milliseconds) and finds its executable in the cache;
    ``make`` (which may itself be costly: an initialised kernel) is called
    only to export. The program takes and returns flat lists of arrays, so no
    pytree type needs registering; the result's structure, seen while
    tracing, is pickled beside it in the file (as the cache's executables,
    the folder is trusted). Its file name is a sha256 of ``key`` (what the
    program depends on beyond the package: the caller's shape), the
    package's own Python sources, the versions of jax, jaxlib and numpyro,
    the backend (a program is lowered for one platform) and ``args``' tree
    and shapes, so an edited package, another library version or a GPU
    install sharing the folder never loads a stale one. Each file is renamed
    into place whole. Returns a function of ``*args``, or None where
    serialisation is unavailable (the ``flatbuffers`` package): then the
    caller jits the function itself. ``compiler_options``: XLA options for
    compiling the loaded program (``jax.jit``'s; the persistent cache keys
    executables by them too).
    """
    import hashlib
    import importlib
    import pickle

    import jax

    try:
        importlib.import_module("jax._src.export.serialization")  # raises ImportError without flatbuffers
    except ImportError:
        return None
    leaves, in_tree = jax.tree.flatten(args)
    digest = hashlib.sha256()
    for part in (name, repr(key), _source_hash(), _versions(), jax.default_backend(), str(in_tree),
                 jax.config.jax_enable_x64, [(jax.numpy.shape(x), str(jax.numpy.result_type(x))) for x in leaves]):
        digest.update(repr(part).encode() + b"\0")
    path = Path(folder) / EXPORTED / f"{name}-{digest.hexdigest()[:32]}.jaxexport"
    try:
        out_tree, blob = pickle.loads(path.read_bytes())
        program = jax.export.deserialize(bytearray(blob))
    except Exception:  # absent (FileNotFoundError) or unreadable: export afresh, replacing it
        fn, trees = make(), []

        def flat(*xs):
            out = fn(*jax.tree.unflatten(in_tree, xs))
            trees.append(jax.tree.structure(out))
            return jax.tree.leaves(out)

        program = jax.export.export(jax.jit(flat))(*leaves)
        out_tree = trees[-1]
        _write_whole(path, pickle.dumps((out_tree, bytes(program.serialize()))))
    call = jax.jit(program.call, compiler_options=compiler_options) if compiler_options else program.call
    return lambda *a: jax.tree.unflatten(out_tree, call(*jax.tree.leaves(a)))


def _write_whole(path, data):
    """``data`` (bytes) to ``path`` through a temporary file renamed into place.

    Not _io.write_atomic: bytes, no fsync per entry (a lost entry is only compiled again; a cold suite
    writes thousands), and the umask's permissions, as JAX's own entries have. A name of its own per
    writer; the prefix keeps a killed writer's leftover out of the cache's "*-cache" names.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.parent / f".partial-{os.getpid()}-{uuid.uuid4().hex}"
    try:
        with open(partial, "xb") as f:
            f.write(data)
        os.replace(partial, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(partial)
        raise


def _source_hash():
    """sha256 of this package's Python sources (names and bytes), computed once per process."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        import hashlib

        root = Path(__file__).parent
        digest = hashlib.sha256()
        for p in sorted(root.rglob("*.py")):
            digest.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
        _SOURCE_HASH = digest.hexdigest()
    return _SOURCE_HASH


_SOURCE_HASH = None


def _versions():
    from importlib.metadata import version

    return tuple(version(p) for p in ("jax", "jaxlib", "numpyro"))
