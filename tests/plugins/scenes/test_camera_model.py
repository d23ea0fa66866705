"""The camera world (docs/scenes.md "The camera model"): the camera model's noise and depth, one
seed per (scene, pose), in-memory frames equal to written ones, the v1 world unchanged,
resumable writes, cache keys and the CLI's options."""
from __future__ import annotations

import hashlib
import json
import math

import cv2
import numpy as np
import pytest

from avskit.scene import AVD_CAMERA, GridMap, Scene, Target
from avskit_scenes.synthetic.layout import Layout
from tiny_layout import tiny_layout

#: checksums of the v1 world's frames, computed on main before the camera world existed
V1_RENDER = "a82e9a240453ba5613991cd87163ee8fb2ec97daffefca34ba5c92c0173d8b2a"
V1_FRAMES = "47e3ac2a52ec2a532b432766c8e60a07f521a22a3f6fe00d825d95dc4985d143"
V1_WRITTEN = "d69d42bf2e5cd276c6d825d10573b0a9b5d19017cfca8d4d3df6b13aec61a02b"
def dark_wardrobe_layout() -> Layout:
    """:func:`tiny_layout` with a dark wardrobe (depth holes on dark surfaces)."""
    return tiny_layout(wardrobe=(.03, .03, .04))


def tiny_scene(frames=None, world: str = "v1") -> Scene:
    """2×2 positions 0.5 m apart, 12 headings; a one-cell map; one target."""
    lay = dark_wardrobe_layout()
    P = [(1.5, 1.0), (2.0, 1.0), (1.5, 1.5), (2.0, 1.5)]
    poses = np.array([[x, y, math.radians(30 * h)] for (x, y) in P for h in range(12)])
    n = len(poses)
    nxt = np.full((n, 4), -1, np.int32)
    for p in range(len(P)):
        for h in range(12):
            nxt[p * 12 + h, 2] = p * 12 + (h - 1) % 12
            nxt[p * 12 + h, 3] = p * 12 + (h + 1) % 12
    grid = GridMap(np.ones((15, 20), np.uint8), (0.0, 0.0), 0.2)
    locs = np.array([[3.3, 1.3]])
    L = np.ones((n, 1), bool)
    boxes = [np.zeros((0, 6), np.int64) for _ in range(n)]
    t = Target(5, "coca_cola_glass_bottle", 0, np.array([3.3, 1.3, 0.85]), np.array([0.12, 0.12, 0.2]),
               np.array([0], np.int64), np.array([6], np.int64))
    return Scene(name="tiny", poses=poses, next_pose=nxt, grid=grid, locations=locs, L=L, camera=AVD_CAMERA,
                 targets={5: t}, gt_boxes=boxes, difficulty="easy", source="test", frames=frames,
                 meta={"layout": lay, "world": world})


def _sha(*arrays) -> str:
    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()


def _written_hash(sd, k: int = 12) -> str:
    h = hashlib.sha256()
    for sub in ("jpg_rgb", "high_res_depth"):
        for p in sorted((sd / sub).iterdir())[:k]:
            h.update(p.read_bytes())
    return h.hexdigest()


# --------------------------------------------------------------------------- the v1 world
def test_v1_world_is_byte_identical_to_before(tmp_path):
    from avskit_scenes.avd.writer import write_scene
    from avskit_scenes.synthetic.frames import SyntheticFrames
    from avskit_scenes.synthetic.render import render

    s = tiny_scene()
    assert _sha(*render(s.meta["layout"], AVD_CAMERA, s.poses[3], (160, 90))) == V1_RENDER
    f = SyntheticFrames(s.meta["layout"], AVD_CAMERA, s.poses, (64, 36))
    assert _sha(f.bgr(7), f.depth(7)) == V1_FRAMES
    del s.meta["world"]  # a scene of before: no world at all
    sd = write_scene(s, tmp_path / "tiny", image_size=(64, 36))
    assert _written_hash(sd) == V1_WRITTEN
    assert "world" not in json.loads((sd / "avskit_scene.json").read_text())
    s.meta["world"] = "v1"
    assert _written_hash(write_scene(s, tmp_path / "tiny2", image_size=(64, 36))) == V1_WRITTEN


def test_world_parameter_defaults():
    from avskit_scenes.synthetic.generator import params_for
    from avskit_scenes.synthetic.params import GenParams

    assert GenParams().world == "v1" and params_for("easy").frame_size == (320, 180)
    assert params_for("easy", world="camera").frame_size == (1920, 1080)
    assert params_for("easy", world="camera", frame_size=(64, 36)).frame_size == (64, 36)
    with pytest.raises(ValueError, match="unknown world"):
        params_for("easy", world="dslr")


def test_cache_keys_keep_worlds_apart():
    from avskit_scenes.synthetic.source import code_key, scene_key, scene_spec

    spec = json.dumps(scene_spec("easy-3"), sort_keys=True, default=str)
    v1 = f"{code_key()}-{hashlib.sha256(spec.encode()).hexdigest()[:8]}"
    assert scene_key("easy-3") == scene_key("easy-3", "v1") == v1  # the v1 key's form is unchanged
    from avskit_scenes.synthetic.camera_world import world_key

    cam = scene_key("easy-3", "camera")  # the world in the settings' hash, the camera model's sources after it
    assert cam != v1 and cam.startswith(code_key() + "-") and cam.endswith(world_key("camera"))


# --------------------------------------------------------------------------- the camera model
def _camera_pose_frame(s, i, size=(320, 180)):
    from avskit_scenes.synthetic.camera_world import camera_frame

    return camera_frame(s.meta["layout"], AVD_CAMERA, s.poses[i], i, size)


def test_deterministic_per_scene_and_pose():
    from avskit_scenes.synthetic.camera_world import frame_seed

    s = tiny_scene(world="camera")
    a, b = _camera_pose_frame(s, 5), _camera_pose_frame(s, 5)
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    lay = s.meta["layout"]
    assert len({frame_seed(lay, i) for i in range(48)}) == 48
    other = dark_wardrobe_layout()
    other.seed = 1
    assert frame_seed(other, 5) != frame_seed(lay, 5)


def test_flat_regions_carry_noise_that_v1_has_not():
    from avskit_scenes.synthetic.camera_model import decode_jpeg, encode_jpeg
    from avskit_scenes.synthetic.camera_world import flat_residual
    from avskit_scenes.synthetic.render import render

    s = tiny_scene(world="camera")
    cam, v1 = [], []
    for i in (0, 9, 14):
        clean = render(s.meta["layout"], AVD_CAMERA, s.poses[i], (320, 180))[0]
        cam.append(flat_residual(decode_jpeg(_camera_pose_frame(s, i)[0]), clean))
        v1.append(flat_residual(decode_jpeg(encode_jpeg(clean, 92)), clean))
    assert min(cam) >= 0.5, cam
    assert max(v1) < 0.5, v1  # the measure can tell the worlds apart


def test_depth_noise_grows_with_distance():
    from avskit_scenes.synthetic.camera_depth import kinect_depth
    from avskit_scenes.synthetic.camera_model import CameraParams

    p = CameraParams()
    sd = {}
    for z in (1000, 2000, 4000):
        d = np.full((120, 160), z, np.uint16)
        out = kinect_depth(d, np.full(d.shape, 0.5, np.float32), None, p, np.random.default_rng(0))
        assert (out > 0).all()
        sd[z] = float(out.astype(float).std())
    assert 1.0 < sd[1000] < 2.5 and 7.0 < sd[4000] < 14.0, sd
    assert sd[1000] < sd[2000] < sd[4000]


def test_depth_holes_at_edges_dark_and_range():
    from avskit_scenes.synthetic.camera_depth import kinect_depth
    from avskit_scenes.synthetic.camera_model import CameraParams

    p = CameraParams()
    d = np.full((60, 80), 1500, np.uint16)
    d[:, 40:] = 3000
    lum = np.full(d.shape, 0.5, np.float32)
    out = kinect_depth(d, lum, None, p, np.random.default_rng(1), depth_px=3.0)
    assert (out[:, 38:42] == 0).all(), "a hole band along the depth step"
    assert (out[:, :30] > 0).all() and (out[:, 50:] > 0).all(), "no holes away from it"
    lum[:30, :30] = 0.0  # black
    out = kinect_depth(d, lum, None, p, np.random.default_rng(1), depth_px=3.0)
    assert (out[:30, :30] == 0).all() and (out[30:, :30] > 0).all()
    near = kinect_depth(np.full((10, 10), 300, np.uint16), np.full((10, 10), 0.5, np.float32), None, p,
                        np.random.default_rng(0))
    assert (near == 0).all(), "nearer than Kinect v2's 0.5 m: no return"


def test_scene_depth_has_holes_at_object_edges():
    from avskit_scenes.synthetic.render import render

    s = tiny_scene(world="camera")
    i = 0  # facing the table with the two objects
    _, depth, ids = _camera_pose_frame(s, i)
    clean = render(s.meta["layout"], AVD_CAMERA, s.poses[i], (320, 180))[1].astype(float)
    jump = np.zeros(clean.shape, bool)
    jump[:, 1:] |= np.abs(np.diff(clean, axis=1)) > 200
    assert jump.sum() > 20 and (depth[jump] == 0).mean() > 0.9
    flat = ~jump & (clean > 0)
    assert (depth[flat] > 0).mean() > 0.6


# --------------------------------------------------------------------------- in memory = on disk
def test_in_memory_frames_equal_written_frames(tmp_path):
    from avskit_scenes.avd.files import depth_name
    from avskit_scenes.avd.names import image_names_for
    from avskit_scenes.avd.source import load_scene_folder
    from avskit_scenes.avd.writer import write_scene
    from avskit_scenes.synthetic.camera_world import CameraFrames

    size = (64, 36)
    s = tiny_scene(world="camera")
    s.frames = CameraFrames(s.meta["layout"], AVD_CAMERA, s.poses, size)
    sd = write_scene(s, tmp_path / "tiny", image_size=size)
    names = image_names_for(s, folder="tiny")
    for i in (0, 5, 17, 40):
        disk = cv2.imread(str(sd / "jpg_rgb" / names[i]), cv2.IMREAD_COLOR)
        assert np.array_equal(disk, s.frames.bgr(i)), i
        ddisk = cv2.imread(str(sd / "high_res_depth" / depth_name(names[i])), cv2.IMREAD_UNCHANGED)
        assert ddisk.dtype == np.uint16 and np.array_equal(ddisk, s.frames.depth(i)), i
    assert json.loads((sd / "avskit_scene.json").read_text())["world"] == "camera"
    back = load_scene_folder(sd)
    assert np.array_equal(back.frames.bgr(5), s.frames.bgr(5))
    crop = s.frames.crop(5, [10, 5, 30, 20], 1.0)  # crops come from the stored frame (max scale 1)
    assert np.array_equal(crop, s.frames.bgr(5)[5:21, 10:31]) and s.frames.max_crop_scale == 1.0
    assert np.array_equal(back.frames.crop(5, [10, 5, 30, 20], 1.0), crop)


def test_a_killed_write_resumes_where_it_stopped(tmp_path, monkeypatch):
    import avskit_scenes.synthetic.camera_world as cw
    from avskit_scenes.avd.writer import write_scene

    size = (48, 27)
    s = tiny_scene(world="camera")
    rendered = []
    real = cw.camera_frame
    monkeypatch.setattr(cw, "camera_frame", lambda *a, **k: rendered.append(a[3]) or real(*a, **k))

    def killer(done, total):
        if done == 10:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_scene(s, tmp_path / "tiny", image_size=size, progress=killer)
    assert not (tmp_path / "tiny").exists()
    part = [p for p in tmp_path.iterdir() if p.name.startswith(".tiny.partial-")]
    assert len(part) == 1 and len(list((part[0] / "jpg_rgb").glob("*.jpg"))) == 10
    rendered.clear()
    seen = []
    sd = write_scene(s, tmp_path / "tiny", image_size=size, progress=lambda d, t: seen.append(d))
    assert sorted(rendered) == list(range(10, s.n)), "only the missing frames are rendered"
    assert seen[0] == 10 and seen[-1] == s.n
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    fresh = write_scene(s, tmp_path / "fresh", image_size=size)
    assert _written_hash(sd, k=s.n) == _written_hash(fresh, k=s.n)


# --------------------------------------------------------------------------- the CLI
def test_generate_rejects_bad_world_and_frame_size(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from avskit.cli import app

    monkeypatch.setenv("AVSKIT_CACHE", str(tmp_path / "cache"))
    runner = CliRunner()
    cases = [(["--world", "dslr"], "unknown --world 'dslr'; known: v1, camera"),
             (["--frame-size", "1920"], "--frame-size must be WIDTHxHEIGHT"),
             (["--frame-size", "0x1080", "--world", "camera"], "--frame-size must be WIDTHxHEIGHT"),
             (["--frame-size", "64x36", "--resolution", "64x36"], "the same option")]
    for extra, msg in cases:
        r = runner.invoke(app, ["scenes", "generate", "--out", str(tmp_path / "out")] + extra)
        err = r.stderr if getattr(r, "stderr", None) else r.output
        assert r.exit_code == 2, (extra, r.output)
        assert msg in err and "Traceback" not in r.output, (extra, err)
        assert len([ln for ln in err.splitlines() if ln.strip()]) == 1, err
    assert not (tmp_path / "out").exists()


def test_depth_at_the_depth_cameras_own_size():
    from dataclasses import replace

    from avskit_scenes.synthetic.camera_world import CAMERA, camera_frame

    s = tiny_scene(world="camera")
    p = replace(CAMERA, depth_size=(64, 53))  # a Kinect v2's 512×424, scaled down
    jpeg, depth, _ = camera_frame(s.meta["layout"], AVD_CAMERA, s.poses[0], 0, (128, 72), p)
    assert depth.shape == (53, 64) and (depth > 0).mean() > 0.5
    assert cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).shape == (72, 128, 3)
