"""avskit: Active Visual Search with POMCP (POMP-BE-PD and its ablations).

Public API: :func:`load_scene`, :func:`create_component`, :func:`build_components`, :func:`run_episode`,
:func:`summarise`; the data model in :mod:`avskit.scene`; the plugin interfaces in
:mod:`avskit.interfaces` and :mod:`avskit.hookspecs`.
"""
from __future__ import annotations

__version__ = "0.1.0"

from avskit.api import build_components, create_component, load_scene
from avskit.run.episode import Components, EpisodeRecord, episode_seed, run_episode
from avskit.results.metrics import summarise

__all__ = ["__version__", "load_scene", "create_component", "build_components", "run_episode", "summarise",
           "Components", "EpisodeRecord", "episode_seed"]
