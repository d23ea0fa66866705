"""PD's factorial: every combination of PD's additions, on tuning scenes — on demand, not a test.

Each cell is one setting of PD (``termination.*`` options) run with the PD presets
(default ``pomp-pd,pomp-be-pd``) on the same episodes as the reference method (default
``pomp``, run once: it has no PD). The axes (issue 29; docs/reproduction.md):

* likelihood: ``paper`` (the literal F1 rule; exit τ = c/k; the other axes do not apply)
  or ``derived`` (from the calibration);
* scores: ``false`` / ``true`` (weigh a detection by its score's likelihood ratio);
* repeats: ``independent`` (the plain product of views) / ``sticky`` / ``lookalike``;
* classes: ``pooled`` / ``class`` / ``shrunk`` (which calibration a class uses);
* deadline: ``0`` (none: failure at the move limit, as in the paper) / ``150``;
* exit: ``posterior`` (mass ≥ ``confidence``) / ``tau`` (the paper's c/k), at the plain
  cell only (``AT_BASE``: τ on a calibrated posterior is a first-detection exit).

The first level of each axis is the plain reading of the paper (docs/method.md §1).
Prints, as markdown: per cell and method N, SR ± SE, the paired SR difference against the
reference ± SE and the error shares; then each addition's main effect (the paired
difference between the cells that differ only in that axis, pooled over the other axes)
and the best cell per method. Records go to ``--out`` (``records.jsonl``, one line per
episode, with its cell), so an interrupted run resumes where it stopped.

    python benchmarks/pd_factorial.py --detector sim --out results/factorial-sim
    python benchmarks/pd_factorial.py --detector tdid --detector-opt verify=none --out results/factorial-tdid-none
    python benchmarks/pd_factorial.py --detector precomputed --detector-opt file=DIR --scenes ... --out ...
    python benchmarks/pd_factorial.py --table-only --out results/factorial-sim     # the table again
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from pathlib import Path

AXES: dict[str, tuple[str, ...]] = {
    "scores": ("false", "true"),
    "repeats": ("independent", "sticky", "lookalike"),
    "classes": ("pooled", "class", "shrunk"),
    "deadline": ("0", "150"),
    "exit": ("posterior", "tau"),
}
#: axes varied at the plain cell only, not crossed with the others (``exit=tau`` on a
#: calibrated posterior exits at almost any first detection: docs/method.md §1)
AT_BASE = ("exit",)
REFERENCE_CELL = "reference"


def cells(axes: dict[str, tuple[str, ...]] = AXES) -> list[dict[str, str]]:
    """Every setting of the factorial: the paper's rule (its own exit; each deadline level),
    every combination of the derived model's crossed axes, and each :data:`AT_BASE` level
    at the plain cell."""
    out = [{"model": "paper", "deadline": d} for d in axes.get("deadline", ("0",))]
    crossed = {k: v for k, v in axes.items() if k not in AT_BASE}
    base = {k: v[0] for k, v in axes.items()}
    out += [{"model": "derived", **base, **dict(zip(crossed, combo))} for combo in itertools.product(*crossed.values())]
    out += [{"model": "derived", **base, name: level} for name in AT_BASE if name in axes for level in axes[name][1:]]
    return out


def parse_axes(specs: list[str]) -> dict[str, tuple[str, ...]]:
    """``--axis NAME=V1,V2`` replaces an axis's levels; ``NAME=`` drops it (PD's default then)."""
    axes = dict(AXES)
    for spec in specs:
        name, _, values = spec.partition("=")
        levels = tuple(v for v in values.split(",") if v)
        if levels:
            axes[name] = levels
        else:
            axes.pop(name, None)
    return axes


def cell_id(cell: dict[str, str]) -> str:
    return ",".join(f"{k}={v}" for k, v in cell.items())


def _run_task(task):
    """One (cell, method, scene): its episodes' records (run in a worker process)."""
    cell, method, scene_name, detector, det_opts, seed, episodes = task
    from avskit.api import build_components, load_scene
    from avskit.episode.plan import episode_pairs
    from avskit.episode.runner import episode_seed, run_episode

    scene = _SCENES.get(scene_name) or _SCENES.setdefault(scene_name, load_scene(scene_name))
    opts = {"detector": dict(det_opts)}
    if cell is not None:
        opts["termination"] = dict(cell)
    _, comps = build_components(method, detector=detector, options=opts)
    out = []
    for tid, start in episode_pairs(scene, seed, episodes):
        rec = run_episode(scene, scene.targets[tid], start, comps, seed=episode_seed(seed, scene.name, tid, start),
                          method=method)
        d = rec.to_json()
        d["cell"] = REFERENCE_CELL if cell is None else cell_id(cell)
        out.append(d)
    return out


_SCENES: dict = {}


def read_records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def run(args) -> list[dict]:
    import multiprocessing as mp

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "records.jsonl"
    have = {(r["cell"], r["method"], r["scene"]) for r in read_records(path)}
    det_opts = tuple(tuple(o.split("=", 1)) for o in args.detector_opt)
    scenes = [s for s in args.scenes.split(",") if s]
    methods = [m for m in args.methods.split(",") if m]
    tasks = [(None, args.reference, s, args.detector, det_opts, args.seed, args.episodes) for s in scenes]
    tasks += [(c, m, s, args.detector, det_opts, args.seed, args.episodes)
              for c in cells(args.axes) for m in methods for s in scenes]
    todo = [t for t in tasks if (REFERENCE_CELL if t[0] is None else cell_id(t[0]), t[1], t[2]) not in have]
    print(f"{len(tasks)} (cell, method, scene) tasks, {len(tasks) - len(todo)} done before, {len(todo)} to run",
          file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool, path.open("a") as f:
        for i, recs in enumerate(pool.imap_unordered(_run_task, todo), 1):
            f.write("".join(json.dumps(r, separators=(",", ":")) + "\n" for r in recs))
            f.flush()
            if i % 10 == 0 or i == len(todo):
                print(f"  {i}/{len(todo)} tasks, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return read_records(path)


def _sr_se(xs: list[float]) -> tuple[float, float]:
    n = len(xs)
    m = sum(xs) / n
    return m, math.sqrt(m * (1 - m) / n) if n > 1 else float("nan")


def table(records: list[dict], reference: str, axes: dict[str, tuple[str, ...]] = AXES) -> str:
    """The factorial's markdown: every cell, the main effects, the best cell per method."""
    from avskit.results.paired import paired_difference

    succ: dict[tuple[str, str], dict[tuple, float]] = {}
    errs: dict[tuple[str, str], dict[str, int]] = {}
    for r in records:
        key = (r["cell"], r["method"])
        succ.setdefault(key, {})[(r["scene"], r["target"], r["start"])] = float(bool(r["success"]))
        e = errs.setdefault(key, {"localisation": 0, "docking": 0, "other": 0})
        if r["error_type"] in e:
            e[r["error_type"]] += 1
    ref = succ.get((REFERENCE_CELL, reference), {})
    ref_sr = sum(ref.values()) / max(len(ref), 1)
    lines = [f"Reference {reference}: N {len(ref)}, SR {ref_sr:.3f}", "",
             "| cell | method | N | SR ± SE | Δ SR vs " + reference + " ± SE | loc % | dock % | other % |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    best: dict[str, tuple[float, int, str]] = {}
    for (cell, method), xs in sorted(succ.items()):
        if cell == REFERENCE_CELL:
            continue
        n, _, _, diff, se, _, _ = paired_difference(xs, ref)
        sr, sr_se = _sr_se(list(xs.values()))
        e = errs[(cell, method)]
        lines.append(f"| {cell} | {method} | {len(xs)} | {sr:.3f} ± {sr_se:.3f} | {diff:+.3f} ± {se:.3f} | "
                     + " | ".join(f"{100 * e[k] / len(xs):.1f}" for k in ("localisation", "docking", "other")) + " |")
        additions = sum(f"{a}={lv[0]}" not in cell.split(",") for a, lv in axes.items())
        if len(xs) >= len(ref) and (sr, -additions) > best.get(method, (-1.0, 0, ""))[:2]:  # a tie goes to the plainer cell
            best[method] = (sr, -additions, cell)
    lines += ["", main_effects(succ, axes), ""]
    for method, (sr, _, cell) in sorted(best.items()):
        n, _, _, diff, se, _, _ = paired_difference(succ[(cell, method)], ref)
        lines.append(f"Best cell for {method}: {cell} — SR {sr:.3f}, {diff:+.3f} ± {se:.3f} against {reference} "
                     "(chosen on these scenes: report it on others)")
    return "\n".join(lines)


def main_effects(succ: dict, axes: dict[str, tuple[str, ...]] = AXES) -> str:
    """Each axis level against the axis's first level, over the derived cells that differ
    only in that axis (episodes of all such pairs pooled), per method."""
    from avskit.results.paired import paired_difference

    rows = ["| addition | method | pairs of cells | Δ SR ± SE |", "| --- | --- | ---: | ---: |"]
    methods = sorted({m for _, m in succ})
    parsed = {cell: dict(kv.split("=", 1) for kv in cell.split(",")) for cell, _ in succ if cell != REFERENCE_CELL}
    for axis, levels in axes.items():
        for level in levels[1:]:
            for method in methods:
                xa, xb, pairs = {}, {}, 0
                for cell, c in parsed.items():
                    if c.get("model") != "derived" or c.get(axis) != levels[0] or (cell, method) not in succ:
                        continue
                    other = cell_id({**c, axis: level})
                    if (other, method) not in succ:
                        continue
                    pairs += 1
                    base = succ[(cell, method)]
                    for k, v in succ[(other, method)].items():
                        if k in base:
                            xa[(cell, k)], xb[(cell, k)] = v, base[k]
                if pairs:
                    n, _, _, diff, se, _, _ = paired_difference(xa, xb)
                    rows.append(f"| {axis}={level} (vs {levels[0]}) | {method} | {pairs} | {diff:+.3f} ± {se:.3f} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    from tune_pd import TUNING_SCENES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--detector", default="sim")
    ap.add_argument("--detector-opt", action="append", default=[], help="NAME=VALUE (repeatable)")
    ap.add_argument("--scenes", default=TUNING_SCENES)
    ap.add_argument("--methods", default="pomp-pd,pomp-be-pd")
    ap.add_argument("--reference", default="pomp")
    ap.add_argument("--episodes", type=int, default=6, help="episodes per scene (episode_pairs of the seed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-j", "--workers", type=int, default=2)
    ap.add_argument("--out", required=True, help="folder for records.jsonl and table.md (resumable)")
    ap.add_argument("--axis", action="append", default=[], metavar="NAME=V1,V2",
                    help="replace one axis's levels (the first is the base), or drop it with NAME= (repeatable)")
    ap.add_argument("--table-only", action="store_true", help="print the table of the records in --out")
    args = ap.parse_args(argv)
    args.axes = parse_axes(args.axis)
    records = read_records(Path(args.out) / "records.jsonl") if args.table_only else run(args)
    text = table(records, args.reference, args.axes)
    (Path(args.out) / "table.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    sys.exit(main())
