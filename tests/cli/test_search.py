"""The CLI in-process (typer's CliRunner): search, plugins, errors."""
import json

from typer.testing import CliRunner

from avskit.cli import app
from fakes import EchoBelief, make_plugin

runner = CliRunner()


def test_help_is_light():
    import subprocess
    import sys

    code = ("import sys; from typer.testing import CliRunner; from avskit.cli import app; "
            "r = CliRunner().invoke(app, ['--help']); assert r.exit_code == 0; "
            "print('numba' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False False"


def test_unknown_belief_is_one_line_and_exit_2():
    r = runner.invoke(app, ["search", "--belief", "nosuch"])
    assert r.exit_code == 2
    lines = [l for l in r.output.strip().splitlines() if l]
    assert len(lines) == 1
    assert lines[0].startswith("error: unknown belief 'nosuch'") and "explore" in lines[0]


def test_unknown_method_and_bad_option():
    r = runner.invoke(app, ["search", "--method", "pomp-xx"])
    assert r.exit_code == 2 and "unknown method" in r.output
    r = runner.invoke(app, ["search", "--planner-opt", "n_sims"])
    assert r.exit_code == 2 and "NAME=VALUE" in r.output


def test_search_json_is_deterministic(tiny_source):
    args = ["search", "--scene", "tiny", "--planner", "random", "--episodes", "3", "--seed", "4", "--json"]
    r1 = runner.invoke(app, args)
    r2 = runner.invoke(app, args)
    assert r1.exit_code == 0, r1.output
    lines = [json.loads(l) for l in r1.stdout.strip().splitlines() if l.startswith("{")]
    assert len(lines) == 3
    for k in ("scene", "target", "start", "method", "success", "path_length", "shortest_path_length",
              "exit_reason", "error_type"):
        assert k in lines[0]
    assert lines[0]["method"] == "explore+prob+prob+random"
    assert r1.stdout == r2.stdout


def test_third_party_component_selectable_from_cli(tiny_source, registry_plugin):
    registry_plugin(make_plugin(EchoBelief), "echo-plugin")
    r = runner.invoke(app, ["search", "--scene", "tiny", "--belief", "echo-test", "--planner", "random",
                            "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout.splitlines()[0])["method"].startswith("echo-test+")


def test_plugins_table_lists_kinds():
    r = runner.invoke(app, ["plugins", "--json"])
    assert r.exit_code == 0
    rows = json.loads(r.stdout)
    names = {(x["kind"], x["name"]) for x in rows if x["status"] == "ok"}
    assert ("belief", "explore") in names and ("planner", "pomcp") in names
