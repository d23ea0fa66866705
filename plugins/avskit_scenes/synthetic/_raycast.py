"""numba kernels of :mod:`avskit_scenes.synthetic.render` (imported lazily: importing this module imports numba)."""
import math

import numba as nb
import numpy as np

jit = nb.njit(cache=True, nogil=True)

@jit
def hash01(a, b):  # pragma: no cover - compiled
    h = (a * 73856093) ^ (b * 19349663) ^ 0x5bd1e995
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF) / 16777216.0

@jit
def texture(kind, seed, u, v, su, sv, out):  # pragma: no cover - compiled
    # out holds the base colour on entry; modulated in place
    if kind == 2:  # object: label-like pattern in face-normalised coordinates
        un = u / su
        vn = v / sv
        pat = int(hash01(seed, 1) * 4.0)
        f = 2.0 + int(hash01(seed, 2) * 5.0)
        r2 = hash01(seed, 3)
        g2 = hash01(seed, 4)
        b2 = hash01(seed, 5)
        if pat == 0:
            s = math.floor(vn * f) % 2 == 0
        elif pat == 1:
            s = math.floor(un * f) % 2 == 0
        elif pat == 2:
            s = (math.floor(un * f) + math.floor(vn * f)) % 2 == 0
        else:
            s = abs(vn - 0.5) < 0.18 + 0.1 * hash01(seed, 6)
        if s:
            out[0] = r2
            out[1] = g2
            out[2] = b2
        # a thin dark band near the top: caps/lids
        if vn > 0.9:
            out[0] *= 0.5
            out[1] *= 0.5
            out[2] *= 0.5
    elif kind == 1:  # furniture: wood grain / panel lines
        g = 0.85 + 0.15 * math.sin(u * 23.0 + 4.0 * math.sin(v * 3.1 + seed))
        for c in range(3):
            out[c] *= g
    elif kind == 0:  # wall: faint large-scale blotches
        g = 0.94 + 0.06 * math.sin(u * 1.7 + seed) * math.sin(v * 2.3 + 0.5 * seed)
        for c in range(3):
            out[c] *= g

@jit
def slab(ox, oy, oz, dx, dy, dz, lo, hi, b):  # pragma: no cover - compiled
    """Ray o + t·d against box b (slab test): (hit at all, t in, t out, axis of entry, sign of
    the entry face's normal)."""
    t0 = -1e30
    t1 = 1e30
    ax = 0
    sg = 0.0
    for a in range(3):
        o = ox if a == 0 else (oy if a == 1 else oz)
        d = dx if a == 0 else (dy if a == 1 else dz)
        if abs(d) < 1e-15:
            if o < lo[b, a] or o > hi[b, a]:
                return False, t0, t1, ax, sg
        else:
            ta = (lo[b, a] - o) / d
            tb = (hi[b, a] - o) / d
            s = -1.0
            if ta > tb:
                ta, tb = tb, ta
                s = 1.0
            if ta > t0:
                t0 = ta
                ax = a
                sg = s
            if tb < t1:
                t1 = tb
    return True, t0, t1, ax, sg


@jit
def trace(ox, oy, oz, dx, dy, dz, lo, hi, col, tex, kind, iid, g0, gshape, cs, ci, sc, rgb):
    """Nearest hit along o + t·d (t in units of d); returns (t, instance id); rgb filled."""  # pragma: no cover
    wall_h = sc[0]
    t_best = 1e30
    hit = -1  # −1 nothing, −2 floor, −3 ceiling, ≥ 0 box index
    hit_axis = 0
    if dz < -1e-12:
        t = -oz / dz
        if t < t_best:
            t_best = t
            hit = -2
    elif dz > 1e-12:
        t = (wall_h - oz) / dz
        if t < t_best:
            t_best = t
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
    if abs(dx) > 1e-12:
        tdx = cell / abs(dx)
        tmx = ((cx + 1 - px) if dx > 0 else (px - cx)) * tdx
    else:
        tdx = 1e30
        tmx = 1e30
    if abs(dy) > 1e-12:
        tdy = cell / abs(dy)
        tmy = ((cy + 1 - py) if dy > 0 else (py - cy)) * tdy
    else:
        tdy = 1e30
        tmy = 1e30
    t_cell_in = 0.0
    while 0 <= cx < gw and 0 <= cy < gh and t_cell_in < t_best:
        c = cy * gw + cx
        for q in range(cs[c], cs[c + 1]):
            b = ci[q]
            ok, t0, t1, ax, sg = slab(ox, oy, oz, dx, dy, dz, lo, hi, b)
            if ok and t0 <= t1 and t0 > 1e-6 and t0 < t_best:
                t_best = t0
                hit = b
                hit_axis = ax
        if tmx < tmy:
            t_cell_in = tmx
            tmx += tdx
            cx += stepx
        else:
            t_cell_in = tmy
            tmy += tdy
            cy += stepy
    if hit == -1:
        rgb[0] = 0.0
        rgb[1] = 0.0
        rgb[2] = 0.0
        return -1.0, 0
    hx = ox + t_best * dx
    hy = oy + t_best * dy
    hz = oz + t_best * dz
    nx = 0.0
    ny = 0.0
    nz = 0.0
    if hit == -2:
        nz = 1.0
        plank = math.floor(hy / 0.18)
        g = 0.8 + 0.25 * hash01(int(plank) + 1000, 7) + 0.05 * math.sin(hx * 9.0 + plank)
        rgb[0] = sc[9] * g
        rgb[1] = sc[10] * g
        rgb[2] = sc[11] * g
        ident = 0
    elif hit == -3:
        nz = -1.0
        rgb[0] = sc[12]
        rgb[1] = sc[13]
        rgb[2] = sc[14]
        ident = 0
    else:
        # the face's normal points against the ray on the entering axis
        if hit_axis == 0:
            nx = -1.0 if dx > 0 else 1.0
            u = hy - lo[hit, 1]
            v = hz - lo[hit, 2]
            su = hi[hit, 1] - lo[hit, 1]
            sv = hi[hit, 2] - lo[hit, 2]
        elif hit_axis == 1:
            ny = -1.0 if dy > 0 else 1.0
            u = hx - lo[hit, 0]
            v = hz - lo[hit, 2]
            su = hi[hit, 0] - lo[hit, 0]
            sv = hi[hit, 2] - lo[hit, 2]
        else:
            nz = -1.0 if dz > 0 else 1.0
            u = hx - lo[hit, 0]
            v = hy - lo[hit, 1]
            su = hi[hit, 0] - lo[hit, 0]
            sv = hi[hit, 1] - lo[hit, 1]
        rgb[0] = col[hit, 0]
        rgb[1] = col[hit, 1]
        rgb[2] = col[hit, 2]
        texture(kind[hit], tex[hit], u, v, max(su, 1e-6), max(sv, 1e-6), rgb)
        ident = iid[hit]
    lam = -(nx * sc[3] + ny * sc[4] + nz * sc[5])
    if lam < 0.0:
        lam = 0.15 * -lam  # back side: a little bounce light
    shade = (sc[1] + sc[2] * lam) / (1.0 + 0.02 * t_best)
    for c in range(3):
        rgb[c] = rgb[c] * shade * sc[6 + c]
    return t_best, ident

@jit
def pixel(r, c, fx, fy, cxp, cyp, cam, lo, hi, col, tex, kind, iid, g0, gshape, cs, ci, sc, rgb):
    """Cast the ray of pixel (row r, column c): returns (depth m or −1, id)."""  # pragma: no cover
    xn = (c - cxp) / fx
    yn = (r - cyp) / fy
    # d = fwd + xn·right + yn·down (forward component 1 → t is the z-depth)
    dx = cam[6] + xn * cam[0] + yn * cam[3]
    dy = cam[7] + xn * cam[1] + yn * cam[4]
    dz = cam[8] + xn * cam[2] + yn * cam[5]
    return trace(cam[9], cam[10], cam[11], dx, dy, dz, lo, hi, col, tex, kind, iid, g0, gshape, cs, ci,
                 sc, rgb)

@nb.njit(cache=True, nogil=True, parallel=True)
def render_rect(intr, cam, r0, r1, c0, c1, stride, lo, hi, col, tex, kind, iid, g0, gshape, cs, ci, sc,
                bgr, depth, ids):  # pragma: no cover - compiled
    nr = (r1 - r0 + stride - 1) // stride
    for i in nb.prange(nr):
        r = r0 + i * stride
        rgb = np.zeros(3)
        for c in range(c0, c1, stride):
            t, ident = pixel(r, c, intr[0], intr[1], intr[2], intr[3], cam, lo, hi, col, tex, kind, iid,
                             g0, gshape, cs, ci, sc, rgb)
            for k in range(3):
                v = rgb[2 - k] * 255.0
                bgr[r, c, k] = 0 if v < 0 else (255 if v > 255 else np.uint8(v))
            mm = t * 1000.0
            depth[r, c] = np.uint16(round(mm)) if (t > 0 and mm < 65535.0) else 0
            ids[r, c] = ident

@nb.njit(cache=True, nogil=True, parallel=True)
def depth_batch(intr, cams, H, W, stride, lo, hi, col, tex, kind, iid, g0, gshape, cs, ci, sc, out):
    # out: (n, ceil(H/stride), ceil(W/stride)) uint16, pixels (i·stride, j·stride)
    n = cams.shape[0]
    for p in nb.prange(n):
        rgb = np.zeros(3)
        cam = cams[p]
        for i in range(out.shape[1]):
            r = i * stride
            for j in range(out.shape[2]):
                c = j * stride
                t, ident = pixel(r, c, intr[0], intr[1], intr[2], intr[3], cam, lo, hi, col, tex, kind,
                                 iid, g0, gshape, cs, ci, sc, rgb)
                mm = t * 1000.0
                out[p, i, j] = np.uint16(round(mm)) if (t > 0 and mm < 65535.0) else 0



@nb.njit(cache=True, nogil=True)
def render_rect_serial(intr, cam, r0, r1, c0, c1, stride, lo, hi, col, tex, kind, iid, g0, gshape, cs, ci, sc,
                       bgr, depth, ids):  # pragma: no cover - compiled
    rgb = np.zeros(3)
    for r in range(r0, r1, stride):
        for c in range(c0, c1, stride):
            t, ident = pixel(r, c, intr[0], intr[1], intr[2], intr[3], cam, lo, hi, col, tex, kind, iid,
                             g0, gshape, cs, ci, sc, rgb)
            for k in range(3):
                v = rgb[2 - k] * 255.0
                bgr[r, c, k] = 0 if v < 0 else (255 if v > 255 else np.uint8(v))
            mm = t * 1000.0
            depth[r, c] = np.uint16(round(mm)) if (t > 0 and mm < 65535.0) else 0
            ids[r, c] = ident


@nb.njit(cache=True, nogil=True, parallel=True)
def visible_pixels(intr, cams, rects, want, lo, hi, col, tex, kind, iid, g0, gshape, cs, ci, sc, out):
    # per job j: count and bounding rows/cols of the pixels of rects[j] (r0, r1, c0, c1; half-open)
    # whose first hit is instance want[j] → out[j] = (count, rmin, rmax, cmin, cmax)
    for j in nb.prange(cams.shape[0]):
        rgb = np.zeros(3)
        cnt = 0
        rmin = 1 << 30
        rmax = -1
        cmin = 1 << 30
        cmax = -1
        for r in range(rects[j, 0], rects[j, 1]):
            for c in range(rects[j, 2], rects[j, 3]):
                t, ident = pixel(r, c, intr[0], intr[1], intr[2], intr[3], cams[j], lo, hi, col, tex, kind, iid,
                                 g0, gshape, cs, ci, sc, rgb)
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
