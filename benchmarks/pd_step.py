"""What one PD step costs, per preset — on demand, not a test.

Feeds the same observations (a ``sim`` detector's, along a random walk) to the
termination rule of each PD preset and times ``update()``: the likelihood, the product
and the exit test of one real step. Prints µs per step and preset.

    python benchmarks/pd_step.py                              # syn_medium_1, 300 steps
    python benchmarks/pd_step.py --scene hard --steps 500 --presets pomp-pd,pomp-be-pd

To compare two versions of avskit, run it under each with the same arguments, one after
the other (``--repeat`` runs alternate, so both see the same machine load when the two
commands are interleaved by a shell loop).
"""
from __future__ import annotations

import argparse
import time

PRESETS = "pomp-pd,pomp-be-pd,pomp-da-pd"


def observations(scene, target, steps: int, seed: int):
    """A random walk's observations of ``target`` by ``sim`` (detector, observation list)."""
    import numpy as np

    from avskit.api import create_component
    from avskit.episode.runner import EpisodeEnv

    det = create_component("detector", "sim")
    det.reset(scene, target, np.random.default_rng(seed))
    start = int(target.starts[0]) if len(target.starts) else 0
    env = EpisodeEnv(scene, target, start, det, max_moves=steps + 1)
    rng = np.random.default_rng(seed)
    obs = [env.observe()]
    for _ in range(steps):
        moves = np.flatnonzero(scene.next_pose[env.pose] >= 0)
        env.step(int(rng.choice(moves)))
        obs.append(env.observe())
    return det, obs


def time_preset(name: str, scene, target, det, obs, repeat: int) -> float:
    """Best of ``repeat`` runs: µs per ``update()`` of the preset's termination rule."""
    from avskit.api import build_components

    _, comps = build_components(name, detector="sim")
    best = float("inf")
    for _ in range(repeat):
        comps.termination.reset(scene, target, det)
        t = time.perf_counter()
        for o in obs:
            comps.termination.update(o)
        best = min(best, (time.perf_counter() - t) / len(obs))
    return best * 1e6


def main() -> None:
    from avskit.api import load_scene

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="syn_medium_1")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--presets", default=PRESETS)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    scene = load_scene(a.scene)
    target = scene.targets[sorted(scene.targets)[0]]
    det, obs = observations(scene, target, a.steps, a.seed)
    print(f"{a.scene}: k = {scene.k}, {len(obs)} observations, {sum(o.detected for o in obs)} with a detection")
    for name in (p for p in a.presets.split(",") if p):
        print(f"{name:>20}: {time_preset(name, scene, target, det, obs, a.repeat):8.1f} µs per step")


if __name__ == "__main__":
    main()
