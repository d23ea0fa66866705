"""Milliseconds per rendered frame of the synthetic ray caster, v1 world against the camera world.

    python benchmarks/render_speed.py                       # medium-5, 320×180 and 1920×1080
    python benchmarks/render_speed.py --scene hard --seed 3 --poses 12 --full-poses 3

For each world it generates the same apartment (difficulty, seed), takes ``--poses`` of its
agent poses spread over the scene, renders one frame first (numba compiles or loads its
kernels), then times :func:`avskit_scenes.synthetic.render.render` (BGR + depth + ids) at each
size and prints the median ms per frame, with the machine's core count and numba's thread
count: compare figures from one machine only. A later step renders 16,000 poses at
1920×1080 in ≤ 60 min on 2 cores, i.e. ≤ 225 ms per frame.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np


def frame_ms(layout, poses, size) -> float:
    from avskit.scene import AVD_CAMERA
    from avskit_scenes.synthetic.render import render

    render(layout, AVD_CAMERA, poses[0], size)  # compile / load the kernels
    times = []
    for pose in poses:
        t0 = time.perf_counter()
        render(layout, AVD_CAMERA, pose, size)
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="medium", choices=("easy", "medium", "hard"))
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--poses", type=int, default=12, help="poses timed at 320×180")
    ap.add_argument("--full-poses", type=int, default=3, help="poses timed at 1920×1080")
    args = ap.parse_args(argv)
    import numba

    from avskit_scenes.synthetic.generator import generate_layout, params_for
    from avskit_scenes.synthetic.pose_lattice import agent_poses

    print(f"{os.cpu_count()} cores, numba {numba.get_num_threads()} threads; {args.scene}-{args.seed}")
    print(f"{'world':8s} {'320x180 ms':>11s} {'1920x1080 ms':>13s} {'16k poses @1080p (min)':>23s}")
    for world in ("v1", "camera"):
        p = params_for(args.scene, world=world)
        lay = generate_layout(p, np.random.default_rng(args.seed), args.seed)
        _, poses, _ = agent_poses(lay, p)
        pick = poses[np.linspace(0, len(poses) - 1, max(args.poses, args.full_poses)).astype(int)]
        small = frame_ms(lay, pick[:args.poses], (320, 180))
        full = frame_ms(lay, pick[:args.full_poses], (1920, 1080))
        print(f"{world:8s} {small:11.1f} {full:13.1f} {full * 16000 / 60000:23.1f}")


if __name__ == "__main__":
    main()
