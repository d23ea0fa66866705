"""numba kernels of the ``camera`` world (:mod:`avskit_scenes.synthetic.render`; imported lazily).

Boxes and upright cylinders (``shape`` 1: circular cross-section inscribed in the box's x–y
extent), the catalogue's labels (:mod:`.catalogue`, one float row per box), ceiling point
lights per room with inverse-square falloff, a shadow ray to the strongest light of the hit's
room (where it adds ≥ 2 grey levels), Blinn-Phong specular and ambient. ``A`` is the tuple of :meth:`CameraPack.args`:
(lo, hi, col, tex, kind, iid, g0, gshape, cs, ci, sc, shape, lab, rooms, lights);
``sc`` = (wall height, ambient, planes on, background rgb, floor rgb, ceiling rgb).
"""
import math

import numba as nb
import numpy as np

from avskit_scenes.synthetic._raycast import hash01, slab, texture

jit = nb.njit(cache=True, nogil=True)


@jit
def hit_cylinder(ox, oy, oz, dx, dy, dz, lo, hi, b, t_best):  # pragma: no cover - compiled
    """(t, part) of the upright cylinder in box b (part 0 side, 1 top, 2 bottom, −1 none) before t_best."""
    cx = 0.5 * (lo[b, 0] + hi[b, 0])
    cy = 0.5 * (lo[b, 1] + hi[b, 1])
    r = 0.5 * (hi[b, 0] - lo[b, 0])
    ex = ox - cx
    ey = oy - cy
    part = -1
    a = dx * dx + dy * dy
    if a > 1e-18:
        bb = ex * dx + ey * dy
        disc = bb * bb - a * (ex * ex + ey * ey - r * r)
        if disc >= 0.0:
            t = (-bb - math.sqrt(disc)) / a
            if 1e-6 < t < t_best:
                z = oz + t * dz
                if lo[b, 2] <= z <= hi[b, 2]:
                    t_best = t
                    part = 0
    for k in range(2):
        zc = hi[b, 2] if k == 0 else lo[b, 2]
        if (k == 0 and dz < -1e-12) or (k == 1 and dz > 1e-12):
            t = (zc - oz) / dz
            if 1e-6 < t < t_best:
                x = ex + t * dx
                y = ey + t * dy
                if x * x + y * y <= r * r:
                    t_best = t
                    part = 1 + k
    return t_best, part


@jit
def nearest(ox, oy, oz, dx, dy, dz, A, t_max):  # pragma: no cover - compiled
    """(t, hit, part) of the nearest surface before t_max: hit −1 none, −2 floor, −3 ceiling, ≥ 0 box;
    part = face 2·axis + (normal > 0) for a box, 10 + cylinder part for a cylinder."""
    lo, hi, g0, gshape, cs, ci, sc, shape = A[0], A[1], A[6], A[7], A[8], A[9], A[10], A[11]
    t_best = t_max
    hit = -1
    part = 0
    if sc[2] > 0.5:
        if dz < -1e-12 and -oz / dz < t_best:
            t_best = -oz / dz
            hit = -2
        elif dz > 1e-12 and (sc[0] - oz) / dz < t_best:
            t_best = (sc[0] - oz) / dz
            hit = -3
    gh = gshape[0]
    gw = gshape[1]
    cell = 0.5
    px = (ox - g0[0]) / cell
    py = (oy - g0[1]) / cell
    cx = int(math.floor(px))
    cy = int(math.floor(py))
    stepx = 1 if dx > 0 else -1
    stepy = 1 if dy > 0 else -1
    tdx = cell / abs(dx) if abs(dx) > 1e-12 else 1e30
    tmx = (((cx + 1 - px) if dx > 0 else (px - cx)) * tdx) if abs(dx) > 1e-12 else 1e30
    tdy = cell / abs(dy) if abs(dy) > 1e-12 else 1e30
    tmy = (((cy + 1 - py) if dy > 0 else (py - cy)) * tdy) if abs(dy) > 1e-12 else 1e30
    t_cell_in = 0.0
    while 0 <= cx < gw and 0 <= cy < gh and t_cell_in < t_best:
        c = cy * gw + cx
        for q in range(cs[c], cs[c + 1]):
            b = ci[q]
            ok, t0, t1, ax, sg = slab(ox, oy, oz, dx, dy, dz, lo, hi, b)
            if ok and shape[b] == 1 and t0 <= t1 and t1 > 1e-6 and t0 < t_best:
                tc, pc = hit_cylinder(ox, oy, oz, dx, dy, dz, lo, hi, b, t_best)
                if pc >= 0:
                    t_best = tc
                    hit = b
                    part = 10 + pc
            elif ok and shape[b] != 1 and t0 <= t1 and t0 > 1e-6 and t0 < t_best:
                t_best = t0
                hit = b
                part = 2 * ax + (1 if sg > 0 else 0)
        if tmx < tmy:
            t_cell_in = tmx
            tmx += tdx
            cx += stepx
        else:
            t_cell_in = tmy
            tmy += tdy
            cy += stepy
    return t_best, hit, part


@jit
def label(L, b, region, un, vn, su, sv, out):  # pragma: no cover - compiled
    """The catalogue label (module :mod:`.catalogue`) of box b at face coordinates (un, vn) ∈ [0, 1]²
    on a face su × sv metres; region 0 front, 1 back, 2 side, 3 top/bottom."""
    for c in range(3):
        out[c] = L[b, c]
    if region == 3:
        for c in range(3):
            out[c] *= 0.8
        return
    if L[b, 24] > 0.0 and vn > 1.0 - L[b, 24]:  # a bottle's cap
        for c in range(3):
            out[c] = L[b, 6 + c] * 1.5 + 0.05
        return
    band = L[b, 12] <= vn <= L[b, 13]
    if region == 1:
        band = 0.88 <= vn <= 0.93
    if band:
        for c in range(3):
            out[c] = L[b, 3 + c]
    if region == 0:  # the logo: an ellipse (round in metres when aspect 1) with an accent core
        ex = (un - L[b, 14]) / L[b, 16]
        ey = (vn - L[b, 15]) / (L[b, 16] * L[b, 17] * su / sv)
        e2 = ex * ex + ey * ey
        if e2 < 1.0:
            k = 3 if e2 < 0.3 else 9
            for c in range(3):
                out[c] = L[b, k + c]
    if region == 1 and 0.60 <= un <= 0.90 and 0.05 <= vn <= 0.16:  # a barcode
        s = int((un - 0.60) * su / 0.0012)
        dark = hash01(s, 77) < 0.45
        for c in range(3):
            out[c] = 0.05 if dark else 0.95
        return
    # text: rows of glyph blocks, 8 mm high at a 14 mm pitch, glyphs 6 mm wide at 8 mm
    rows = int(L[b, 19]) if region == 0 else (9 if region == 1 else 3)
    y0 = L[b, 18] if region == 0 else (0.22 if region == 1 else 0.30)
    x0 = L[b, 20] if region == 0 else 0.10
    x1 = L[b, 21] if region == 0 else 0.90
    yv = (vn - y0) * sv / 0.014
    row = int(math.floor(yv))
    if 0 <= row < rows and yv - row < 0.57 and x0 <= un <= x1:
        xu = un * su / 0.008
        col = int(math.floor(xu))
        if xu - col < 0.75 and hash01(int(L[b, 22]) + 131 * region + 17 * row, col) < 0.62:
            k = 6 if (out[0] + out[1] + out[2]) > 1.2 else 9
            for c in range(3):
                out[c] = L[b, k + c]


@jit
def surface(ox, oy, oz, dx, dy, dz, t, hit, part, A, rgb, nrm):  # pragma: no cover - compiled
    """Albedo (rgb) and normal (nrm) of the hit; returns the instance id."""
    lo, hi, col, tex, kind, iid, sc, lab = A[0], A[1], A[2], A[3], A[4], A[5], A[10], A[12]
    hx = ox + t * dx
    hy = oy + t * dy
    hz = oz + t * dz
    nrm[0] = 0.0
    nrm[1] = 0.0
    nrm[2] = 0.0
    if hit == -2:
        nrm[2] = 1.0
        plank = math.floor(hy / 0.18)
        g = 0.8 + 0.25 * hash01(int(plank) + 1000, 7) + 0.05 * math.sin(hx * 9.0 + plank)
        for c in range(3):
            rgb[c] = sc[6 + c] * g
        return 0
    if hit == -3:
        nrm[2] = -1.0
        for c in range(3):
            rgb[c] = sc[9 + c]
        return 0
    if part >= 10:  # cylinder
        cx = 0.5 * (lo[hit, 0] + hi[hit, 0])
        cy = 0.5 * (lo[hit, 1] + hi[hit, 1])
        r = 0.5 * (hi[hit, 0] - lo[hit, 0])
        if part == 10:
            nrm[0] = (hx - cx) / r
            nrm[1] = (hy - cy) / r
            a = math.atan2(nrm[1], nrm[0]) - lab[hit, 23]
            a = (a + math.pi) % (2.0 * math.pi) - math.pi
            region = 0 if abs(a) < 0.5 * math.pi else 1
            if region == 1:
                a = (a + 2.0 * math.pi) % (2.0 * math.pi) - math.pi
            label(lab, hit, region, 0.5 + a / math.pi, (hz - lo[hit, 2]) / max(hi[hit, 2] - lo[hit, 2], 1e-6),
                  math.pi * r, max(hi[hit, 2] - lo[hit, 2], 1e-6), rgb)
        else:
            nrm[2] = 1.0 if part == 11 else -1.0
            label(lab, hit, 3, 0.5, 0.5, 1.0, 1.0, rgb)
        return iid[hit]
    ax = part // 2
    sgn = 1.0 if part % 2 == 1 else -1.0
    nrm[ax] = sgn
    for c in range(3):
        rgb[c] = col[hit, c]
    u0 = 1 if ax == 0 else 0  # the face's in-plane axes: horizontal (u0) and vertical (v0)
    v0 = 1 if ax == 2 else 2
    p0 = hx if u0 == 0 else hy
    p1 = hz if v0 == 2 else hy
    su = max(hi[hit, u0] - lo[hit, u0], 1e-6)
    sv = max(hi[hit, v0] - lo[hit, v0], 1e-6)
    if kind[hit] != 2:
        texture(kind[hit], tex[hit], p0 - lo[hit, u0], p1 - lo[hit, v0], su, sv, rgb)
        return iid[hit]
    if ax == 2:
        label(lab, hit, 3, 0.5, 0.5, su, sv, rgb)
        return iid[hit]
    # un runs left to right as seen from outside: along the face normal turned +90°
    phi = math.atan2(nrm[1], nrm[0])
    pos = (sgn > 0) if ax == 0 else (sgn < 0)
    un = (p0 - lo[hit, u0]) / su if pos else (hi[hit, u0] - p0) / su
    d = (phi - lab[hit, 23] + math.pi) % (2.0 * math.pi) - math.pi
    region = 0 if abs(d) < 0.1 else (1 if abs(d) > math.pi - 0.1 else 2)
    label(lab, hit, region, un, (p1 - lo[hit, v0]) / sv, su, sv, rgb)
    return iid[hit]


@jit
def light(hx, hy, hz, nrm, vx, vy, vz, ks, shin, A, rgb):  # pragma: no cover - compiled
    """rgb (albedo on entry) lit: ambient + the room's ceiling lights (1/d², shadow ray to the strongest)."""
    sc, rooms, lights = A[10], A[13], A[14]
    qx = hx + nrm[0] * 0.06
    qy = hy + nrm[1] * 0.06
    room = -1
    for k in range(rooms.shape[0]):
        if rooms[k, 0] <= qx <= rooms[k, 2] and rooms[k, 1] <= qy <= rooms[k, 3]:
            room = k
            break
    best = -1  # the strongest light at the hit
    best_e = 0.0
    best_dw = 0.0
    best_sw = 0.0
    d0 = 0.0
    d1 = 0.0
    d2_ = 0.0
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for li in range(lights.shape[0]):
        if room >= 0 and int(lights[li, 6]) != room:
            continue
        lx = lights[li, 0] - hx
        ly = lights[li, 1] - hy
        lz = lights[li, 2] - hz
        dsq = lx * lx + ly * ly + lz * lz
        dd = math.sqrt(dsq)
        ndl = (nrm[0] * lx + nrm[1] * ly + nrm[2] * lz) / dd
        if ndl <= 0.0:
            continue
        e = ndl / dsq
        s = 0.0
        if ks > 0.0:
            hxv = lx / dd + vx
            hyv = ly / dd + vy
            hzv = lz / dd + vz
            hn = math.sqrt(hxv * hxv + hyv * hyv + hzv * hzv)
            ndh = max((nrm[0] * hxv + nrm[1] * hyv + nrm[2] * hzv) / max(hn, 1e-12), 0.0)
            s = ks * ndh ** shin * e
        d0 += e * lights[li, 3]
        d1 += e * lights[li, 4]
        d2_ += e * lights[li, 5]
        s0 += s * lights[li, 3]
        s1 += s * lights[li, 4]
        s2 += s * lights[li, 5]
        if e * lights[li, 7] > best_e:
            best_e = e * lights[li, 7]
            best = li
            best_dw = e
            best_sw = s
    if best >= 0 and best_e > 0.02:  # no shadow ray where the light adds < 2 grey levels a channel (ceilings)
        ox = hx + nrm[0] * 1e-4
        oy = hy + nrm[1] * 1e-4
        oz = hz + nrm[2] * 1e-4
        t, h, _ = nearest(ox, oy, oz, lights[best, 0] - ox, lights[best, 1] - oy, lights[best, 2] - oz, A, 1.0)
        if h != -1:
            d0 -= best_dw * lights[best, 3]
            d1 -= best_dw * lights[best, 4]
            d2_ -= best_dw * lights[best, 5]
            s0 -= best_sw * lights[best, 3]
            s1 -= best_sw * lights[best, 4]
            s2 -= best_sw * lights[best, 5]
    rgb[0] = rgb[0] * (sc[1] + d0) + s0
    rgb[1] = rgb[1] * (sc[1] + d1) + s1
    rgb[2] = rgb[2] * (sc[1] + d2_) + s2


@jit
def trace(ox, oy, oz, dx, dy, dz, A, rgb, nrm, shade):  # pragma: no cover - compiled
    """Nearest hit along o + t·d: (t or −1, instance id); rgb filled when ``shade``."""
    t, hit, part = nearest(ox, oy, oz, dx, dy, dz, A, 1e30)
    if hit == -1:
        for c in range(3):
            rgb[c] = A[10][3 + c]
        return -1.0, 0
    if not shade:
        return t, (A[5][hit] if hit >= 0 else 0)
    ident = surface(ox, oy, oz, dx, dy, dz, t, hit, part, A, rgb, nrm)
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    ks = A[12][hit, 26] if hit >= 0 else 0.0
    shin = A[12][hit, 27] if hit >= 0 else 1.0
    light(ox + t * dx, oy + t * dy, oz + t * dz, nrm, -dx / n, -dy / n, -dz / n, ks, shin, A, rgb)
    return t, ident


@jit
def pixel(r, c, intr, cam, A, rgb, nrm, shade):  # pragma: no cover - compiled
    xn = (c - intr[2]) / intr[0]
    yn = (r - intr[3]) / intr[1]
    dx = cam[6] + xn * cam[0] + yn * cam[3]
    dy = cam[7] + xn * cam[1] + yn * cam[4]
    dz = cam[8] + xn * cam[2] + yn * cam[5]
    return trace(cam[9], cam[10], cam[11], dx, dy, dz, A, rgb, nrm, shade)


@jit
def _row(r, c0, c1, stride, intr, cam, A, bgr, depth, ids, rgb, nrm):  # pragma: no cover - compiled
    for c in range(c0, c1, stride):
        t, ident = pixel(r, c, intr, cam, A, rgb, nrm, True)
        for k in range(3):
            v = rgb[2 - k] * 255.0
            bgr[r, c, k] = 0 if v < 0 else (255 if v > 255 else np.uint8(v))
        mm = t * 1000.0
        depth[r, c] = np.uint16(round(mm)) if (t > 0 and mm < 65535.0) else 0
        ids[r, c] = ident


@nb.njit(cache=True, nogil=True, parallel=True)
def render_rect(intr, cam, r0, r1, c0, c1, stride, A, bgr, depth, ids):  # pragma: no cover - compiled
    nr = (r1 - r0 + stride - 1) // stride
    for i in nb.prange(nr):
        _row(r0 + i * stride, c0, c1, stride, intr, cam, A, bgr, depth, ids, np.zeros(3), np.zeros(3))


@nb.njit(cache=True, nogil=True)
def render_rect_serial(intr, cam, r0, r1, c0, c1, stride, A, bgr, depth, ids):  # pragma: no cover - compiled
    rgb = np.zeros(3)
    nrm = np.zeros(3)
    for r in range(r0, r1, stride):
        _row(r, c0, c1, stride, intr, cam, A, bgr, depth, ids, rgb, nrm)


@nb.njit(cache=True, nogil=True, parallel=True)
def depth_batch(intr, cams, H, W, stride, A, out):  # pragma: no cover - compiled
    for p in nb.prange(cams.shape[0]):
        rgb = np.zeros(3)
        nrm = np.zeros(3)
        for i in range(out.shape[1]):
            for j in range(out.shape[2]):
                t, _ = pixel(i * stride, j * stride, intr, cams[p], A, rgb, nrm, False)
                mm = t * 1000.0
                out[p, i, j] = np.uint16(round(mm)) if (t > 0 and mm < 65535.0) else 0


@nb.njit(cache=True, nogil=True, parallel=True)
def visible_pixels(intr, cams, rects, want, A, out):  # pragma: no cover - compiled
    for j in nb.prange(cams.shape[0]):
        rgb = np.zeros(3)
        nrm = np.zeros(3)
        cnt = 0
        rmin = 1 << 30
        rmax = -1
        cmin = 1 << 30
        cmax = -1
        for r in range(rects[j, 0], rects[j, 1]):
            for c in range(rects[j, 2], rects[j, 3]):
                _, ident = pixel(r, c, intr, cams[j], A, rgb, nrm, False)
                if ident == want[j]:
                    cnt += 1
                    rmin = min(rmin, r)
                    rmax = max(rmax, r)
                    cmin = min(cmin, c)
                    cmax = max(cmax, c)
        out[j, 0] = cnt
        out[j, 1] = rmin
        out[j, 2] = rmax
        out[j, 3] = cmin
        out[j, 4] = cmax
