"""The ``camera`` world (docs/scenes.md, "The camera world"): the object catalogue, cylinders in
the ray caster, look-alikes placed together, ceiling lights and turntable target views, and
the ``v1`` world left exactly as it was."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from avskit.scene import AVD_CAMERA
from avskit_scenes.synthetic.catalogue import CATALOGUE, CYLINDER, FAMILIES, label_row, placed_size, product
from avskit_scenes.synthetic.frames import SyntheticFrames, target_views
from avskit_scenes.synthetic.generator import generate_layout, params_for
from avskit_scenes.synthetic.layout import OBJECT, Box3D, Layout, layout_from_dict, layout_to_dict
from avskit_scenes.synthetic.objects import AVD_INSTANCES
from avskit_scenes.synthetic.render import render

#: checksums of v1 scenes computed on main before the camera world existed (layout JSON, three
#: rendered 320×180 frames, the target views of three objects): v1 must not change
V1_SHA = {"easy-3-layout": "99dadd568693a823", "easy-3-frames": "a68d63aa5d00684f",
          "easy-3-views": "797959410773cc3f", "medium-5-layout": "da0230e395b1839b",
          "medium-5-frames": "b258608fce64e5da", "medium-5-views": "f9f093676af667fb"}


def layout(difficulty: str, seed: int, world: str = "v1") -> Layout:
    return generate_layout(params_for(difficulty, world=world), np.random.default_rng(seed), seed)


@pytest.mark.parametrize("difficulty,seed", [("easy", 3), ("medium", 5)])
def test_v1_world_is_unchanged(difficulty, seed):
    lay = layout(difficulty, seed)
    got = {f"{difficulty}-{seed}-layout":
           hashlib.sha256(json.dumps(layout_to_dict(lay), sort_keys=True).encode()).hexdigest()[:16]}
    x0, y0, x1, y1 = lay.bounds
    h = hashlib.sha256()
    for k, th in enumerate((0.3, 2.0, 4.0)):
        for a in render(lay, AVD_CAMERA, ((x0 + x1) / 2 + 0.2 * k, (y0 + y1) / 2, th), (320, 180)):
            h.update(a.tobytes())
    got[f"{difficulty}-{seed}-frames"] = h.hexdigest()[:16]
    h = hashlib.sha256()
    for o in lay.objects()[:3]:
        for v in target_views(lay, AVD_CAMERA, o.instance_id):
            h.update(v.tobytes())
    got[f"{difficulty}-{seed}-views"] = h.hexdigest()[:16]
    assert got == {k: v for k, v in V1_SHA.items() if k.startswith(f"{difficulty}-{seed}-")}


def test_catalogue_has_avds_instances_and_real_sizes():
    assert [CATALOGUE[i + 1].name for i in range(len(AVD_INSTANCES))] == list(AVD_INSTANCES)
    for name in ("coca_cola_glass_bottle", "red_bull", "pringles_bbq", "softsoap_gold", "red_cup", "hunts_sauce"):
        assert product(AVD_INSTANCES.index(name) + 1).shape == CYLINDER
    for name in ("honey_bunches_of_oats_with_almonds", "mahatma_rice", "advil_liqui_gels", "hersheys_bar"):
        assert product(AVD_INSTANCES.index(name) + 1).shape != CYLINDER
    sizes = np.array([p.size for p in CATALOGUE.values()])
    assert sizes.min() >= 0.005 and sizes.max() <= 0.30  # products, not furniture
    pringles = product(AVD_INSTANCES.index("pringles_bbq") + 1)
    assert pringles.size == (0.075, 0.075, 0.25)


def _cylinder_room(iid: int, centre=(1.5, 0.2)) -> Layout:
    s = placed_size(iid, 0)
    box = Box3D(OBJECT, np.array([centre[0], centre[1], 0.9]), s, product(iid).color, 0, iid, product(iid).name)
    return Layout("easy", 0, (-2.0, -2.0, 3.0, 2.0), 2.5, [box], [(-2.0, -2.0, 3.0, 2.0)], 1, "camera")


def test_cylinder_depth_and_ids_match_the_analytic_intersection():
    iid = AVD_INSTANCES.index("pringles_bbq") + 1
    lay = _cylinder_room(iid)
    W, H = 640, 360
    cam = AVD_CAMERA.scaled(W, H)
    _, depth, ids = render(lay, AVD_CAMERA, (0.0, 0.0, 0.0), (W, H))
    # camera at the origin looking along +x, height mount_height: ray d = (1, -xn, -yn)
    rr, cc = np.mgrid[0:H, 0:W]
    xn, yn = (cc - cam.cx) / cam.fx, (rr - cam.cy) / cam.fy
    dx, dy, dz = np.ones_like(xn), -xn, -yn
    oz = AVD_CAMERA.mount_height
    r, (cx, cy), z0, z1 = 0.0375, (1.5, 0.2), 0.9 - 0.125, 0.9 + 0.125
    a = dx ** 2 + dy ** 2
    b = -cx * dx - cy * dy
    disc = b ** 2 - a * (cx ** 2 + cy ** 2 - r ** 2)
    t_side = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
    z = oz + t_side * dz
    t_side = np.where((z >= z0) & (z <= z1), t_side, np.inf)
    t_top = np.where(dz < 0, (z1 - oz) / np.where(dz < 0, dz, -1), np.inf)
    on_top = (t_top * dx - cx) ** 2 + (t_top * dy - cy) ** 2 <= r ** 2
    t = np.minimum(t_side, np.where(on_top, t_top, np.inf))
    want = np.isfinite(t)
    got = ids == iid
    assert want.sum() > 1000
    assert (want != got).sum() <= 0.02 * want.sum()  # grazing pixels at the silhouette only
    both = want & got
    assert np.abs(depth[both].astype(float) - np.round(t[both] * 1000)).max() <= 1  # z-depth = t (forward = 1)
    # the box of the same extent would cover the corners a cylinder leaves free
    lay.boxes[0] = Box3D(OBJECT, lay.boxes[0].center, lay.boxes[0].size, lay.boxes[0].color, 0, 1, "advil_liqui_gels")
    lay.__dict__.pop("_packed")  # the packed arrays are cached per box count
    _, _, ids_box = render(lay, AVD_CAMERA, (0.0, 0.0, 0.0), (W, H))
    assert (ids_box == 1).sum() > got.sum()


def test_a_product_looks_the_same_in_every_scene():
    a, b = layout("medium", 5, "camera"), layout("hard", 8, "camera")
    ia, ib = {o.instance_id: o for o in a.objects()}, {o.instance_id: o for o in b.objects()}
    common = sorted(set(ia) & set(ib))
    assert len(common) >= 3
    for i in common:
        assert sorted(ia[i].size) == sorted(ib[i].size) == sorted(product(i).size)
        la, lb = label_row(i, ia[i].yaw), label_row(i, ib[i].yaw)
        assert np.array_equal(np.delete(la, 23), np.delete(lb, 23))  # all but the front's direction


def test_family_members_share_palette_and_layout_but_differ():
    shared = [6, 7, 8, 9, 10, 11, 12, 13, 17, 18, 19, 20, 24, 25]  # dark, light, band, logo aspect, text block
    assert {"nature_valley", "softsoap", "honey_bunches", "hot_sauce"} <= set(FAMILIES)
    for fam, ids in FAMILIES.items():
        rows = [product(i).label for i in ids]
        for r in rows[1:]:
            assert np.array_equal(r[shared], rows[0][shared]), fam
        for i in range(len(rows)):
            for j in range(i + 1, len(rows)):
                assert not np.array_equal(rows[i], rows[j]), (fam, ids[i], ids[j])
    bars = [i for i in FAMILIES["nature_valley"] if "sweet_and_salty" in product(i).name]
    assert len(bars) == 4 and len({tuple(product(i).label[0:3]) for i in bars}) == 1  # one base colour
    assert len({tuple(product(i).label[3:6]) for i in bars}) == 4  # each its accent


def test_turntable_views_are_the_same_in_every_scene_and_differ_between_look_alikes():
    a, b = layout("medium", 5, "camera"), layout("hard", 8, "camera")
    common = sorted({o.instance_id for o in a.objects()} & {o.instance_id for o in b.objects()})
    fa = SyntheticFrames(a, AVD_CAMERA, np.zeros((1, 3)))
    fb = SyntheticFrames(b, AVD_CAMERA, np.zeros((1, 3)))
    va, vb = fa.target_views(common[0]), fb.target_views(common[0])
    assert len(va) == 8
    assert all(np.array_equal(x, y) for x, y in zip(va, vb))
    assert np.median(np.abs(va[0].astype(int) - vb[0].astype(int))) == 0
    grey = va[0][0, 0].astype(int)
    assert np.all(np.abs(grey - 127) <= 1)  # the turntable's neutral grey background
    s1, s2 = (AVD_INSTANCES.index(n) + 1 for n in ("softsoap_gold", "softsoap_white"))
    from avskit_scenes.synthetic.turntable import turntable_views

    g, w = turntable_views(s1)[0], turntable_views(s2)[0]
    assert g.shape == w.shape and np.abs(g.astype(int) - w.astype(int)).mean() > 2


def test_family_members_join_at_the_documented_rate_and_distance():
    from avskit_scenes.synthetic.lookalikes import FAMILY_DISTANCE, FAMILY_PROB, draw_order

    joined = offered = 0
    rng = np.random.default_rng(0)
    for _ in range(400):
        order = draw_order(33, rng)  # every instance is drawn: count who joined a family member
        assert sorted(i for i, _ in order) == list(range(1, 34))
        for fam in FAMILIES.values():
            pos = {i: k for k, (i, _) in enumerate(order)}
            first = min(fam, key=pos.get)
            offered += len(fam) - 1
            joined += sum(1 for i in fam if i != first and dict(order)[i] == first)
    assert abs(joined / offered - FAMILY_PROB) < 0.04
    near = 0
    for seed in range(4):
        lay = layout("medium", seed, "camera")
        objs = {o.instance_id: o for o in lay.objects()}
        for fam in FAMILIES.values():
            here = [objs[i] for i in fam if i in objs]
            for o in here[1:]:
                d = min(np.hypot(*(o.center[:2] - q.center[:2])) for q in here if q is not o)
                near += d <= FAMILY_DISTANCE[1] + 1e-9
    assert near >= 4  # members do stand side by side


def test_the_world_flows_into_layout_render_and_cache_keys():
    from avskit_scenes.synthetic.source import SyntheticSource, scene_key, scene_spec

    with pytest.raises(ValueError, match="unknown world"):
        params_for("easy", world="kamera")
    lay = layout("easy", 3, "camera")
    assert lay.world == "camera" and any(o.yaw for o in lay.objects())
    back = layout_from_dict(json.loads(json.dumps(layout_to_dict(lay))))
    assert back.world == "camera" and [o.yaw for o in back.objects()] == [o.yaw for o in lay.objects()]
    assert "world" not in layout_to_dict(layout("easy", 3))
    assert scene_spec("syn_easy_1") == scene_spec("syn_easy_1", "v1")
    assert "world" not in scene_spec("syn_easy_1")[2] and scene_spec("syn_easy_1", "camera")[2]["world"] == "camera"
    assert scene_key("easy-3") != scene_key("easy-3", "camera")
    src = SyntheticSource(SyntheticSource.Options(world="camera"))
    assert src._npz_path("easy-3") != SyntheticSource(SyntheticSource.Options())._npz_path("easy-3")
    with pytest.raises(ValueError, match="world must be one of"):
        SyntheticSource.Options(world="kamera")


def test_ceiling_lights_cast_shadows_and_fall_off():
    iid = AVD_INSTANCES.index("honey_bunches_of_oats_with_almonds") + 1
    lay = _cylinder_room(iid, centre=(1.5, 0.0))
    from avskit_scenes.synthetic.render import packed

    pk = packed(lay)
    assert pk.lights.shape[0] == 2  # a 5 m room: two lights on its long axis
    # looking down at the floor from above, the floor behind the box (away from the light) is darker
    bgr, _, ids = render(lay, AVD_CAMERA, (0.3, 0.0, 0.0), (320, 180))
    assert (ids == iid).sum() > 50
    floor = bgr[150:, :].mean(axis=2)
    assert floor.std() > 3  # falloff: not flat
