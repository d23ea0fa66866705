"""Atomic file writes: a result file is either the old one or the whole new one, never half."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic_write(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path``.

    Write the content to the yielded path inside the ``with`` block. The file gets the
    permissions a plain ``open`` would give (0666 less the umask; ``mkstemp`` makes it
    0600). On any error the temporary file is removed and the error propagates.
    ``suffix``: the temporary name's ending (``.npz`` keeps ``np.savez`` from adding one).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
