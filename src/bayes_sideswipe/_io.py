"""Atomic file writes: nothing is ever half-written.

The text goes to a temporary file in the target's folder (same file system),
is flushed to disk, and replaces the target with :func:`os.replace`; on any
error the temporary file is removed and the old target is untouched.
"""

import os
import tempfile
from pathlib import Path


def write_text_atomic(path, text, *, newline="\n", mode=0o644):
    """Write ``text`` to ``path`` atomically; returns the path."""
    return write_atomic(path, lambda stream: stream.write(text), newline=newline, mode=mode)


def write_atomic(path, write, *, newline="\n", mode=0o644):
    """Call ``write(stream)`` on a temporary text file, then move it over ``path``.

    ``mode``: mkstemp creates 0600 files; shipped data files are world-readable.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline=newline) as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_figure_atomic(fig, path, **kwargs):
    """``fig.savefig`` to a temporary file beside ``path``, then :func:`os.replace`; returns the path."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, **kwargs)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
