"""The AVD writer: exact on-disk schema (docs/avd-format.md), id-map merging, atomicity."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import scipy.io

from avskit.errors import DatasetError
from avskit.scene import AVD_CAMERA, Scene, Target
from avskit_scenes.avd.source import ANNOTATION_KEYS, MAT_FIELDS, load_scene_folder
from avskit_scenes.avd.writer import write_scene
from tiny_layout import tiny_layout


def layout_scene(size=(160, 90)) -> Scene:
    """A Scene built from :func:`tiny_layout` with the shared map rule (as the generator does)."""
    from avskit.scene.floor_map import FloorMapParams, candidate_locations, floor_map_from_depth
    from avskit.scene.pose_graph import distances_to
    from avskit.scene.projection import box_difficulty
    from avskit.scene.visibility import compute_visibility
    from avskit_scenes.synthetic.render import render

    lay = tiny_layout()
    cam = AVD_CAMERA
    xs, ys = (1.0, 1.5, 2.0, 2.5), (1.0, 1.5, 2.0)
    P = [(x, y) for y in ys for x in xs]
    poses = np.array([[x, y, math.radians(30 * h)] for (x, y) in P for h in range(12)])
    n = len(poses)
    idx = {(round(x, 3), round(y, 3), h): p * 12 + h for p, (x, y) in enumerate(P) for h in range(12)}
    nxt = np.full((n, 4), -1, np.int32)
    for p, (x, y) in enumerate(P):
        for h in range(12):
            i = p * 12 + h
            nxt[i, 2] = p * 12 + (h - 1) % 12  # cw
            nxt[i, 3] = p * 12 + (h + 1) % 12  # ccw
            if h % 3 == 0:
                dx, dy = round(math.cos(math.radians(30 * h))) * 0.5, round(math.sin(math.radians(30 * h))) * 0.5
                nxt[i, 0] = idx.get((round(x + dx, 3), round(y + dy, 3), h), -1)
                nxt[i, 1] = idx.get((round(x - dx, 3), round(y - dy, 3), h), -1)
    frames = [render(lay, cam, poses[i], size) for i in range(n)]
    grid = floor_map_from_depth((f[1] for f in frames), poses, cam, FloorMapParams())
    locs = candidate_locations(grid)
    L = compute_visibility(grid, poses, locs, hfov=cam.hfov)
    sx, sy = cam.width / size[0], cam.height / size[1]
    boxes = []
    for _, _, ids in frames:
        bb = []
        for iid in (5, 33):
            r, c = np.nonzero(ids == iid)
            if r.size >= 2:
                b = [int(c.min() * sx), int(r.min() * sy), int((c.max() + 1) * sx) - 1, int((r.max() + 1) * sy) - 1]
                bb.append(b + [iid, int(box_difficulty(np.array(b)))])
        boxes.append(np.array(bb, np.int64).reshape(-1, 6))
    targets = {}
    for o in lay.objects():
        loc = int(np.argmin(np.hypot(*(locs - o.center[:2]).T)))
        seen = [i for i in range(n) if len(boxes[i]) and (boxes[i][:, 4] == o.instance_id).any()]
        dest = np.array(seen[:3] or [0], np.int64)
        d = distances_to(nxt, dest)
        starts = np.array([int(np.argmax(d))], np.int64)
        targets[o.instance_id] = Target(o.instance_id, o.name, loc, np.asarray(o.center, float),
                                        np.asarray(o.size, float), dest, starts)
    return Scene(name="tiny", poses=poses, next_pose=nxt, grid=grid, locations=locs, L=L, camera=cam,
                 targets=targets, gt_boxes=boxes, difficulty="easy", source="test", meta={"layout": lay})


@pytest.fixture(scope="module")
def scene():
    return layout_scene()


def test_schema(tmp_path, scene):
    (tmp_path / "instance_id_map.txt").write_text("background 0\nfoo 77\nred_cup 33\n")
    seen = []
    sd = write_scene(scene, tmp_path / "Synth_001_1", image_size=(160, 90), progress=lambda d, t: seen.append((d, t)))
    assert sd == tmp_path / "Synth_001_1" and seen[-1] == (scene.n, scene.n) and len(seen) == scene.n
    names = sorted(p.name for p in (sd / "jpg_rgb").iterdir())
    assert len(names) == scene.n and all(len(n) == 19 and n[11:15] == "0101" for n in names)
    img = cv2.imread(str(sd / "jpg_rgb" / names[0]))
    assert img.shape == (90, 160, 3)
    dep = cv2.imread(str(sd / "high_res_depth" / (names[0][:-6] + "03.png")), cv2.IMREAD_UNCHANGED)
    assert dep.dtype == np.uint16 and dep.shape == (90, 160) and dep.max() > 500

    ann = json.loads((sd / "annotations.json").read_text())
    assert sorted(ann) == names
    for nm, rec in ann.items():
        assert set(rec) == set(ANNOTATION_KEYS)
        for b in rec["bounding_boxes"]:
            assert len(b) == 6 and all(isinstance(v, int) for v in b) and b[2] >= b[0] and 1 <= b[5] <= 5
        for k in ("forward", "backward", "left", "right", "rotate_ccw", "rotate_cw"):
            assert rec[k] == "" or rec[k] in ann
    assert any(rec["bounding_boxes"] for rec in ann.values())

    m = scipy.io.loadmat(str(sd / "image_structs.mat"))
    assert np.issubdtype(m["scale"].dtype, np.integer)
    scale = float(m["scale"][0][0])
    S = m["image_structs"][0]
    assert m["image_structs"].shape == (1, scene.n) and S.dtype.names == MAT_FIELDS
    for i in (0, 5, scene.n - 1):
        c = S[i]
        assert c["image_name"][0] == names[i]
        pos = c["world_pos"][:, 0] * scale / 1000.0
        assert np.allclose([pos[0], pos[2]], scene.poses[i, :2]) and math.isclose(-pos[1], scene.camera.mount_height)
        th = math.atan2(c["direction"][:, 0][2], c["direction"][:, 0][0])
        assert abs((th - scene.poses[i, 2] + math.pi) % (2 * math.pi) - math.pi) < 1e-9
        R, t = c["R"], c["t"][:, 0]
        assert np.allclose(R @ R.T, np.eye(3)) and math.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(-R.T @ t, c["world_pos"][:, 0])
        assert np.allclose(R[2], c["direction"][:, 0])

    lines = (sd / "present_instance_names.txt").read_text().split("\n")
    assert lines[-1] == "" and lines[:-1] == ["coca_cola_glass_bottle", "red_cup"]
    idmap = (tmp_path / "instance_id_map.txt").read_text().splitlines()
    assert "foo 77" in idmap and "coca_cola_glass_bottle 5" in idmap and "background 0" in idmap
    assert idmap.count("red_cup 33") == 1
    tok = [ln for ln in (sd / "cameras.txt").read_text().splitlines() if not ln.startswith("#")][0].split()
    assert [float(v) for v in tok[4:8]] == [AVD_CAMERA.fx, AVD_CAMERA.fy, AVD_CAMERA.cx, AVD_CAMERA.cy]

    avdb = sd / "AVDB"
    aos = [ln.split()[0] for ln in (avdb / "instances_for_AOS.txt").read_text().splitlines()]
    assert aos == ["5", "33"]
    dest = json.loads((avdb / "destination_images.json").read_text())
    starts = json.loads((avdb / "AOS_initial_positions.json").read_text())
    spl = json.loads((avdb / "shortest_path_lengths.json").read_text())
    assert set(dest) == set(starts) == set(spl) == {"5", "33"}
    assert set(spl["5"]) == set(starts["5"]) and all(len(v) == 2 for v in spl["5"].values())
    obj = json.loads((avdb / "object_locations.json").read_text())
    assert np.allclose(obj["5"], [3300.0, -850.0, 1300.0])
    ipos = json.loads((avdb / "image_positions.json").read_text())
    assert set(ipos) == set(names)
    for nm in ("coca_cola_glass_bottle", "red_cup"):
        views = sorted((sd / "target_views" / nm).glob("*.jpg"))
        assert len(views) >= 1 and all(cv2.imread(str(v)).size > 0 for v in views)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary folder left"


def test_written_scene_loads_back(tmp_path, scene):
    sd = write_scene(scene, tmp_path / "tiny", image_size=(160, 90))
    s2 = load_scene_folder(sd)
    assert np.array_equal(s2.next_pose, scene.next_pose)
    assert np.abs(s2.poses[:, :2] - scene.poses[:, :2]).max() < 1e-3
    dth = np.abs((s2.poses[:, 2] - scene.poses[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    assert np.degrees(dth).max() < 0.1
    assert np.array_equal(s2.grid.cells, scene.grid.cells) and s2.k == scene.k
    assert (s2.L == scene.L).mean() >= 0.99
    for tid, t in scene.targets.items():
        t2 = s2.targets[tid]
        assert t2.name == t.name and t2.location == t.location
        assert np.array_equal(t2.destinations, np.sort(t.destinations)) and np.array_equal(t2.starts, t.starts)
        assert np.allclose(t2.position, t.position, atol=1e-6)
    assert s2.difficulty == "easy" and s2.name == "tiny"
    assert len(s2.frames.target_views(5)) >= 1
    assert all(np.array_equal(a, b) for a, b in zip(s2.gt_boxes, scene.gt_boxes))


def test_scene_folder_gets_the_mode_of_a_plain_mkdir(tmp_path, scene):
    """Before: 0700 (mkdtemp's), so other users of a shared dataset root could not read it."""
    import os
    import stat

    old = os.umask(0o022)
    try:
        sd = write_scene(scene, tmp_path / "Synth_002_1", image_size=(160, 90))
    finally:
        os.umask(old)
    assert stat.S_IMODE(sd.stat().st_mode) == 0o755


def test_crash_leaves_nothing(tmp_path, scene, monkeypatch):
    import avskit_scenes.avd.writer as w

    def boom(*a, **k):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(w, "annotations_dict", boom)
    with pytest.raises(RuntimeError):
        write_scene(scene, tmp_path / "tiny", image_size=(32, 18))
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_only_when_complete(tmp_path, scene, monkeypatch):
    sd = write_scene(scene, tmp_path / "tiny", image_size=(32, 18))
    before = (sd / "annotations.json").read_text()
    import avskit_scenes.avd.writer as w

    monkeypatch.setattr(w, "_json", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("crash")))
    with pytest.raises(RuntimeError):
        write_scene(scene, sd, image_size=(32, 18))
    assert (sd / "annotations.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["instance_id_map.txt", "tiny"]
    monkeypatch.undo()
    with pytest.raises(DatasetError, match="exists"):
        write_scene(scene, sd, image_size=(32, 18), overwrite=False)


def test_id_map_clash_writes_nothing(tmp_path, scene):
    (tmp_path / "instance_id_map.txt").write_text("background 0\nred_cup 7\n")
    with pytest.raises(DatasetError, match="red_cup"):
        write_scene(scene, tmp_path / "tiny", image_size=(32, 18))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["instance_id_map.txt"]


def test_plain_avd_folder_estimates_camera_height(tmp_path, scene):
    """Without avskit's metadata (as in the real AVD) the camera height comes from depth."""
    from avskit_scenes.avd.source import META_FILE

    sd = write_scene(scene, tmp_path / "plain", image_size=(160, 90))
    (sd / META_FILE).unlink()
    s2 = load_scene_folder(sd)
    assert abs(s2.camera.mount_height - scene.camera.mount_height) < 0.03
    assert s2.name == "plain" and s2.difficulty is None
    assert sorted(s2.targets) == sorted(scene.targets)


def test_boxes_in_image_pixels_and_their_full_resolution_copy(tmp_path, scene):
    """annotations.json has the written image's pixels; the loader gets the Scene's boxes back
    from avskit_full_boxes.json, and scales the annotated ones when that file is gone or stale."""
    from avskit_scenes.avd.source import FULL_BOXES_FILE
    from avskit_scenes.synthetic.frames import full_to_image_boxes, image_to_full_boxes

    sd = write_scene(scene, tmp_path / "Home_960_1", image_size=(160, 90))
    ann = json.loads((sd / "annotations.json").read_text())
    names = sorted(ann)
    assert names[0].startswith("09601") and len(names) == scene.n
    for i, nm in enumerate(names):
        expect = full_to_image_boxes(scene.gt_boxes[i], (1920, 1080), (160, 90))
        assert ann[nm]["bounding_boxes"] == expect.tolist()
        assert all(0 <= b[0] <= b[2] < 160 and 0 <= b[1] <= b[3] < 90 for b in ann[nm]["bounding_boxes"])
    back = load_scene_folder(sd)
    assert back.meta["boxes"] == FULL_BOXES_FILE
    assert all(np.array_equal(a, b) for a, b in zip(back.gt_boxes, scene.gt_boxes))

    # edited annotations (another tool moved one box): the stale copy is ignored
    i = next(i for i, b in enumerate(scene.gt_boxes) if len(b))
    ann[names[i]]["bounding_boxes"][0][0] += 1
    (sd / "annotations.json").write_text(json.dumps(ann))
    back = load_scene_folder(sd)
    assert back.meta["boxes"].startswith("scaled") and "ignored" in back.meta["boxes"]
    assert back.gt_boxes[i].tolist() == image_to_full_boxes(np.array(ann[names[i]]["bounding_boxes"]),
                                                            (160, 90), (1920, 1080)).tolist()
    (sd / FULL_BOXES_FILE).unlink()
    assert load_scene_folder(sd).meta["boxes"] == "scaled"


def test_folders_of_the_older_writer_keep_their_boxes(tmp_path, scene):
    """A folder written before boxes followed the image (boxes at 1920×1080, no box_pixels
    entry in avskit_scene.json) loads as it did: the benchmark cache holds such folders."""
    from avskit_scenes.avd.source import FULL_BOXES_FILE, META_FILE

    sd = write_scene(scene, tmp_path / "old", image_size=(160, 90))
    ann = json.loads((sd / "annotations.json").read_text())
    for i, nm in enumerate(sorted(ann)):
        ann[nm]["bounding_boxes"] = np.asarray(scene.gt_boxes[i]).reshape(-1, 6).tolist()
    (sd / "annotations.json").write_text(json.dumps(ann))
    meta = json.loads((sd / META_FILE).read_text())
    del meta["box_pixels"]
    (sd / META_FILE).write_text(json.dumps(meta))
    (sd / FULL_BOXES_FILE).unlink()
    back = load_scene_folder(sd)
    assert back.meta["boxes"].startswith("legacy")
    assert all(np.array_equal(a, b) for a, b in zip(back.gt_boxes, scene.gt_boxes))
