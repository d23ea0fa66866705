"""The object catalogue of the ``camera`` world: AVD's 33 instances, each with ONE appearance.

Every instance of :data:`~.objects.AVD_INSTANCES` has a fixed shape (an axis-aligned box, or an
upright cylinder for cans, bottles, jars and tubes), its product's size and a product-like
label, all a function of the instance id alone (never of a scene's seed), so the same product
looks the same in every scene, on the turntable (:mod:`.turntable`) and on a table.

Instances are grouped in **families** (:data:`FAMILIES`, AVD's own look-alikes: the four Nature
Valley sweet-and-salty bars, the three Softsoaps, the two Honey Bunches of Oats, the three hot
sauces): members share their family's palette and label layout (band, logo, text block) and
differ in details (the accent colour, the logo's place and size, the text). A looser member
(``nature_valley_granola_thins_dark_chocolate``) shares the layout but not the palette.

The label (``docs/scenes.md``, "The camera world"): colour regions (base, an accent band), a
logo-like ellipse, rows of small text-like glyph blocks; the front (the broad face; half the
circumference of a cylinder) differs from the back (more text, a barcode) and the sides.
:func:`label_row` packs it into the float vector the ray caster reads (:data:`LABEL_FIELDS`).
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from avskit_scenes.synthetic.objects import AVD_INSTANCES

BOX, CYLINDER = "box", "cylinder"

#: the products' typical sizes in metres: (width, depth, height) of the standing product, front =
#: the width × height face (a cylinder: diameter, diameter, height). Typical retail sizes of the
#: product (the package's stated dimensions or a measured common pack, rounded to 5 mm), not
#: fitted to anything; flat products (marker, chocolate bar, toothpaste) lie on the table.
PRODUCTS: tuple[tuple[str, str, str, tuple[float, float, float], tuple[float, float, float],
                      tuple[float, float, float]], ...] = (
    # name, family, shape, size (m), base colour, accent colour (RGB 0..1)
    ("advil_liqui_gels", "advil", BOX, (0.095, 0.035, 0.135), (0.10, 0.20, 0.55), (0.95, 0.75, 0.10)),
    ("aunt_jemima_original_syrup", "aunt_jemima", BOX, (0.085, 0.065, 0.240), (0.55, 0.25, 0.08), (0.85, 0.10, 0.10)),
    ("bumblebee_albacore", "bumblebee", CYLINDER, (0.085, 0.085, 0.040), (0.95, 0.85, 0.20), (0.10, 0.25, 0.60)),
    ("cholula_chipotle_hot_sauce", "hot_sauce", CYLINDER, (0.050, 0.050, 0.190), (0.55, 0.10, 0.05), (0.35, 0.20, 0.10)),
    ("coca_cola_glass_bottle", "coca_cola", CYLINDER, (0.060, 0.060, 0.195), (0.80, 0.05, 0.08), (0.95, 0.95, 0.95)),
    ("crest_complete_minty_fresh", "crest", BOX, (0.190, 0.045, 0.035), (0.95, 0.95, 0.95), (0.10, 0.45, 0.75)),
    ("crystal_hot_sauce", "hot_sauce", CYLINDER, (0.050, 0.050, 0.165), (0.55, 0.10, 0.05), (0.90, 0.90, 0.85)),
    ("expo_marker_red", "expo", BOX, (0.135, 0.020, 0.020), (0.15, 0.15, 0.15), (0.85, 0.10, 0.10)),
    ("hersheys_bar", "hersheys", BOX, (0.155, 0.070, 0.010), (0.30, 0.18, 0.10), (0.85, 0.85, 0.85)),
    ("honey_bunches_of_oats_honey_roasted", "honey_bunches", BOX, (0.195, 0.070, 0.290), (0.15, 0.35, 0.70),
     (0.95, 0.75, 0.20)),
    ("honey_bunches_of_oats_with_almonds", "honey_bunches", BOX, (0.195, 0.070, 0.290), (0.15, 0.35, 0.70),
     (0.75, 0.50, 0.30)),
    ("hunts_sauce", "hunts", CYLINDER, (0.075, 0.075, 0.090), (0.75, 0.10, 0.08), (0.20, 0.55, 0.20)),
    ("listerine_green", "listerine", CYLINDER, (0.075, 0.075, 0.210), (0.20, 0.60, 0.30), (0.95, 0.95, 0.95)),
    ("mahatma_rice", "mahatma", BOX, (0.150, 0.060, 0.210), (0.95, 0.90, 0.80), (0.80, 0.15, 0.15)),
    ("nature_valley_granola_thins_dark_chocolate", "nature_valley", BOX, (0.190, 0.045, 0.150), (0.25, 0.15, 0.10),
     (0.60, 0.40, 0.20)),
    ("nutrigrain_harvest_blueberry_bliss", "nutrigrain", BOX, (0.200, 0.050, 0.140), (0.35, 0.20, 0.55),
     (0.95, 0.60, 0.15)),
    ("pepto_bismol", "pepto", BOX, (0.075, 0.045, 0.190), (0.95, 0.55, 0.70), (0.15, 0.20, 0.50)),
    ("pringles_bbq", "pringles", CYLINDER, (0.075, 0.075, 0.250), (0.55, 0.15, 0.10), (0.95, 0.80, 0.30)),
    ("progresso_new_england_clam_chowder", "progresso", CYLINDER, (0.085, 0.085, 0.120), (0.90, 0.85, 0.70),
     (0.15, 0.35, 0.65)),
    ("quaker_chewy_low_fat_chocolate_chunk", "quaker", BOX, (0.190, 0.050, 0.130), (0.75, 0.15, 0.12),
     (0.40, 0.25, 0.15)),
    ("red_bull", "red_bull", CYLINDER, (0.053, 0.053, 0.135), (0.70, 0.72, 0.78), (0.15, 0.20, 0.55)),
    ("softsoap_clear", "softsoap", CYLINDER, (0.070, 0.070, 0.190), (0.90, 0.92, 0.95), (0.55, 0.80, 0.90)),
    ("softsoap_gold", "softsoap", CYLINDER, (0.070, 0.070, 0.190), (0.90, 0.92, 0.95), (0.85, 0.65, 0.20)),
    ("softsoap_white", "softsoap", CYLINDER, (0.070, 0.070, 0.190), (0.90, 0.92, 0.95), (0.80, 0.80, 0.85)),
    ("spongebob_squarepants_fruit_snaks", "spongebob", BOX, (0.150, 0.050, 0.170), (0.95, 0.85, 0.15),
     (0.20, 0.60, 0.85)),
    ("tapatio_hot_sauce", "hot_sauce", CYLINDER, (0.050, 0.050, 0.170), (0.55, 0.10, 0.05), (0.85, 0.75, 0.20)),
    ("vo5_tea_therapy_healthful_green_tea_smoothing_shampoo", "vo5", CYLINDER, (0.065, 0.065, 0.210),
     (0.45, 0.70, 0.30), (0.95, 0.95, 0.90)),
    ("nature_valley_sweet_and_salty_nut_almond", "nature_valley", BOX, (0.190, 0.045, 0.150), (0.55, 0.12, 0.10),
     (0.85, 0.75, 0.45)),
    ("nature_valley_sweet_and_salty_nut_cashew", "nature_valley", BOX, (0.190, 0.045, 0.150), (0.55, 0.12, 0.10),
     (0.90, 0.85, 0.60)),
    ("nature_valley_sweet_and_salty_nut_peanut", "nature_valley", BOX, (0.190, 0.045, 0.150), (0.55, 0.12, 0.10),
     (0.75, 0.50, 0.20)),
    ("nature_valley_sweet_and_salty_nut_roasted_mix_nut", "nature_valley", BOX, (0.190, 0.045, 0.150),
     (0.55, 0.12, 0.10), (0.50, 0.35, 0.20)),
    ("paper_plate", "paper_plate", CYLINDER, (0.225, 0.225, 0.030), (0.97, 0.97, 0.95), (0.85, 0.85, 0.80)),
    ("red_cup", "red_cup", CYLINDER, (0.095, 0.095, 0.120), (0.80, 0.08, 0.10), (0.95, 0.95, 0.95)),
)

#: the field order of :func:`label_row` (what the camera-world kernel reads per box)
LABEL_FIELDS = ("base_r", "base_g", "base_b", "accent_r", "accent_g", "accent_b", "dark_r", "dark_g", "dark_b",
                "light_r", "light_g", "light_b", "band0", "band1", "logo_x", "logo_y", "logo_r", "logo_aspect",
                "text_y0", "text_rows", "text_x0", "text_x1", "glyph_seed", "front_phi", "cap", "shape",
                "ks", "shininess")
N_LABEL = len(LABEL_FIELDS)
#: Blinn-Phong specular weight and exponent: printed cardboard (boxes) and plastic, glass or metal
#: (cylinders); rendering choices (glossy labels, matte walls), not measured
GLOSS = {BOX: (0.25, 30.0), CYLINDER: (0.45, 60.0)}


@dataclass(frozen=True)
class Product:
    """One catalogue instance: id, name, family, shape, size (w, d, h in m) and its label."""

    instance_id: int
    name: str
    family: str
    shape: str
    size: tuple[float, float, float]
    label: np.ndarray  # (N_LABEL,) float64, front_phi = 0 (the front faces +x before a placement's yaw)

    @property
    def color(self) -> np.ndarray:
        return self.label[0:3].copy()


def _seed(text: str) -> int:
    return zlib.crc32(text.encode())


def _family_layout(family: str) -> dict:
    """Label layout shared by a family's members (a function of the family's name)."""
    r = np.random.default_rng(_seed("family:" + family))
    b0 = r.uniform(0.12, 0.35)
    return dict(band0=b0, band1=b0 + r.uniform(0.12, 0.25), logo_x=r.uniform(0.35, 0.65),
                logo_y=r.uniform(0.62, 0.80), logo_r=r.uniform(0.16, 0.28), logo_aspect=r.uniform(0.55, 1.0),
                text_y0=r.uniform(0.04, 0.10), text_rows=float(r.integers(2, 4)), text_x0=r.uniform(0.08, 0.2),
                dark=np.clip(r.uniform(0.02, 0.15, 3), 0, 1), light=np.clip(r.uniform(0.85, 1.0, 3), 0, 1))


def _make(iid: int, name: str, family: str, shape: str, size, base, accent) -> Product:
    fam = _family_layout(family)
    r = np.random.default_rng(_seed("instance:" + name))  # the member's own details
    lab = np.zeros(N_LABEL)
    lab[0:3], lab[3:6] = base, accent
    lab[6:9], lab[9:12] = fam["dark"], fam["light"]
    lab[12], lab[13] = fam["band0"], fam["band1"]
    lab[14] = fam["logo_x"] + r.uniform(-0.08, 0.08)
    lab[15] = fam["logo_y"] + r.uniform(-0.04, 0.04)
    lab[16] = fam["logo_r"] * r.uniform(0.8, 1.15)
    lab[17] = fam["logo_aspect"]
    lab[18], lab[19], lab[20] = fam["text_y0"], fam["text_rows"], fam["text_x0"]
    lab[21] = 1.0 - fam["text_x0"] - r.uniform(0.0, 0.15)
    lab[22] = float(_seed("glyphs:" + name) % 100003)
    lab[23] = 0.0
    lab[24] = 0.12 if shape == CYLINDER and size[2] > 0.15 else 0.0  # bottles: a cap band at the top
    lab[25] = 1.0 if shape == CYLINDER else 0.0
    lab[26], lab[27] = GLOSS[shape]
    return Product(iid, name, family, shape, tuple(float(v) for v in size), lab)


def _build() -> dict[int, Product]:
    by_name = {row[0]: row for row in PRODUCTS}
    assert set(by_name) == set(AVD_INSTANCES), "the catalogue must list AVD's 33 instances"
    return {i + 1: _make(i + 1, *by_name[n]) for i, n in enumerate(AVD_INSTANCES)}


#: instance id → :class:`Product` (AVD's ids, ``docs/avd-format.md``)
CATALOGUE: dict[int, Product] = _build()


def families() -> dict[str, list[int]]:
    """family → its members' instance ids (singletons included)."""
    out: dict[str, list[int]] = {}
    for p in CATALOGUE.values():
        out.setdefault(p.family, []).append(p.instance_id)
    return out


#: the families with more than one member (AVD's look-alikes)
FAMILIES: dict[str, list[int]] = {f: ids for f, ids in families().items() if len(ids) > 1}


def product(instance_id: int) -> Product:
    return CATALOGUE[int(instance_id)]


def placed_size(instance_id: int, yaw: int) -> np.ndarray:
    """The axis-aligned (x, y, z) extent of a product turned by ``yaw`` quarter turns."""
    w, d, h = product(instance_id).size
    return np.array([d, w, h] if yaw % 2 == 0 else [w, d, h], dtype=np.float64)


def label_row(instance_id: int, yaw: int = 0) -> np.ndarray:
    """The kernel's label vector of a product turned by ``yaw`` quarter turns (front normal at
    angle ``yaw · π/2`` from +x)."""
    lab = product(instance_id).label.copy()
    lab[23] = (yaw % 4) * np.pi / 2
    return lab
