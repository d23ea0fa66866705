"""The probe list (issue 34): bad inputs across the commands, as a tester would try them.

Every probe is one command line (built from a small table) and what it must do: exit 2 —
or the documented code — with one ``error:`` line that says what was wrong (a few words it
must contain), no traceback, and no result file half-written or left behind. A surface
added later gets its rows here, probed the same way.

The inputs: the built-in synthetic scene ``easy``, detection and calibration files written
per probe, and for the AVD reader one small generated AVD folder (a 228-pose scene at
32×18 pixels, a few seconds, once per module) that each probe copies and spoils.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Callable

import pytest
from typer.testing import CliRunner

import fakes

SCENE = "easy"
BIG = "1" + "0" * 400  # 10^400: overflows a float, under Python's 4,300-digit limit
HUGE = "1" + "0" * 5000  # over Python's int-parsing limit


def invoke(*args, env: dict | None = None):
    return CliRunner().invoke(fakes.cli_app(), [str(a) for a in args], env=env)


def one_error_line(res, says: tuple[str, ...] = (), code: int = 2) -> str:
    """The probe's contract: exit ``code``, one ``error:`` line holding every word of
    ``says``, no traceback."""
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output and "avskit bug" not in res.output, res.output
    errors = [ln for ln in res.output.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, res.output
    for word in says:
        assert word in errors[0], res.output
    return errors[0]


# --------------------------------------------------------------------------- inputs
@pytest.fixture(scope="module")
def easy():
    from avskit.api import load_scene

    return load_scene(SCENE)


def _valid_rows(scene) -> dict:
    t = min(scene.targets)
    return {"scene": SCENE, "detections": {scene.image_names[1]: [[1, 1, 5, 5, 0.9, t]]}}


def _detections(kind: str, scene, tmp: Path) -> Path:
    """A detections file (or path) spoilt in one way."""
    t = min(scene.targets)
    name = scene.image_names[1]
    f = tmp / "dets.json"
    if kind == "box 10^400":
        f.write_text('{"scene": "easy", "detections": {"%s": [[1, 1, %s, 5, 0.9, %d]]}}' % (name, BIG, t))
    elif kind == "map point 10^400":
        f.write_text('{"scene": "easy", "detections": {"%s": [[1, 1, 5, 5, 0.9, %d, %s, 1]]}}' % (name, t, BIG))
    elif kind == "integer of 5000 digits":
        f.write_text('{"scene": "easy", "detections": {"%s": [[1, 1, 5, 5, 0.9, %s]]}}' % (name, HUGE))
    elif kind == "COCO width 10^400":
        f.write_text(json.dumps({"scene": "easy", "images": [{"id": 1, "file_name": name, "width": 0}],
                                 "detections": [{"image_id": 1, "category_id": t, "bbox": [1, 1, 4, 4],
                                                 "score": 0.9}]}).replace('"width": 0', f'"width": {BIG}'))
    elif kind == "duplicate COCO image id":
        f.write_text(json.dumps({"scene": "easy", "images": [{"id": 1, "file_name": name},
                                                             {"id": 1, "file_name": scene.image_names[2]}],
                                 "detections": [{"image_id": 1, "category_id": t, "bbox": [1, 1, 4, 4],
                                                 "score": 0.9}]}))
    elif kind == "duplicate key":
        f.write_text('{"scene": "easy", "detections": {"%s": [], "%s": [[1, 1, 5, 5, 0.9, %d]]}}' % (name, name, t))
    elif kind == "symlink loop":
        f = tmp / "loop.json"
        os.symlink(f, f)
    elif kind == "fifo":
        f = tmp / "fifo.json"
        os.mkfifo(f)
    elif kind == "device":
        f = Path("/dev/zero")
    elif kind == "calibration missing":
        f.write_text(json.dumps(dict(_valid_rows(scene), calibration="gone.calibration.json")))
    elif kind == "not UTF-8":
        f.write_bytes(b'{"scene": "easy", "detections": {"\xff\xfe": []}}')
    else:
        raise KeyError(kind)
    return f


#: (spoilt detections file, words of the error line)
DETECTION_PROBES = [
    ("box 10^400", ("dets.json", "401 digits")),
    ("map point 10^400", ("dets.json", "401 digits")),
    ("integer of 5000 digits", ("dets.json", "digits")),
    ("COCO width 10^400", ("dets.json", "401 digits")),
    ("duplicate COCO image id", ("dets.json", "image id 1 appears twice")),
    ("duplicate key", ("dets.json", "appears twice")),
    ("symlink loop", ("loop.json", "loop of symbolic links")),
    ("fifo", ("fifo.json", "not a regular file")),
    ("device", ("/dev/zero", "not a regular file")),
    ("not UTF-8", ("dets.json", "not a text")),
]


@pytest.mark.parametrize("kind,says", DETECTION_PROBES, ids=[k for k, _ in DETECTION_PROBES])
def test_a_bad_detections_file_is_one_line_in_calibrate(tmp_path, easy, kind, says):
    f = _detections(kind, easy, tmp_path)
    out = tmp_path / "c.json"
    res = invoke("detectors", "calibrate", "--detector", "precomputed", "--detector-opt", f"file={f}",
                 "--scenes", SCENE, "--out", out, "--max-frames", "5")
    one_error_line(res, says)
    assert not out.exists()


def test_a_calibration_the_file_names_must_exist(tmp_path, easy):
    """Before: PD fell back to a generic model without a word."""
    f = _detections("calibration missing", easy, tmp_path)
    res = invoke("search", "--detector", "precomputed", "--detector-opt", f"file={f}", "--episodes", "1",
                 "--sims", "8")
    one_error_line(res, ("gone.calibration.json", "does not exist"))


def test_a_bom_is_read_not_called_malformed(tmp_path, easy):
    from avskit_detectors.precomputed import read_detections_file

    f = tmp_path / "bom.json"
    f.write_bytes(b"\xef\xbb\xbf" + json.dumps(_valid_rows(easy)).encode())
    assert read_detections_file(f).n_detections == 1


def test_an_input_over_the_size_limit_is_refused_unread(tmp_path, monkeypatch, easy):
    from avskit.runtime import fileio

    f = tmp_path / "dets.json"
    f.write_text(json.dumps(_valid_rows(easy)))
    monkeypatch.setattr(fileio, "MAX_INPUT_BYTES", 10)
    res = invoke("detectors", "calibrate", "--detector", "precomputed", "--detector-opt", f"file={f}",
                 "--scenes", SCENE, "--out", tmp_path / "c.json", "--max-frames", "5")
    one_error_line(res, ("dets.json", "too large", "AVSKIT_MAX_INPUT_BYTES"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any folder")
def test_an_unreadable_detections_folder_says_so(tmp_path):
    d = tmp_path / "dets"
    d.mkdir()
    (d / "easy.json").write_text("{}")
    d.chmod(0)
    try:
        res = invoke("search", "--detector", "precomputed", "--detector-opt", f"file={d}", "--episodes", "1")
    finally:
        d.chmod(0o755)
    one_error_line(res, ("cannot list",))


# --------------------------------------------------------------------------- calibration, score
CALIBRATION_PROBES = [
    ("integer 10^400", '{"classes": {"1": {"f1": %s}}}' % BIG, ("cal.json", "401 digits")),
    ("duplicate key", '{"classes": {}, "classes": {}}', ("cal.json", "appears twice")),
    ("not UTF-8", b"\xff\xfe{}", ("cal.json", "not a text")),
]


@pytest.mark.parametrize("kind,content,says", CALIBRATION_PROBES, ids=[k for k, _, _ in CALIBRATION_PROBES])
def test_a_bad_calibration_file_is_one_line(tmp_path, kind, content, says):
    f = tmp_path / "cal.json"
    f.write_bytes(content if isinstance(content, bytes) else content.encode())
    one_error_line(invoke("search", "--calibration", f, "--episodes", "1", "--sims", "8"), says)


SUBMISSION_PROBES = [
    ("action 10^400", '{"easy": {"1": {"000000.jpg": [%s]}}}' % BIG, ("sub.json", "401 digits")),
    ("5000 digits", '{"easy": {"1": {"000000.jpg": [%s]}}}' % HUGE, ("sub.json", "digits")),
    ("duplicate key", '{"easy": {}, "easy": {}}', ("sub.json", "appears twice")),
]


@pytest.mark.parametrize("kind,content,says", SUBMISSION_PROBES, ids=[k for k, _, _ in SUBMISSION_PROBES])
def test_a_bad_submission_is_one_line_in_score(tmp_path, kind, content, says):
    f = tmp_path / "sub.json"
    f.write_text(content)
    one_error_line(invoke("score", f), says)


# --------------------------------------------------------------------------- export
def test_export_into_a_file_or_a_held_folder(tmp_path):
    from avskit.formats.records import writer_lock

    f = tmp_path / "file"
    f.write_text("x")
    one_error_line(invoke("detectors", "export", "--detector", "gt", "--scenes", SCENE, "--out", f),
                   ("not a folder",))
    held = tmp_path / "held"
    with writer_lock(held, ["avskit", "detectors", "export", "first"], what="avskit detectors export"):
        one_error_line(invoke("detectors", "export", "--detector", "gt", "--scenes", SCENE, "--out", held),
                       ("being written by another avskit detectors export", "first"))


# --------------------------------------------------------------------------- search / eval / viz options
@pytest.mark.parametrize("args,says", [
    (["search", "-o", "planner.max_nodes=268435456"], ("max_nodes", "memory_gb")),
    (["search", "-o", "termination.confidence=0"], ("confidence", "> 0")),
    (["viz", "--scene", "easy", "--target", "1", "--fps", "0", "--out", "{out}"], ("--fps",)),
    (["viz", "--scene", "easy", "--target", "1", "--fps", "-5", "--out", "{out}"], ("--fps",)),
    (["viz", "--scene", "easy", "--target", "1", "--fps", "nan", "--out", "{out}"], ("--fps",)),
    (["search", "--seed", BIG, "--episodes", "1"], ("--seed",)),
    (["search", "--max-moves", BIG, "--episodes", "1"], ("--max-moves",)),
    (["eval", "--seed", BIG, "--max-episodes", "1", "--out", "{out}"], ("--seed",)),
    (["detectors", "export", "--detector", "gt", "--scenes", SCENE, "--out", "{out}", "--chunk", BIG], ("--chunk",)),
    (["scenes", "generate", "--out", "{out}", "--resolution", "99999999999x99999999999"], ("--resolution",)),
    (["scenes", "generate", "--out", "{out}", "--seed", BIG], ("--seed",)),
    (["scenes", "generate", "--out", "{out}", "--world", "kamera"], ("--world", "kamera", "v1, camera")),
    (["search", "--calibration", "/dev/zero", "--episodes", "1"], ("/dev/zero", "not a regular file")),
    (["score", "/dev/zero"], ("/dev/zero", "not a regular file")),
    (["search", "--episodes", BIG], ("--episodes",)),
    (["detectors", "calibrate", "--detector", "gt", "--scenes", SCENE, "--out", "{out}/c.json", "--iou", "nan"],
     ("--iou",)),
    (["detectors", "calibrate", "--detector", "gt", "--scenes", SCENE, "--out", "{out}/c.json",
      "--score-threshold", "2"], ("--score-threshold",)),
], ids=["max_nodes", "confidence 0", "fps 0", "fps -5", "fps nan", "search seed 10^400", "max-moves 10^400",
        "eval seed 10^400", "export chunk 10^400", "generate resolution", "generate seed 10^400", "generate world",
        "calibration /dev/zero", "score /dev/zero", "episodes 10^400", "calibrate iou nan",
        "calibrate score threshold 2"])
def test_option_probes(tmp_path, args, says):
    out = tmp_path / "viz"
    args = [a.replace("{out}", str(out)) for a in args]
    one_error_line(invoke(*args), says)
    assert not out.exists() or not any(out.iterdir())


def test_resume_with_overwrite(tmp_path):
    one_error_line(invoke("eval", "--out", tmp_path / "e", "--resume", "--overwrite", "--max-episodes", "1"),
                   ("cannot be used together",))


# --------------------------------------------------------------------------- report
@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("results") / "e"
    res = invoke("eval", "--scenes", SCENE, "--methods", "pomp", "--max-episodes", "2", "-o", "planner.n_sims=8",
                 "--out", out, "-j", "1", "--no-progress")
    assert res.exit_code == 0, res.output
    return out


@pytest.mark.parametrize("field,value", [("actions", None), ("actions", "abc"), ("poses", "abc"),
                                         ("shortest_path_length", -3), ("path_length", -1),
                                         ("path_length", 10 ** 400), ("shortest_path_length", 10 ** 400)])
def test_report_skips_a_malformed_record_with_a_word(tmp_path, results, field, value):
    """Before: a traceback (actions null), or a negative SPL / a string of poses taken."""
    out = tmp_path / "e"
    shutil.copytree(results, out)
    lines = (out / "episodes.jsonl").read_text().splitlines()
    rec = json.loads(lines[0])
    rec[field] = value
    (out / "episodes.jsonl").write_text(json.dumps(rec) + "\n" + lines[1] + "\n")
    res = invoke("report", out)
    assert res.exit_code == 0 and "Traceback" not in res.output, res.output
    assert f"'{field}'" in res.output and "skipped" in res.output


# --------------------------------------------------------------------------- AVD folders
@pytest.fixture(scope="module")
def avd_root(tmp_path_factory) -> Path:
    from avskit_scenes.avd.writer import write_scene
    from avskit_scenes.synthetic.generator import generate_scene, params_for

    small = dict(room_w=(2.8, 3.0), room_h=(2.8, 3.0), small_w=(2.4, 2.6), n_objects=5, max_positions=20,
                 room_cols=(1, 1))
    for seed in range(7, 17):
        scene = generate_scene("probe_easy", "easy", seed, params_for("easy", **small))
        if scene.targets:
            break
    root = tmp_path_factory.mktemp("avd")
    write_scene(scene, root / "Home_931_1", image_size=(32, 18))
    return root


def _spoil_annotations_box(sd: Path) -> None:
    text = (sd / "annotations.json").read_text()
    data = json.loads(text)
    img = next(k for k, v in data.items() if v["bounding_boxes"])
    data[img]["bounding_boxes"][0][2] = 7777777
    (sd / "annotations.json").write_text(json.dumps(data).replace("7777777", BIG))


def _truncate_first_jpeg(sd: Path) -> None:
    first = sorted((sd / "jpg_rgb").iterdir())[0]
    first.write_bytes(first.read_bytes()[:200])


AVD_PROBES: list[tuple[str, Callable[[Path], None], tuple[str, ...]]] = [
    ("annotations box 10^400", _spoil_annotations_box, ("annotations.json", "401 digits")),
    ("cameras.txt not UTF-8", lambda sd: (sd / "cameras.txt").write_bytes(b"# \xff\xfe\n1 PINHOLE 1920 1080\n"),
     ("cameras.txt", "not a text")),
    ("cameras.txt huge width", lambda sd: (sd / "cameras.txt").write_text(
        "1 PINHOLE 99999999999999999999 1080 1070 1069 960 540\n"), ("cameras.txt", "image size")),
    ("no annotations.json", lambda sd: (sd / "annotations.json").unlink(), ("annotations.json", "Home_931_1")),
    ("truncated JPEG", _truncate_first_jpeg, ("not a complete JPEG",)),
    ("annotations.json a fifo", lambda sd: ((sd / "annotations.json").unlink(), os.mkfifo(sd / "annotations.json")),
     ("annotations.json", "not a regular file")),
    ("image_structs.mat a fifo", lambda sd: ((sd / "image_structs.mat").unlink(), os.mkfifo(sd / "image_structs.mat")),
     ("image_structs.mat", "not a regular file")),
    ("annotations box 1.5", lambda sd: _set_first_box(sd, [1.5, 2, 3, 4, 5, 0]), ("annotations.json", "integers")),
    ("annotations box -100", lambda sd: _set_first_box(sd, [-100, 2, 3, 4, 5, 0]), ("annotations.json", "integers")),
    ("mount_height 'x'", lambda sd: _set_meta(sd, mount_height="x"), ("avskit_scene.json", "mount_height")),
    ("object_locations a list", lambda sd: (sd / "AVDB" / "object_locations.json").write_text("[1]"),
     ("object_locations.json", "expected an object")),
    ("instances_for_AOS.txt not UTF-8", lambda sd: (sd / "AVDB" / "instances_for_AOS.txt").write_bytes(b"\xff\n"),
     ("instances_for_AOS.txt", "not a text")),
]


def _set_first_box(sd: Path, box: list) -> None:
    data = json.loads((sd / "annotations.json").read_text())
    next(v for v in data.values() if v["bounding_boxes"])["bounding_boxes"][0] = box
    (sd / "annotations.json").write_text(json.dumps(data))


def _set_meta(sd: Path, **values) -> None:
    meta = json.loads((sd / "avskit_scene.json").read_text())
    meta.update(values)
    (sd / "avskit_scene.json").write_text(json.dumps(meta))


@pytest.mark.parametrize("kind,spoil,says", AVD_PROBES, ids=[k for k, _, _ in AVD_PROBES])
def test_a_spoilt_avd_folder_is_one_line(tmp_path, avd_root, kind, spoil, says):
    root = tmp_path / "root"
    shutil.copytree(avd_root, root)
    spoil(root / "Home_931_1")
    res = invoke("search", "--dataset-root", root, "--scene", "Home_931_1", "--episodes", "1", "--sims", "8",
                 env={"AVSKIT_CACHE": str(tmp_path / "cache")})
    line = one_error_line(res, says)
    assert "libjpeg" not in res.output and "Premature end" not in res.output, line


# --------------------------------------------------------------------------- the Gymnasium env
@pytest.mark.parametrize("kw,says", [
    ({"max_moves": "abc"}, "max_moves"), ({"eval_seed": "x"}, "eval_seed"), ({"max_moves": 1.5}, "must be int"),
    ({"target_view_size": 0}, "target_view_size must be ≥"), ({"max_detections": -1}, "max_detections must be ≥"),
    ({"detector_options": "x"}, "options must be a dict"), ({"scene": 123}, "scene must be"),
    ({"observations": 5}, "observations must be a list"),
], ids=["max_moves abc", "eval_seed x", "max_moves 1.5", "view size 0", "max_detections -1", "detector options x",
        "scene 123", "observations 5"])
def test_gym_arguments_are_checked_as_options(kw, says):
    pytest.importorskip("gymnasium")
    from avskit.errors import OptionError
    from avskit.gym import AVSEnv

    kw = {"scene": SCENE, "observations": ["pose"], **kw}
    with pytest.raises(OptionError, match=".*") as err:
        AVSEnv(**kw)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_gym_reset_options_must_be_a_dict():
    pytest.importorskip("gymnasium")
    from avskit.errors import OptionError
    from avskit.gym import AVSEnv

    env = AVSEnv(SCENE, observations=["pose"])
    with pytest.raises(OptionError, match="reset options must be a dict"):
        env.reset(options="x")


# --------------------------------------------------------------------------- Ctrl-C
def test_ctrl_c_while_parsing_is_interrupted_130(monkeypatch):
    from avskit.cli.root import AvskitGroup

    def interrupted(self, ctx, args):
        raise KeyboardInterrupt

    monkeypatch.setattr(AvskitGroup, "parse_args", interrupted)
    res = invoke("search", "--episodes", "1")
    assert res.exit_code == 130 and "interrupted" in res.output and "Traceback" not in res.output, res.output


def test_ctrl_c_while_the_commands_are_built_is_interrupted_130(monkeypatch, capsys):
    import avskit.cli.root as root
    from avskit import cli

    class Boom:
        def __call__(self, *a, **k):
            raise KeyboardInterrupt

    monkeypatch.setattr(root, "app", Boom())
    with pytest.raises(SystemExit) as ex:
        cli.main()
    assert ex.value.code == 130 and "interrupted" in capsys.readouterr().err


@pytest.mark.parametrize("text", ['{"plan": "x"}', '{"config_ids": 5}', '{"config": []}', "[1]"],
                         ids=["plan a string", "config_ids a number", "config a list", "a list"])
def test_a_damaged_run_json_is_no_traceback_in_report_or_resume(tmp_path, results, text):
    """A run.json that is not what eval writes is set aside as damaged (report warns, --resume
    rebuilds it from the records), never a traceback (before: 'plan' or 'config_ids' of
    another type were)."""
    out = tmp_path / "e"
    shutil.copytree(results, out)
    (out / "run.json").write_text(text)
    for args in (["report", out], ["eval", "--scenes", SCENE, "--methods", "pomp", "--max-episodes", "2",
                                   "-o", "planner.n_sims=8", "--out", out, "-j", "1", "--no-progress", "--resume"]):
        res = invoke(*args)
        assert res.exit_code == 0 and "Traceback" not in res.output, res.output
