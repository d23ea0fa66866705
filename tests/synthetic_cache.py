"""A tiny benchmark-style synthetic scene generated into a private cache, shared by the
scene tests that need a benchmark entry (its family, the cache's hygiene)."""
from __future__ import annotations

import os
from contextlib import contextmanager

#: generator settings of a benchmark entry small enough to generate in a test
TINY = dict(difficulty="easy", seed=5, number=950, k_paper=10, expect=(None, None, None),
            params=dict(room_w=(2.8, 3.0), room_h=(2.8, 3.0), n_objects=5, max_positions=20,
                        low_per_room=(1, 2), tall_per_room=(1, 1), low_area=0.0))


@contextmanager
def tiny_benchmark(name: str, cache_dir):
    """``name`` registered as a benchmark scene with :data:`TINY`'s settings, and
    ``AVSKIT_CACHE`` set to ``cache_dir``, for the duration of the block."""
    from avskit_scenes.synthetic import source as synthetic
    from avskit_scenes.synthetic.source import SyntheticSource

    old = os.environ.get("AVSKIT_CACHE")
    os.environ["AVSKIT_CACHE"] = str(cache_dir)
    synthetic.BENCHMARK[name] = TINY
    SyntheticSource._memo.clear()
    try:
        yield
    finally:
        synthetic.BENCHMARK.pop(name, None)
        SyntheticSource._memo.clear()
        if old is None:
            os.environ.pop("AVSKIT_CACHE", None)
        else:
            os.environ["AVSKIT_CACHE"] = old
