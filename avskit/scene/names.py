"""Scene names: the benchmark scenes by difficulty and the difficulty a name implies.

:func:`avskit.api.resolve_scene_names` expands ``--scenes`` (groups included) with them.
"""
from __future__ import annotations

DIFFICULTIES = ("easy", "medium", "hard")
#: the benchmark scenes per difficulty: synthetic (default) and the paper's AVD scans
#: (with ``--dataset-root``; paper §5, Table 3).
BENCHMARK_SCENES: dict[str, dict[str, tuple[str, ...]]] = {
    "synthetic": {
        "easy": ("syn_easy_1", "syn_easy_2"),
        "medium": ("syn_medium_1", "syn_medium_2", "syn_medium_3"),
        "hard": ("syn_hard_1", "syn_hard_2", "syn_hard_3"),
    },
    "avd": {
        "easy": ("Home_005_2", "Home_015_1"),
        "medium": ("Home_001_2", "Home_014_2", "Home_016_1"),
        "hard": ("Home_003_2", "Home_004_2", "Home_013_1"),
    },
}


def difficulty_from_name(name: str) -> str | None:
    """``easy``/``medium``/``hard`` for a benchmark scene or a name containing one, else None."""
    for table in BENCHMARK_SCENES.values():
        for d, names in table.items():
            if name in names:
                return d
    low = name.lower()
    for d in DIFFICULTIES:
        if d in low:
            return d
    return None
