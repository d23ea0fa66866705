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


def check_output(path: str | Path, folder: bool = False) -> None:
    """Refuse, before any work, an output that cannot be written (one-line AvskitError).

    ``path`` is the file (or, with ``folder``, the folder) a command will create. Checks
    that it is not in the way (a folder where a file goes, or the reverse), that its
    nearest existing ancestor is a folder, and that a file can really be created there
    (a probe file, created and removed: permission bits alone miss a read-only file
    system, ``/sys``, or root's exemptions).
    """
    from avskit.errors import AvskitError

    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            raise AvskitError(f"output {path} exists and is not a folder")
        if not folder and path.is_dir():
            raise AvskitError(f"output {path} is a folder, not a file")
        if not folder and not os.access(path, os.W_OK):
            raise AvskitError(f"cannot write {path}: permission denied")
    base = path if (folder and path.is_dir()) else path.parent
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise AvskitError(f"cannot write {path}: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".avskit-write-test-", dir=base)
    except OSError as exc:
        raise AvskitError(f"cannot write {path}: {exc.strerror or exc} ({base})") from None
    os.close(fd)
    os.unlink(probe)


def read_json(path: str | Path, what: str = "file", error: type = None):
    """The JSON content of a text file, or one line naming it: ``error`` (default
    :class:`avskit.errors.DatasetError`) with "<what> not found: PATH", "<what> PATH is
    a directory", "is not a text (JSON) file", "malformed JSON at line L column C", or
    the OS error."""
    import json

    from avskit.errors import DatasetError

    error = error or DatasetError
    path = Path(path)
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise error(f"{what} not found: {path}") from None
    except IsADirectoryError:
        raise error(f"{what} {path} is a directory") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise error(f"{what} {path} is not a text (JSON) file") from None
    except json.JSONDecodeError as exc:
        raise error(f"{what} {path}: malformed JSON at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise error(f"{what} {path}: nested too deeply to be read") from None


def to_jsonable(value):
    """``value`` as plain JSON data: numbers, strings, None, lists and string-keyed dicts as
    they are (recursively), numpy scalars and arrays as numbers and lists, anything else as
    its ``str``."""
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    if isinstance(value, (list, tuple)):
        return [to_jsonable(x) for x in value]
    if isinstance(value, dict):
        return {str(k): to_jsonable(x) for k, x in value.items()}
    try:
        return json_default(value)
    except TypeError:
        return str(value)


def json_default(o):
    """``json.dumps(default=...)`` for numpy scalars and arrays; TypeError for anything else."""
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
