"""``avskit scenes generate`` and ``avskit scenes show``: added to the core's
``avskit scenes`` group through the ``register_commands`` hook (the core imports no
built-in plugin). A path to an AVD-format scene folder works wherever ``show`` asks for a
scene name. Imports stay light: the work happens inside the commands.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Optional

import typer

from avskit.cli.scenes import source
from avskit.errors import AvskitError, DatasetError


def register(cli: typer.Typer) -> None:
    """Add ``generate`` and ``show`` to ``avskit scenes``."""
    from avskit.cli import command_group

    group = command_group("scenes")
    group.command("generate")(generate)
    group.command("show")(show)


def resolve_scene(scene: str, dataset_root: Optional[Path] = None):
    """A Scene from a name (``avd`` under ``dataset_root`` first, then ``synthetic``) or a folder path."""
    p = Path(scene).expanduser()
    if (p / "annotations.json").exists():
        from avskit_scenes.avd.source import load_scene_folder

        return load_scene_folder(p)
    known: list[str] = []
    if dataset_root is not None:
        avd = source("avd", {"root": str(dataset_root)})
        if avd.has_scene(scene):
            return avd.load(scene)
        known += avd.scene_names()
    syn = source("synthetic")
    if syn.has_scene(scene):
        return syn.load(scene)
    known += [r["name"] for r in syn.list_scenes()]
    hint = "" if dataset_root is not None else " (AVD scenes need --dataset-root)"
    raise DatasetError(f"unknown scene {scene!r}; known scenes: {', '.join(known) or '(none)'}{hint}")


def _resolution(text: str, option: str = "--resolution") -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d{1,9})\s*[xX×]\s*(\d{1,9})\s*", text)
    if not m or not (0 < int(m.group(1)) <= 8192 and 0 < int(m.group(2)) <= 8192):
        raise AvskitError(f"{option} must be WIDTHxHEIGHT, each 1..8192, e.g. 320x180; got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _world_and_size(world: str, resolution: Optional[str], frame_size: Optional[str]):
    """(world, stored size or None for the world's default) of ``scenes generate``'s options."""
    from avskit_scenes.synthetic.layout import WORLDS

    if world not in WORLDS:
        raise AvskitError(f"unknown --world {world!r}; known: {', '.join(WORLDS)}")
    if resolution is not None and frame_size is not None:
        raise AvskitError("--resolution and --frame-size are the same option; give one")
    if frame_size is not None:
        return world, _resolution(frame_size, "--frame-size")
    return world, (_resolution(resolution) if resolution is not None else None)


def generate(
    difficulty: str = typer.Option("easy", "--difficulty", help="easy, medium or hard."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**31 - 1, help="Generator seed."),
    out: Path = typer.Option(..., "--out", help="Dataset root: the scene is written to OUT/NAME."),
    resolution: Optional[str] = typer.Option(None, "--resolution", help="Stored image size WxH (boxes are written in "
                                                                         "its pixels; default 320x180, 1920x1080 in "
                                                                         "the camera world)."),
    frame_size: Optional[str] = typer.Option(None, "--frame-size", help="The same as --resolution: the frames' "
                                                                        "size WxH."),
    world: str = typer.Option("v1", "--world", help="v1 (default: clean rendered boxes) or camera (the object "
                                                    "catalogue, look-alikes, ceiling lights, and every frame "
                                                    "through the camera model; docs/scenes.md)."),
    name: Optional[str] = typer.Option(None, "--name", help="Scene folder name Home_9NN_S (synthetic house numbers "
                                                            "900–999; default: the folder of this scene in OUT, else "
                                                            "the first free Home_9NN_1 from 920)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing scene folder."),
) -> None:
    """Generate a synthetic scene and write it as an AVD-format scene folder (a killed write resumes:
    run the same command again)."""
    world, size = _world_and_size(world, resolution, frame_size)
    if difficulty not in ("easy", "medium", "hard"):
        raise AvskitError(f"unknown difficulty {difficulty!r}; known: easy, medium, hard")
    from avskit_scenes.avd.names import AVD_FOLDER_RE, SYNTHETIC_HOUSES

    syn_name = f"{difficulty}-{seed}"
    root = Path(out).expanduser()
    if name is not None:
        m = AVD_FOLDER_RE.match(name)
        if m is None or m.group(1) != "Home" or int(m.group(2)) not in SYNTHETIC_HOUSES:
            raise AvskitError(f"--name must be Home_NNN_S with NNN in {SYNTHETIC_HOUSES.start}–"
                              f"{SYNTHETIC_HOUSES.stop - 1} (the official AVD loader finds a scene's folder from its "
                              f"image names; real AVD houses are 001–016 and 101–109), got {name!r}")
        scene_name = name
    else:
        scene_name = default_folder(root, syn_name)
    target = root / scene_name
    if target.exists() and not overwrite:
        raise AvskitError(f"{target} exists (use --overwrite to replace it)")
    from avskit.runtime.fileio import check_output

    check_output(target, folder=True)  # before generating
    import copy

    from avskit.runtime.progress import Progress

    # a shallow copy: the writer must not touch the source's memoised Scene
    scene = copy.copy(source("synthetic", {"world": world}).load(syn_name))
    from avskit_scenes.avd.writer import write_scene

    size = size if size is not None else (tuple(scene.meta["frame_size"]) if world != "v1" else (320, 180))
    with Progress("writing images", scene.n, unit="images/s") as prog:
        path = write_scene(scene, target, image_size=size, overwrite=overwrite, workers=2, progress=prog.report)
    typer.echo(f"wrote {path} ({syn_name}: {scene.n} images at {size[0]}x{size[1]}, {len(scene.targets)} targets"
               + (f", world {world})" if world != "v1" else ")"))


#: first house number ``scenes generate`` gives a scene (900–919 are the built-in scenes' numbers)
FIRST_GENERATED_HOUSE = 920


def default_folder(root: Path, scene_name: str) -> str:
    """The folder of synthetic scene ``scene_name`` under ``root``: the ``Home_9NN_S`` folder whose
    ``avskit_scene.json`` names it, else the first free ``Home_9NN_1`` from
    :data:`FIRST_GENERATED_HOUSE` (AvskitError when all are taken)."""
    import json

    from avskit_scenes.avd.files import META_FILE
    from avskit_scenes.avd.names import AVD_FOLDER_RE, SYNTHETIC_HOUSES, synthetic_folder_name

    taken = set()
    if root.is_dir():
        for d in sorted(root.iterdir()):
            if not AVD_FOLDER_RE.match(d.name):
                continue
            taken.add(d.name)
            try:
                if json.loads((d / META_FILE).read_text()).get("name") == scene_name:
                    return d.name
            except (OSError, ValueError, AttributeError):
                pass
    for house in range(FIRST_GENERATED_HOUSE, SYNTHETIC_HOUSES.stop):
        if synthetic_folder_name(house) not in taken:
            return synthetic_folder_name(house)
    raise AvskitError(f"{root}: every folder Home_{FIRST_GENERATED_HOUSE}_1 … Home_{SYNTHETIC_HOUSES.stop - 1}_1 is "
                      "taken; pass --name Home_9NN_S with a free scan digit S")


#: picture formats ``scenes show`` writes (matplotlib's, by file name)
IMAGE_SUFFIXES = (".png", ".pdf", ".svg")


def show(
    scene: str = typer.Argument(..., help="Scene name (synthetic or AVD with --dataset-root) or a scene folder."),
    out: Path = typer.Option(..., "--out", help="PNG to write."),
    dataset_root: Optional[Path] = typer.Option(None, "--dataset-root", help="AVD dataset root."),
    frame: Optional[str] = typer.Option(None, "--frame", help="Draw this frame (image name or pose index) instead of the map."),
    target: Optional[str] = typer.Option(None, "--target", help="Target (id or name) whose destinations are drawn."),
    start: Optional[int] = typer.Option(None, "--start", help="Start pose drawn with its heading."),
) -> None:
    """Draw the top-down map (like the paper's Fig. 4) or, with --frame, one RGB-D frame with GT boxes."""
    from avskit.runtime.fileio import check_output
    from avskit.runtime.progress import stage

    from avskit_scenes.pictures.show import draw_frame, draw_map

    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise AvskitError(f"--out {out}: the picture is written as PNG, PDF or SVG; give a name ending in "
                          + ", ".join(IMAGE_SUFFIXES))
    check_output(out)
    stage(f"loading scene {scene}")
    sc = resolve_scene(scene, dataset_root)
    if frame is not None:
        path = draw_frame(sc, frame, out)
    else:
        tid = sc.target(target).instance_id if target is not None else None
        path = draw_map(sc, out, start=start, target=tid)
    typer.echo(f"wrote {path}")
