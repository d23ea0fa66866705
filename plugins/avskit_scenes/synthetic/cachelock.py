"""The synthetic cache's per-scene generation lock and the clean-up of killed generations' temporaries.

Used by :mod:`avskit_scenes.synthetic.source` when a benchmark (or family) scene is generated
into its AVD cache folder.
"""
from __future__ import annotations

from pathlib import Path


def _generation_lock(folder: Path, name: str):
    """The per-scene lock (``filelock``) under which a cache entry is generated or replaced."""
    from filelock import FileLock

    folder.mkdir(parents=True, exist_ok=True)
    return FileLock(str(folder / f".{name}.lock"))


def _clean_if_idle(folder: Path, name: str) -> None:
    """Remove stale temporaries of ``name`` now, unless a generation of it holds the lock."""
    from filelock import Timeout

    if not folder.is_dir() or not any(folder.glob(f".{name}.tmp-*")):
        return
    lock = _generation_lock(folder, name)
    try:
        with lock.acquire(timeout=0):
            _remove_stale_temporaries(folder, name)
    except (Timeout, OSError):
        pass


#: a temporary generation folder untouched this long is from a killed run (seconds)
STALE_TMP_S = 30.0


def _remove_stale_temporaries(folder: Path, name: str) -> list[Path]:
    """Remove ``.NAME.tmp-*`` folders that killed generations left in ``folder``.

    Called with the generation lock held, so no generator of this version is writing one;
    a folder that still changed in the last :data:`STALE_TMP_S` seconds is left alone (a
    generator that does not take the lock, such as another avskit version's, may be writing it).
    """
    import shutil
    import time

    removed = []
    for tmp in folder.glob(f".{name}.tmp-*"):
        try:
            newest = max([tmp.stat().st_mtime] + [p.stat().st_mtime for p in tmp.iterdir() if p.is_dir()])
        except OSError:
            continue
        if time.time() - newest >= STALE_TMP_S:
            shutil.rmtree(tmp, ignore_errors=True)
            removed.append(tmp)
    return removed
