"""Interrupted runs lose nothing: Ctrl-C at the edges of a run (pool start-up, the last
episode, the report) and kill -9 at several points, then ``--resume``, end in the
uninterrupted result. Uses the fake components and scenes of :mod:`fakes`.
"""
from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import eval_runs as er
import fakes as fx

pytestmark = pytest.mark.usefixtures("fake_plugin")  # the fakes, registered for each test


# --------------------------------------------------------------------------- Ctrl-C at the edges
def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        pytest.skip("needs Linux /proc")


def _ctrl_c(proc, ready, after_s: float = 0.0) -> str:
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) ``after_s`` after
    ``ready()`` holds; the run's stderr. The group is killed if it outlives the test."""
    try:
        er.wait_for(ready, proc)
        time.sleep(after_s)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return err.decode().strip()


@pytest.mark.parametrize("after_s", [pytest.param(0.3, marks=pytest.mark.heavy), pytest.param(0.7, marks=pytest.mark.heavy),
                                     pytest.param(1.1, marks=pytest.mark.heavy)])
def test_sigint_during_pool_start_up(tmp_path, after_s):
    """Ctrl-C while the spawned workers still import (they printed KeyboardInterrupt tracebacks)."""
    out = tmp_path / "o"
    proc = er.spawn(out, "--detector-opt", "delay=0.01", "--workers", "2")
    err = _ctrl_c(proc, lambda: len(_children(proc.pid)) >= 2, after_s)  # once the pool's processes exist
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.splitlines()) == 1 and "interrupted" in err, err
    run = json.loads((out / "run.json").read_text())["runs"][-1]
    assert run["status"] == "interrupted"


def test_sigint_right_after_the_last_episode(tmp_path):
    out = tmp_path / "o"
    ep = out / "episodes.jsonl"
    total = 2 * 2 * 2
    proc = er.spawn(out, "--workers", "1", "--max-episodes", "2", "--plots")
    err = _ctrl_c(proc, lambda: er.count_lines(ep) >= total)  # while run.json is finalised or the report written
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err.splitlines()[-1], err
    assert "summary written" in err.splitlines()[-1], err
    run = json.loads((out / "run.json").read_text())["runs"][-1]
    assert run["status"] == "finished" and run["done"] == total
    assert "average over scenes" in (out / "summary.md").read_text()


def test_interrupt_once_raises_the_first_signal_and_holds_the_rest():
    from avskit.evaluation.signals import interrupt_once

    before = signal.getsignal(signal.SIGINT)
    with interrupt_once() as sigs:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs at the next bytecode; the sleep is cut short
        os.kill(os.getpid(), signal.SIGTERM)  # the clean-up that follows is not interrupted
        time.sleep(0.05)
        assert sigs.interrupted
    with interrupt_once() as sigs:
        sigs.hold()
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert sigs.interrupted
    assert signal.getsignal(signal.SIGINT) is before


@pytest.mark.parametrize("where", ["as the body ends", "in the finally"])
def test_sigint_after_the_last_episode_leaves_a_finished_run(tmp_path, monkeypatch, where):
    """The gap the subprocess test above hit once in CI: Ctrl-C after the last episode but
    before run.json's final entry was protected left the run "running"."""
    from avskit.evaluation import EvalInterrupted, run_eval
    from avskit.evaluation import run as run_module
    from avskit.evaluation import signals

    def interrupt():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)

    if where == "as the body ends":  # just before each hold(): where the old code's deferral began too late
        real_hold = signals.interrupt_once.hold
        monkeypatch.setattr(signals.interrupt_once, "hold", lambda self: (interrupt(), real_hold(self)))
    else:
        real_close = run_module.JsonlWriter.close
        monkeypatch.setattr(run_module.JsonlWriter, "close", lambda self: (interrupt(), real_close(self)))
    out = tmp_path / "o"
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(EvalInterrupted) as info:
        run_eval(fx.config(max_episodes=1), out, workers=1, progress=False)
    assert info.value.finished
    run = json.loads((out / "run.json").read_text())["runs"][-1]
    assert run["status"] == "finished" and run["done"] == len(fx.sorted_lines(out / "episodes.jsonl"))
    assert signal.getsignal(signal.SIGINT) is before


# --------------------------------------------------------------------------- kill / resume
@pytest.mark.heavy
def test_killed_at_several_points_resumes_to_the_uninterrupted_result(tmp_path):
    from avskit.evaluation import run_eval

    cfg = fx.config(scenes=er.SCENES.split(","), detector_options={"delay": "0.004"},
                    plugins=(fx.PLUGIN,))
    ref = tmp_path / "ref"
    run_eval(cfg, ref, workers=1, progress=False)
    full = fx.sorted_lines(ref / "episodes.jsonl")
    out = tmp_path / "killed"
    ep = out / "episodes.jsonl"
    for at in (2, len(full) // 2):
        proc = er.spawn(out, "--detector-opt", "delay=0.004", "--workers", "2", *(["--resume"] if ep.exists() else []))
        try:
            er.wait_for(lambda: er.count_lines(ep) >= at, proc)
            os.killpg(proc.pid, signal.SIGKILL)  # the parent and its workers, mid-episode
            proc.wait(10)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
        assert at <= er.count_lines(ep) < len(full)
    run = run_eval(cfg, out, workers=2, progress=False, resume=True)
    assert run.done + run.skipped == len(full)
    assert fx.sorted_lines(ep) == full
    statuses = [r["status"] for r in json.loads((out / "run.json").read_text())["runs"]]
    assert statuses == ["killed", "killed", "finished"]



def test_sigint_as_eval_returns_still_writes_the_summary(tmp_path, monkeypatch):
    """Ctrl-C after the run is finalised (while run_eval releases its lock): the narrow
    window in which the test above sometimes landed under load. Not "rerun with --resume"
    but the finished run's summary."""
    import avskit.evaluation as ev

    real = ev.run_eval

    def run_then_interrupted(*args, **kwargs):
        real(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(ev, "run_eval", run_then_interrupted)
    out = tmp_path / "o"
    res = CliRunner().invoke(fx.cli_app(), er.eval_args(out, "--workers", "1", "--max-episodes", "2"))
    assert res.exit_code == 130, res.output
    last = res.output.strip().splitlines()[-1]
    assert "Traceback" not in res.output and "interrupted after the last episode" in last and "summary written" in last
    assert "average over scenes" in (out / "summary.md").read_text()
