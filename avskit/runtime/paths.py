"""Where avskit keeps per-user caches."""
from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    """The per-user avskit cache folder: ``$AVSKIT_CACHE``, else ``$XDG_CACHE_HOME/avskit``,
    else ``~/.cache/avskit`` (the scene cache and the detection cache live under it)."""
    env = os.environ.get("AVSKIT_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "avskit"
