"""AVDB submissions of an evaluation: write a results folder's ``submission_<method>.json``
files and load the scenes a submission is scored on (AVD folders or built-in scenes)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable, Mapping

from avskit.api import load_scene
from avskit.errors import AvskitError, DatasetError
from avskit.formats.avdb import (SUBMISSION_PREFIX, AVDBScene, SubmissionError, avdb_scene_from, image_names,
                                 read_avd_json, read_avdb_scene, write_submissions)

def write_results_submissions(out_dir: str | Path, records: list[Mapping], run_info: Mapping | None = None) -> list[Path]:
    """The ``submission_<method>.json`` files of an eval results folder (``avskit eval`` /
    ``avskit report``): scene image names from the run's dataset root (``run.json``) or the
    built-in scenes. Submission files of methods no longer in ``records`` are removed, so the
    folder never mixes runs."""
    root = ((run_info or {}).get("config") or {}).get("dataset_root")
    written = write_submissions(out_dir, records, scene_image_names(root))
    for old in Path(out_dir).glob(f"{SUBMISSION_PREFIX}*.json"):
        if old not in written:
            old.unlink(missing_ok=True)
    return written


def scene_image_names(dataset_root: str | Path | None = None) -> Callable[[str], list[str]]:
    """``names_of(scene)`` for :func:`write_submissions`: a folder under ``dataset_root`` gives
    its sorted ``annotations.json`` keys (the AVD loader's pose order, read without building
    the scene), any other name the loaded scene's ``image_names``."""
    def names_of(scene: str) -> list[str]:
        if dataset_root is not None:
            ann = Path(dataset_root) / scene / "annotations.json"
            if ann.exists():
                data = read_avd_json(ann)
                if not isinstance(data, dict):
                    raise DatasetError(f"{ann}: expected an object keyed by image name")
                return sorted(data)
        return image_names(load_scene(scene, None))
    return names_of


def load_scenes_for_scoring(names: Iterable[str], dataset_root: str | Path | None) -> dict[str, AVDBScene]:
    """Scorer views of the named scenes: folders under ``dataset_root`` read as the official
    scorer reads them; other names (built-in scenes) loaded and converted."""
    out = {}
    for nm in names:
        d = Path(dataset_root) / nm if dataset_root is not None else None
        if d is not None and (d / "annotations.json").exists():
            out[nm] = read_avdb_scene(d)
            continue
        try:
            scene = load_scene(nm, None)
        except AvskitError as exc:
            where = f"under {dataset_root}" if dataset_root is not None else "(AVD scenes need --dataset-root)"
            raise SubmissionError(f"scene {nm!r} of the submission is not a scene folder {where} "
                                  f"nor a built-in scene: {exc}") from None
        out[nm] = avdb_scene_from(scene)
    return out
