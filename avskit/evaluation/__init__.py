"""Benchmark evaluation: the AVDB episode list, executors and resumable JSONL output.

An evaluation is a list of independent episodes (method × scene × target × start pose,
the AVDB protocol). Each episode's seed is :func:`avskit.episode.episode_seed` of
(global seed, scene, target, start), so a result does not depend on which worker ran it,
in which order, or on which backend:

* ``workers == 1``: in this process;
* local process pool (``spawn``, ``concurrent.futures``): components built once per
  worker in the initializer, scenes shipped once per worker (pickled once here), results
  consumed as they complete; a dead worker stops the run with an error, never a hang;
* Ray (``ray_address``): the same worker code in one Ray actor per worker; the scenes go
  to the object store once and each actor fetches them once.

Both give each worker whole scenes (:class:`.executors.SceneQueues`; a worker that runs
out takes episodes from the end of the longest queue), so that per-process detector state
(``tdid``'s frame features) is computed once per frame and worker.

Output directory::

    episodes.jsonl   one line per finished episode (EpisodeRecord.to_json(); no timing)
    run.json         effective configuration (components, options, scenes, seeds,
                     versions, command line) and per-invocation wall time / episodes/s
    summary.md/.csv  tables (avskit.results); figures with ``plots`` (avskit.plots)

The package, one job per module:

* :mod:`.config`: :class:`EvalConfig` and the run fingerprint stored in run.json;
* :mod:`.plan`: scene groups, plugin modules, method recipes, the episode list;
* :mod:`.store`: ``episodes.jsonl`` / ``run.json`` reading, repair and writing;
* :mod:`.executors`: the workers, the local process pool and Ray;
* :mod:`.progress`: the progress bar;
* :mod:`.signals`: Ctrl-C held back while results are finalised, kept from starting workers;
* :mod:`.policies`: policies written against :mod:`avskit.gym` as rows (``--policy``);
* :mod:`.run`: :func:`run_eval`, which ties them together.

Everything is re-exported here: ``from avskit.evaluation import run_eval`` etc.
"""
from __future__ import annotations

from .config import EvalConfig, _fingerprint_conflicts, _providers, _versions, config_id, config_ids
from .executors import (THREAD_ENV, EpisodeFailed, WorkerCrashed, _init_pool_worker, _init_ray_worker,
                        _PoolRun, _RayRun, _results_inprocess, _run_task, _scene_blobs, _Worker)
from .plan import (BENCHMARK_SCENES, DIFFICULTIES, MethodPlan, Task, _accepts, _difficulty_from_name,
                   _plugin_paths, _register_plugins, _synthetic_benchmark, episode_list, plan_methods,
                   resolve_scene_names)
from .progress import _progress
from .run import EvalInterrupted, EvalResult, run_eval
from .signals import interrupts_deferred
from .store import (EPISODES_FILE, OUTPUT_FILES, RUN_FILE, EpisodesFile, JsonlWriter, ResultsError, _json_default,
                    _write_json_atomic, check_record, check_writable, load_run_info, prepare_output, read_episodes, read_jsonl,
                    record_key, record_line, repair_episodes, writer_lock)

__all__ = [
    "BENCHMARK_SCENES", "DIFFICULTIES", "EPISODES_FILE", "OUTPUT_FILES", "RUN_FILE", "THREAD_ENV",
    "EpisodeFailed", "EvalConfig", "EvalInterrupted", "EvalResult", "JsonlWriter", "MethodPlan", "Task",
    "WorkerCrashed", "episode_list", "plan_methods", "prepare_output", "read_jsonl", "record_key",
    "record_line", "resolve_scene_names", "run_eval",
    "EpisodesFile", "ResultsError", "check_record", "config_id", "config_ids", "interrupts_deferred",
    "check_writable", "load_run_info", "read_episodes", "repair_episodes", "writer_lock",
]
