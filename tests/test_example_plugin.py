"""End-to-end discovery: install the example plugin package, select it from the CLI."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "avskit-example-belief"


def _avskit(*args):
    exe = shutil.which("avskit", path=os.path.dirname(sys.executable)) or "avskit"
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def installed_example():
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    try:
        import setuptools  # noqa: F401

        flags = ["--no-build-isolation"]
    except ImportError:
        flags = []
    subprocess.run(pip + ["install", "--no-deps", *flags, str(EXAMPLE)], check=True, capture_output=True)
    try:
        yield
    finally:
        subprocess.run(pip + ["uninstall", "-y", "avskit-example-belief"], capture_output=True)


def test_example_plugin_is_discovered_and_runs(installed_example):
    r = _avskit("plugins", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    mine = [x for x in rows if x["name"] == "nearby"]
    assert mine and mine[0]["distribution"] == "avskit-example-belief" and mine[0]["status"] == "ok"

    r = _avskit("search", "--belief", "nearby", "--scene", "easy", "--sims", "64", "--json", "--seed", "2")
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout.splitlines()[0])
    assert rec["method"] == "nearby+prob+prob" and rec["scene"] == "easy"
