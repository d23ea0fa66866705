"""``avskit detectors``: calibrate detectors (per-class precision/recall/F1) and train TDID.

Importing this module is light (Typer, rich); numpy, OpenCV and torch are imported by the
commands that need them.
"""
from __future__ import annotations

import json
import sys
import time
from typing import List, Optional

import typer

from ..errors import AvskitError

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_show_locals=False,
                  rich_markup_mode=None, help="Train and calibrate detectors.")


def _scene_names(scenes: List[str]) -> list[str]:
    names = [s.strip() for item in scenes for s in item.split(",") if s.strip()]
    if not names:
        raise AvskitError("no scene given: use --scenes NAME[,NAME...] (repeatable)")
    return names


def _load_scenes(names: list[str], dataset_root: Optional[str]):
    from ..api import load_scene

    return [load_scene(n, dataset_root) for n in names]


def _console():
    from rich.console import Console

    return Console(stderr=True)


@app.command()
def calibrate(
    detector: str = typer.Option(..., "--detector", "-d", help="Detector name (gt, sim, template, tdid, ...)."),
    option: List[str] = typer.Option([], "--option", "-o", "--detector-opt", help="Detector option NAME=VALUE (repeatable)."),
    scenes: List[str] = typer.Option(..., "--scenes", "-s", help="Scene names, comma-separated or repeated."),
    out: str = typer.Option(..., "--out", help="Calibration JSON to write (atomically)."),
    dataset_root: Optional[str] = typer.Option(None, help="AVD dataset root (for AVD scene names)."),
    max_frames: Optional[int] = typer.Option(None, min=1, help="Frames per (scene, target), drawn uniformly (default: all)."),
    seed: int = typer.Option(0, help="Seed of the frame sample and of the detector's episode rng."),
    iou: float = typer.Option(0.5, help="IoU for a true positive."),
    score_threshold: float = typer.Option(0.9, help="Score threshold (the paper's 0.9)."),
    json_out: bool = typer.Option(False, "--json", help="Also print the calibration JSON on stdout."),
) -> None:
    """Run a detector over scenes' frames, match its boxes to GT (IoU ≥ 0.5, score ≥ 0.9) per
    target class and write TP/FP/FN, precision, recall and F1 per class."""
    from ..calibration import calibrate as run_calibration, write_calibration
    from ..registry import get_registry, parse_option_pairs

    from ..fileio import check_output

    check_output(out)  # before hours of frames
    det = get_registry().create("detector", detector, parse_option_pairs(option))
    names = _scene_names(scenes)
    console = _console()
    console.print(f"loading {len(names)} scene(s) …")
    loaded = _load_scenes(names, dataset_root)
    total = sum((min(max_frames, s.n) if max_frames else s.n) * len(s.targets) for s in loaded)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    t0 = time.time()
    with Progress(TextColumn("[bold]frames"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TimeRemainingColumn(), console=console, disable=not console.is_terminal) as progress:
        task = progress.add_task("frames", total=total)
        data = run_calibration(det, loaded, max_frames=max_frames, seed=seed, iou_threshold=iou,
                               score_threshold=score_threshold, on_frame=lambda: progress.advance(task))
    data["max_frames"] = max_frames
    data["seed"] = seed
    data["seconds"] = round(time.time() - t0, 1)
    path = write_calibration(data, out)
    print_table(data, console)
    console.print(f"wrote {path}")
    if json_out:
        sys.stdout.write(json.dumps(data) + "\n")


def print_table(data: dict, console) -> None:
    """The calibration as a rich table (one row per class, then the mean and the pooled counts)."""
    from rich.table import Table

    t = Table(title=f"{data['detector']} at score ≥ {data['score_threshold']}, IoU ≥ {data['iou_threshold']}")
    for col in ("id", "class", "TP", "FP", "FN", "precision", "recall", "F1"):
        t.add_column(col, justify="left" if col == "class" else "right")
    for k, v in data["classes"].items():
        t.add_row(k, v["name"], str(v["tp"]), str(v["fp"]), str(v["fn"]), f"{v['precision']:.3f}",
                  f"{v['recall']:.3f}", f"{v['f1']:.3f}")
    m, p = data["mean"], data["pooled"]
    t.add_row("", "mean (classes)", "", "", "", f"{m['precision']:.3f}", f"{m['recall']:.3f}", f"{m['f1']:.3f}",
              end_section=False, style="bold")
    t.add_row("", "pooled", str(p["tp"]), str(p["fp"]), str(p["fn"]), f"{p['precision']:.3f}",
              f"{p['recall']:.3f}", f"{p['f1']:.3f}")
    console.print(t)


@app.command()
def train(
    detector: str = typer.Argument(..., help="Trainable detector: tdid."),
    scenes: List[str] = typer.Option(..., "--scenes", "-s", help="Training scenes (with frames), comma-separated or repeated."),
    out: str = typer.Option(..., "--out", help="Checkpoint to write (.pt)."),
    config: str = typer.Option("small", help="Network config: small (CPU) or full (VGG16-BN, as in the paper)."),
    epochs: float = typer.Option(5.0, min=0.01, help="Epochs (one = #positive samples / 0.6)."),
    batch: int = typer.Option(5, min=1, help="Batch size (the paper's 5)."),
    lr: Optional[float] = typer.Option(None, help="Learning rate (default: 1e-3 adam, 1e-4 sgd)."),
    optimizer: str = typer.Option("adam", help="adam (fast on CPU) or sgd (the paper's: momentum 0.9, wd 5e-4)."),
    seed: int = typer.Option(0, help="Seed."),
    max_minutes: Optional[float] = typer.Option(None, help="Stop training after this many minutes."),
    max_frames_per_scene: Optional[int] = typer.Option(None, help="Read at most this many frames per scene."),
    dataset_root: Optional[str] = typer.Option(None, help="AVD dataset root (for AVD scene names)."),
    init: Optional[str] = typer.Option(None, help="Start from this checkpoint (fine-tuning)."),
    threads: int = typer.Option(0, help="torch threads (0 = default)."),
    image_width: Optional[int] = typer.Option(None, help="Network input width (default: the config's; small 320, full 960)."),
    hard_negatives: int = typer.Option(0, min=0, help="Online hard-negative mining: add the CE of this many top-scoring non-target anchors per image (0 = off)."),
    hard_weight: float = typer.Option(1.0, min=0.0, help="Weight of the hard-negative term."),
    other_object_negatives: float = typer.Option(0.0, min=0.0, max=1.0, help="Fraction of negative samples that show another target (cropped around it) with this target's views."),
    other_weight: float = typer.Option(1.0, min=0.0, help="Weight of the CE of anchors on the other targets in the frame, as background (0 = off)."),
    target_size: Optional[int] = typer.Option(None, min=8, help="Side of the target views at the network's input (default: the config's; small 32, full 80)."),
) -> None:
    """Train a TDID network on scenes' frames and target views and save a checkpoint."""
    if detector != "tdid":
        raise AvskitError(f"only 'tdid' can be trained, got {detector!r}")
    from ..fileio import check_output

    check_output(out)  # before training
    from avskit_detectors.tdid import require_torch

    torch = require_torch()
    from avskit_detectors.tdid.core import fast_cpu_math, load_checkpoint, save_checkpoint

    fast_cpu_math(torch)
    if threads > 0:
        torch.set_num_threads(threads)
    from avskit_detectors.tdid.model import CONFIGS
    from avskit_detectors.tdid.train import train as run_training

    if config not in CONFIGS:
        raise AvskitError(f"unknown TDID config {config!r}; known: {', '.join(CONFIGS)}")
    console = _console()
    names = _scene_names(scenes)
    loaded = _load_scenes(names, dataset_root)
    model0 = load_checkpoint(init)[0] if init else None
    cfg = dict(CONFIGS[config]) if model0 is None else dict(model0.config)
    if image_width:
        cfg["image_width"] = int(image_width)
    if target_size:
        cfg["target_size"] = int(target_size)
    model, record = run_training(loaded, cfg, epochs=epochs, batch=batch,
                                 lr=lr, optimizer=optimizer, seed=seed, max_minutes=max_minutes,
                                 max_frames_per_scene=max_frames_per_scene, init=model0,
                                 hard_negatives=hard_negatives, hard_weight=hard_weight,
                                 other_object_negatives=other_object_negatives, other_weight=other_weight,
                                 log=lambda m: console.print(m, highlight=False))
    record["command"] = "avskit detectors train " + " ".join(sys.argv[sys.argv.index("train") + 1:]) \
        if "train" in sys.argv else ""
    record["init"] = init
    path = save_checkpoint(model, out, meta=record)
    console.print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB) after {record['train_seconds']:.0f}s of training")
