"""Seconds per persistent-cache write: JAX's size-limited cache against the package's (issue 12).

    python bench/bench_cache.py [--entries 0 1000 3000] [--writes 50]

For each folder size, a temporary folder is filled with that many entries (20 kB
each, the size of a small eager op's executable), then ``--writes`` new entries
are written through JAX's ``LRUCache`` with the 8 GiB limit the package set
before (file lock, folder scan before each write) and through
``bayes_sideswipe._jaxcache``'s cache (renamed into place, no scan). Prints the
mean seconds per write of each. A cold test suite writes about 3000 entries.
"""

import argparse
import pathlib
import tempfile
import time


def per_write(cache, n, size):
    value = b"\0" * size
    t0 = time.perf_counter()
    for i in range(n):
        cache.put(f"new-{i}", value)
    return (time.perf_counter() - t0) / n


def main():
    from jax._src import lru_cache

    from bayes_sideswipe import _jaxcache

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--entries", type=int, nargs="+", default=[0, 1000, 3000])
    ap.add_argument("--writes", type=int, default=50)
    args = ap.parse_args()
    size = 20_000
    print(f"{'entries':>8} {'JAX LRUCache, 8 GiB limit':>27} {'_jaxcache':>12}")
    for n in args.entries:
        row = []
        for make in (lambda d: lru_cache.LRUCache(d, max_size=8 * 2**30),
                     lambda d: _jaxcache.atomic_file_cache(lru_cache, d)):
            with tempfile.TemporaryDirectory() as d:
                folder = pathlib.Path(d)
                for i in range(n):  # what JAX's cache leaves: an entry and its access-time file
                    (folder / f"old-{i}-cache").write_bytes(b"\0" * size)
                    (folder / f"old-{i}-atime").write_bytes(time.time_ns().to_bytes(8, "little"))
                row.append(per_write(make(d), args.writes, size))
        print(f"{n:>8} {row[0] * 1e3:>24.1f} ms {row[1] * 1e3:>9.2f} ms")


if __name__ == "__main__":
    main()
