"""What ``--map unknown`` costs per decision, beside ``--map known``, in one run — on demand, not a test.

Runs the same episodes (``episode_pairs`` of each scene, gt detector, POMP-BE-PD) with the
known map and with the map built online, and times every real decision: the step from
one ``plan`` call to the next, i.e. the move, the map update and view rebuild (unknown),
the detector, PD, the belief (with the replay after a rebuild) and the planner's search.
``plan`` alone is timed too. Prints per-step means and the unknown / known ratio. The
modes alternate episode by episode; the share explored's denominator (the cells known after
every frame of a scene: an evaluation metric, once per scene) is computed before the clock
starts.

    python benchmarks/unknown_map_cost.py                       # 3 benchmark scenes × 10 episodes
    python benchmarks/unknown_map_cost.py --scenes syn_hard_3 --episodes 20 --json
"""
from __future__ import annotations

import argparse
import json
import time


def timed_planner(planner, log: list):
    """Wrap ``planner.plan`` so that each call's duration is appended to ``log``."""
    inner = planner.plan

    def plan(*args):
        t = time.perf_counter()
        try:
            return inner(*args)
        finally:
            log.append(time.perf_counter() - t)

    planner.plan = plan
    return planner


def run(scenes: list[str], episodes: int, seed: int, method: str, modes=("known", "unknown")) -> list[dict]:
    """Every episode once per map mode, the modes alternated episode by episode (so that a
    change in the machine's load falls on both alike); one row per mode."""
    from avskit.api import build_components, load_scene
    from avskit.episode.mapping import full_map_cells
    from avskit.episode.plan import episode_pairs
    from avskit.episode.runner import episode_seed, run_episode

    rows = {}
    for mode in modes:
        _, comps = build_components(method, detector="gt")
        log: list[float] = []
        timed_planner(comps.planner, log)
        rows[mode] = {"comps": comps, "plan_log": log, "wall": 0.0, "moves": 0, "decisions": 0, "ok": 0, "n": 0}
    for name in scenes:
        sc = load_scene(name)
        sc.meta["map_cells"] = full_map_cells(sc)  # the share explored's denominator: a metric, not a decision
        for tid, s in episode_pairs(sc, seed, episodes):
            for mode in modes:
                r = rows[mode]
                t = time.perf_counter()
                rec = run_episode(sc, sc.targets[tid], s, r["comps"], seed=episode_seed(seed, sc.name, tid, s),
                                  method=method, map_mode=mode)
                r["wall"] += time.perf_counter() - t
                r["moves"] += len(rec.actions)
                r["decisions"] += rec.exploration_length
                r["ok"] += int(rec.success)
                r["n"] += 1
    out = []
    for mode, r in rows.items():
        out.append({"mode": mode, "episodes": r["n"], "success": r["ok"], "moves": r["moves"],
                    "decisions": r["decisions"], "wall_s": round(r["wall"], 3),
                    "ms_per_move": round(1000 * r["wall"] / max(r["moves"], 1), 3),
                    "ms_per_decision": round(1000 * r["wall"] / max(r["decisions"], 1), 3),
                    "ms_per_plan": round(1000 * sum(r["plan_log"]) / max(len(r["plan_log"]), 1), 3)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="syn_easy_1,syn_medium_2,syn_hard_3")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per scene")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--method", default="pomp-be-pd")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    scenes = [s for s in a.scenes.split(",") if s]
    run(scenes[:1], 1, a.seed, a.method)  # warm up: numba kernels compiled or loaded
    rows = run(scenes, a.episodes, a.seed, a.method)
    ratio = rows[1]["ms_per_move"] / max(rows[0]["ms_per_move"], 1e-9)
    per_decision = rows[1]["ms_per_decision"] / max(rows[0]["ms_per_decision"], 1e-9)
    plan_ratio = rows[1]["ms_per_plan"] / max(rows[0]["ms_per_plan"], 1e-9)
    if a.json:
        for r in rows:
            print(json.dumps(r))
        print(json.dumps({"ratio_per_move": round(ratio, 2), "ratio_per_decision": round(per_decision, 2),
                          "ratio_plan_only": round(plan_ratio, 2)}))
        return
    for r in rows:
        print(f"{r['mode']:>8}: {r['episodes']} episodes, {r['success']} found, {r['moves']} moves, "
              f"{r['ms_per_move']:.2f} ms per move, {r['ms_per_decision']:.2f} ms per decision (episode time / "
              f"exploration moves), plan() {r['ms_per_plan']:.2f} ms")
    print(f"unknown / known: {ratio:.2f}x per move (everything), {per_decision:.2f}x per decision, "
          f"{plan_ratio:.2f}x for plan() alone")


if __name__ == "__main__":
    main()
