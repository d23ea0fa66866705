"""How much a stored synthetic frame looks like a camera's, per world — on demand, not a test.

For a generated scene (its layout and poses; both worlds share them), every world's frames
are made as they are stored (``v1``: the render encoded as the AVD writer's JPEG-92 and
decoded; ``camera``: the camera model, docs/scenes.md "The camera model") at 320×180 and at
1920×1080, and it prints per world and size: the stored width, the median flat-region
residual in grey levels (:func:`avskit_scenes.synthetic.camera_world.flat_residual`: 8×8
blocks whose clean render is flat, the std of stored − clean grey about the block's mean) and
the milliseconds per frame for rendering + camera model (+ JPEG encode and decode).

    python benchmarks/world_noise.py                        # easy-3, 6 poses
    python benchmarks/world_noise.py --scene medium-2 --poses 10 --json

The camera world's goal: frames stored ≥ 1280 px wide with a median residual ≥ 0.5.
Timings are of this machine at the time (the renderer's numba threads share its cores).
"""
from __future__ import annotations

import argparse
import json
import time

SIZES = ((320, 180), (1920, 1080))
#: the size each world stores by default (GenParams.frame_size / the camera world's)
DEFAULT_SIZE = {"v1": (320, 180), "camera": (1920, 1080)}


def stored_frame(world: str, layout, camera, pose, index: int, size):
    """(stored BGR as read back, clean render BGR) of one pose."""
    from avskit_scenes.synthetic.camera_model import decode_jpeg, encode_jpeg
    from avskit_scenes.synthetic.camera_world import camera_frame
    from avskit_scenes.synthetic.render import render

    if world == "camera":
        jpeg, _, _ = camera_frame(layout, camera, pose, index, size)
        return decode_jpeg(jpeg), None
    clean = render(layout, camera, pose, size)[0]
    return decode_jpeg(encode_jpeg(clean, 92)), clean


def measure(scene, poses: list[int]) -> list[dict]:
    """One row per (world, size): stored width, median residual over the poses, ms per frame."""
    import numpy as np

    from avskit_scenes.synthetic.camera_world import WORLDS, flat_residual
    from avskit_scenes.synthetic.render import render

    layout, camera = scene.meta["layout"], scene.camera
    stored_frame("camera", layout, camera, scene.poses[0], 0, (64, 36))  # compile / load the kernels
    rows = []
    for world in WORLDS:
        for size in SIZES:
            res, mean, ms = [], [], []
            for i in poses:
                t0 = time.perf_counter()
                img, clean = stored_frame(world, layout, camera, scene.poses[i], i, size)
                ms.append((time.perf_counter() - t0) * 1e3)
                clean = clean if clean is not None else render(layout, camera, scene.poses[i], size)[0]
                res.append(flat_residual(img, clean))
                mean.append(flat_residual(img, clean, how="mean"))
            rows.append({"world": world, "size": f"{size[0]}x{size[1]}", "stored_width": int(img.shape[1]),
                         "default_size": tuple(size) == DEFAULT_SIZE[world],
                         "median_flat_residual": float(np.nanmedian(res)), "mean_flat_residual": float(np.nanmean(mean)),
                         "ms_per_frame": float(np.median(ms))})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="easy-3", help="a synthetic scene name (default easy-3)")
    ap.add_argument("--poses", type=int, default=6, help="poses measured, spread over the scene (default 6)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args(argv)
    from avskit_scenes.synthetic.source import generate

    scene = generate(args.scene)
    poses = sorted({int(round(k * (scene.n - 1) / max(args.poses - 1, 1))) for k in range(args.poses)})
    rows = measure(scene, poses)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"{args.scene}: {len(poses)} poses; residual = std of stored - clean grey in flat 8x8 blocks "
          "(median over blocks; mean beside it)")
    print(f"{'world':8} {'size':>10} {'stored w':>9} {'residual':>9} {'mean':>6} {'ms/frame':>9}")
    for r in rows:
        mark = "  (the world's default)" if r["default_size"] else ""
        print(f"{r['world']:8} {r['size']:>10} {r['stored_width']:>9} {r['median_flat_residual']:>9.2f} "
              f"{r['mean_flat_residual']:>6.2f} "
              f"{r['ms_per_frame']:>9.0f}{mark}")
    cam = next(r for r in rows if r["world"] == "camera" and r["default_size"])
    ok = cam["stored_width"] >= 1280 and cam["median_flat_residual"] >= 0.5
    print(f"camera world goal (stored >= 1280 px wide, residual >= 0.5): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
