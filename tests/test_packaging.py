"""Every package of the source tree is in pyproject.toml's package list (an editable install
finds an unlisted sub-package; a wheel would leave it out)."""
from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_every_package_is_listed():
    conf = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(conf["packages"])
    dirs = conf["package-dir"]
    found = set()
    for top, folder in dirs.items():
        if "." in top:
            continue
        root = REPO / folder
        for init in root.rglob("__init__.py"):
            rel = init.parent.relative_to(root)
            found.add(".".join([top, *rel.parts]))
    assert found - listed == set(), f"packages missing from pyproject.toml: {sorted(found - listed)}"
    for pkg in listed:
        assert pkg in dirs or pkg.split(".")[0] in dirs, pkg
