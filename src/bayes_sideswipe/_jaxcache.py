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
            if path.exists():
                return
            # Not _io.write_atomic: bytes, no fsync per entry (a lost entry is only compiled again; a cold
            # suite writes thousands), and the umask's permissions, as JAX's own entries have. A name of its
            # own per writer; the prefix keeps a killed writer's leftover out of the cache's "*-cache" names.
            partial = self.path / f".partial-{os.getpid()}-{uuid.uuid4().hex}"
            try:
                with open(partial, "xb") as f:
                    f.write(value)
                os.replace(partial, path)
            except BaseException:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(partial)
                raise

    return AtomicFileCache(str(folder), max_size=-1)
