"""Ray casting against the baked heightfield and the analytic cylinders.

Rays are ``o + t d`` with ``d`` the world direction of a camera ray of unit camera-z, so the
ray parameter ``t`` of a hit is its z-depth. The heightfield hit is the first root of
``f(t) = o_z + t d_z - h(o_xy + t d_xy)``, found coarse to fine:

1. every ``LOWRES``-th pixel marches the whole slab between the tile's highest and lowest
   points in uniform steps and refines its first sign change;
2. every pixel marches a short interval around its low-resolution neighbours' hits
   (widened by the height of features the coarse grid may miss);
3. pixels whose short interval starts below the surface or holds no crossing (occlusion
   edges, small rocks between coarse rays) march the whole slab, finely.

A bracket ``[lo, hi]`` with ``f(lo) > 0 >= f(hi)`` is then refined by safeguarded regula falsi.
:func:`reference_hit` is the slow obvious version (float64, tiny steps) that the tests use.
"""

from __future__ import annotations

import cv2
import numpy as np

LEVELS = (8, 2, 1)  # coarse-to-fine: every 8th pixel, every 2nd, all
NEAR = 0.05          # metres: nothing is closer than the camera housing's port
ON_SURFACE_M = 0.0004  # an interpolated hit this close to the surface (in height) is kept


REMAP_COLS = 4096  # row length of the maps of long 1-D lookups (remap takes < 32767 columns)


def _remap(src: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Bilinear lookup of ``src`` at fractional (column, row) maps of any shape.

    Long or 1-D maps are viewed as rows of ``REMAP_COLS`` plus one short row for the rest,
    remapped straight into the output (no padded copies of the maps).
    """
    shape = gx.shape
    if gx.ndim == 2 and shape[1] <= 32000:
        return cv2.remap(src, gx, gy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    gx = np.ascontiguousarray(gx).reshape(-1)
    gy = np.ascontiguousarray(gy).reshape(-1)
    n = gx.size
    out = np.empty((n,) + src.shape[2:], src.dtype)
    m = n - n % REMAP_COLS
    ch = src.shape[2:]
    if m:
        cv2.remap(src, gx[:m].reshape(-1, REMAP_COLS), gy[:m].reshape(-1, REMAP_COLS), cv2.INTER_LINEAR,
                  dst=out[:m].reshape((-1, REMAP_COLS) + ch), borderMode=cv2.BORDER_REPLICATE)
    if m < n:
        cv2.remap(src, gx[m:].reshape(1, -1), gy[m:].reshape(1, -1), cv2.INTER_LINEAR,
                  dst=out[m:].reshape((1, -1) + ch), borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(shape + ch)


def _mask(cond: np.ndarray) -> np.ndarray:
    """All-ones / all-zeros uint32 words from a boolean array, for :func:`_sel`."""
    return np.negative(cond.view(np.int8), dtype=np.int32).view(np.uint32)


def _sel(mask: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.where(cond, a, b)`` for float32 arrays of one shape, exactly (bit for bit), with
    ``mask = _mask(cond)``: bit operations, no branches. ``np.where`` mispredicts on the
    unordered masks of root finding and is three to four times slower."""
    bu = b.view(np.uint32)
    x = np.bitwise_xor(a.view(np.uint32), bu)
    x &= mask
    x ^= bu
    return x.view(np.float32)


def _leading(neg: np.ndarray) -> np.ndarray:
    """Per column of a (steps, n) boolean array, the index of its first True (``steps`` if
    none), as int64. A short loop over the rows: much faster than ``argmax`` on axis 0."""
    seen = np.zeros(neg.shape[1], bool)
    count = np.zeros(neg.shape[1], np.int64)
    for row in neg:
        seen |= row
        count += ~seen
    return count


def sample(tile, src: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear sample of a tile grid (height, normal or material) at world points."""
    gx, gy = tile.grid_coords(x, y)
    return _remap(src, gx, gy)


class _Rays:
    """Rays in the tile's grid units (x, y in grid cells; z in metres), float32 (N,) arrays."""

    def __init__(self, ox, oy, oz, dx, dy, dz, tile):
        self.ox, self.oy, self.oz = np.float32(ox), np.float32(oy), np.float32(oz)
        self.dx, self.dy, self.dz = dx, dy, dz
        self.tile = tile

    @classmethod
    def make(cls, o, dx, dy, dz, tile) -> _Rays:
        inv = np.float32(1.0 / tile.res)
        return cls((o[0] - tile.x0) / tile.res, (o[1] - tile.y0) / tile.res, o[2],
                   (dx * inv).astype(np.float32).ravel(), (dy * inv).astype(np.float32).ravel(),
                   np.ascontiguousarray(dz, np.float32).ravel(), tile)

    def subset(self, idx) -> _Rays:
        return _Rays(self.ox, self.oy, self.oz, self.dx[idx], self.dy[idx], self.dz[idx], self.tile)

    @property
    def n(self) -> int:
        return len(self.dz)

    def f(self, t):
        """Height of the ray above the surface at parameter ``t`` ((n,) or (steps, n))."""
        return (self.oz + t * self.dz) - _remap(self.tile.height, self.ox + t * self.dx, self.oy + t * self.dy)

    def length(self):
        """3-D length of the direction vectors (metres per unit t)."""
        r = self.tile.res
        return np.sqrt((self.dx * r) ** 2 + (self.dy * r) ** 2 + self.dz ** 2)


def _slab(rays: _Rays, t_max: float):
    """Per ray: the parameter interval where the ray is between the tile's top and bottom."""
    tile = rays.tile
    dz = rays.dz
    down = dz < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.where(down, (rays.oz - tile.hmax) / -dz, np.inf)
        t1 = np.where(down, (rays.oz - tile.hmin) / -dz, np.inf)
    t0 = np.maximum(t0, NEAR)
    t1 = np.minimum(t1, t_max)
    ok = down & (t0 < t1)
    return t0.astype(np.float32), t1.astype(np.float32), ok


def _march(rays: _Rays, ta, tb, n_steps: int, chunk: int = 6):
    """First sign change of f on ``n_steps`` uniform steps over ``[ta, tb]``.

    Returns ``lo, hi, flo, fhi`` (the bracket and f there), ``found`` and ``inside`` (f(ta) <= 0).
    Rays drop out as soon as they cross; the rest go on ``chunk`` steps at a time.
    """
    f0 = rays.f(ta)
    inside = f0 <= 0
    lo, hi = ta.copy(), tb.copy()
    flo, fhi = f0.copy(), np.zeros_like(f0)
    t_prev, f_prev = ta.copy(), f0.copy()
    found = np.zeros(rays.n, bool)
    active = np.flatnonzero(~inside)
    step = ((tb - ta) / np.float32(n_steps)).astype(np.float32)
    k = 0
    while k < n_steps and active.size:
        sub = rays.subset(active) if active.size < rays.n else rays
        ks = np.arange(k + 1, min(k + chunk, n_steps) + 1, dtype=np.float32)[:, None]
        t = ta[active][None, :] + ks * step[active][None, :]
        fv = sub.f(t)
        na = t.shape[1]
        lead = _leading(fv <= 0)
        any_neg = lead < t.shape[0]
        cols = np.flatnonzero(any_neg)
        first = lead[cols]
        hit = active[cols]
        tf, ff = t.reshape(-1), fv.reshape(-1)
        at = first * na + cols
        hi[hit] = tf[at]
        fhi[hit] = ff[at]
        inner = _mask(first > 0)
        before = np.maximum(at - na, cols)
        lo[hit] = _sel(inner, tf[before], t_prev[hit])
        flo[hit] = _sel(inner, ff[before], f_prev[hit])
        found[hit] = True
        rest = np.flatnonzero(~any_neg)
        last = (t.shape[0] - 1) * na + rest
        t_prev[active[rest]] = tf[last]
        f_prev[active[rest]] = ff[last]
        active = active[rest]
        k += chunk
    return lo, hi, flo, fhi, found, inside


def _refine(rays: _Rays, lo, hi, flo, fhi, iters: int = 3):
    """Safeguarded regula falsi on brackets with f(lo) > 0 >= f(hi)."""
    for _ in range(iters):
        w = hi - lo
        denom = flo - fhi
        t = np.where(denom > 1e-9, lo + w * flo / np.maximum(denom, 1e-9), lo + 0.5 * w)
        t = np.clip(t, lo + 0.1 * w, hi - 0.1 * w)
        ft = rays.f(t)
        pos = _mask(ft > 0)
        lo, flo, hi, fhi = _sel(pos, t, lo), _sel(pos, ft, flo), _sel(pos, hi, t), _sel(pos, fhi, ft)
    denom = flo - fhi
    return np.where(denom > 1e-9, lo + (hi - lo) * flo / np.maximum(denom, 1e-9), 0.5 * (lo + hi))


def _illinois(rays: _Rays, lo, hi, flo, fhi, iters: int):
    """Illinois-modified regula falsi on whole arrays (meaningful where f(lo) > 0 >= f(hi));
    converges superlinearly where plain regula falsi stalls on one side."""
    tiny = np.float32(1e-9)
    half = np.float32(0.5)
    kept_lo = np.zeros(lo.shape, bool)
    kept_hi = np.zeros(lo.shape, bool)
    for _ in range(iters):
        frac = np.clip(flo / np.maximum(flo - fhi, tiny), 0.0, 1.0)
        tm = lo + (hi - lo) * frac
        fm = rays.f(tm)
        pos = fm > 0
        # Keep the bracket; halve the f of an endpoint retained twice in a row (times 1 or
        # 0.5: exact, and branch-free).
        flo = flo * (np.float32(1) - half * (kept_lo & ~pos))
        fhi = fhi * (np.float32(1) - half * (kept_hi & pos))
        m = _mask(pos)
        lo, flo, hi, fhi = _sel(m, tm, lo), _sel(m, fm, flo), _sel(m, hi, tm), _sel(m, fhi, fm)
        kept_lo, kept_hi = ~pos, pos
    return lo + (hi - lo) * np.clip(flo / np.maximum(flo - fhi, tiny), 0.0, 1.0)


def _solve(rays: _Rays, ta, tb, n_steps: int, out: np.ndarray, idx: np.ndarray, chunk: int = 6):
    """March + refine rays ``idx`` (of ``out``); returns the indices not resolved (start inside
    the surface or no crossing)."""
    sub = rays.subset(idx)
    lo, hi, flo, fhi, found, inside = _march(sub, ta, tb, n_steps, chunk)
    if found.any():
        fs = np.flatnonzero(found)
        out[idx[fs]] = _refine(sub.subset(fs), lo[fs], hi[fs], flo[fs], fhi[fs])
    return idx[~found | inside], idx[inside]


def heightfield_depth(o, d_world, tile, t_max: float, fx: float = 500.0) -> np.ndarray:
    """z-depth of the first heightfield hit of world rays; ``inf`` where none.

    ``d_world``: the rays' world directions as three (H, W) float32 planes (x, y, z), for
    camera rays of unit camera-z. ``fx`` (pixels) sets how tall a feature may be that the
    coarse rays step over unseen.
    """
    H, W = d_world[0].shape
    big = np.float32(1e6)
    t_prev = None
    f_prev = None
    for f in LEVELS:
        dl = [p[f // 2::f, f // 2::f] for p in d_world] if f > 1 else d_world
        h, w = dl[0].shape
        rays = _Rays.make(o, *dl, tile)
        t0, t1, ok = _slab(rays, t_max)
        out = np.full(h * w, np.inf, np.float32)
        if t_prev is None:
            unresolved = [np.flatnonzero(ok)]
        else:
            unresolved = _from_coarse(rays, t0, t1, ok, t_prev, f_prev, f, h, w, fx, t_max, big, out)
        # Whatever the coarse level could not bound: the whole slab, finely.
        idx = np.concatenate(unresolved)
        if idx.size:
            span = (t1[idx] - t0[idx]) * rays.subset(idx).length()
            n = int(np.clip(np.ceil(np.percentile(span, 99) / 0.02), 8, 400))
            _, inside = _solve(rays, t0[idx], t1[idx], n, out, idx)
            out[inside] = t0[inside]
        t_prev = np.where(np.isfinite(out), out, big).reshape(h, w)
        f_prev = f
    return np.where(t_prev >= big, np.inf, t_prev).astype(np.float32)


def _from_coarse(rays, t0, t1, ok, tc, fc, f, h, w, fx, t_max, big, out):
    """Solve the rays of a finer level in short intervals around the bilinear interpolation
    of the coarser level's hits ``tc`` (sampled every ``fc`` pixels); returns the rays left."""
    hc, wc = tc.shape
    yc = (f // 2 + f * np.arange(h) - fc // 2) / fc
    xc = (f // 2 + f * np.arange(w) - fc // 2) / fc
    i0 = np.clip(np.floor(yc).astype(int), 0, max(hc - 2, 0))
    j0 = np.clip(np.floor(xc).astype(int), 0, max(wc - 2, 0))
    i1 = np.minimum(i0 + 1, hc - 1)
    j1 = np.minimum(j0 + 1, wc - 1)
    fy = np.clip(yc - i0, 0, 1).astype(np.float32)[:, None]
    fxx = np.clip(xc - j0, 0, 1).astype(np.float32)[None, :]
    r0, r1 = tc[i0], tc[i1]
    t00, t01 = r0[:, j0], r0[:, j1]
    t10, t11 = r1[:, j0], r1[:, j1]
    tmin = np.minimum(np.minimum(t00, t01), np.minimum(t10, t11)).ravel()
    tmax = np.maximum(np.maximum(t00, t01), np.maximum(t10, t11)).ravel()
    bil = ((1 - fy) * ((1 - fxx) * t00 + fxx * t01) + fy * ((1 - fxx) * t10 + fxx * t11)).ravel()
    twist = np.abs(t00 - t01 - t10 + t11).ravel()
    # Relief that the coarse rays can step over unseen: as tall as 40 % of their spacing on
    # the ground (rocks here are at most that steep at their scale).
    miss_h = np.float32(0.01) + np.float32(0.4 * fc / fx) * np.minimum(tmin, t_max)
    margin = np.minimum(miss_h / np.maximum(-rays.dz, 0.05), 0.8).astype(np.float32)
    slack = margin + twist + np.float32(0.004) * bil
    all_hit = tmax < big
    cand = ok & (tmin < big)
    if f == 1:
        # Last level, where the coarse neighbours agree (relief narrower than their spacing,
        # two pixels, may be stepped over here; everything wider was seen by them):
        # 1. the interpolated hit itself, where it lies on the surface within ON_SURFACE_M;
        smooth = cand & all_hit & (twist < 0.02 * bil)
        fi = rays.f(bil)
        done = smooth & (np.abs(fi) < ON_SURFACE_M)
        di = np.flatnonzero(done)  # (index arrays: boolean masks this unordered are slow)
        out[di] = bil[di]
        cand &= ~done
        # 2. else a tight bracket round it: halved once (keeping the first crossing), then
        #    regula falsi.
        idx = np.flatnonzero(smooth & ~done)
        if idx.size:
            sub = rays.subset(idx)
            bi, tw = bil[idx], twist[idx]
            e = tw + np.float32(0.003) * bi + np.float32(0.002)
            ta2 = np.maximum(t0[idx], bi - e)
            tb2 = np.minimum(t1[idx], bi + e)
            tm = np.float32(0.5) * (ta2 + tb2)
            fa, fm, fb = sub.f(np.stack([ta2, tm, tb2]))
            first = fm <= 0  # the first half holds a crossing: take it (the first root)
            good = (fa > 0) & (first | (fb <= 0))
            m = _mask(first)
            lo, flo, hi, fhi = _sel(m, ta2, tm), _sel(m, fa, fm), _sel(m, tm, tb2), _sel(m, fm, fb)
            g = np.flatnonzero(good)
            out[idx[g]] = _illinois(sub, lo, hi, flo, fhi, 2)[g]
            cand[idx[g]] = False
    ta = np.maximum(t0, np.where(all_hit, bil - slack, tmin - margin))
    tb = np.minimum(t1, np.where(all_hit, bil + slack, t1))
    unresolved = [np.flatnonzero(ok & (tmin < big) & cand & ~(ta < tb))]
    cand &= ta < tb
    span = (tb - ta) * rays.length()
    # Steps of at most 3 cm: 3, 6, 12 or 24 of them (candidates' spans are finite).
    group = (span >= np.float32(0.09)).view(np.int8) + (span >= np.float32(0.18)).view(np.int8) \
        + (span >= np.float32(0.36)).view(np.int8)
    for g, n in enumerate((3, 6, 12, 24)):
        idx = np.flatnonzero(cand & (group == g))
        if idx.size:
            bad, _ = _solve(rays, ta[idx], tb[idx], n, out, idx, chunk=n)
            unresolved.append(bad)
    return unresolved


def _screen_box(cyl, R, o, K, H, W, t_max):
    """Pixel window (rows, cols slices) that holds the cylinder's image, or None if unseen.

    The axis is sampled densely; the image of each sample, padded by the projected radius,
    bounds the image of the surface around it (the image of a straight axis is a straight
    line, so the samples' box covers it between them).
    """
    s = np.linspace(0, cyl.length, max(int(cyl.length / 0.2), 2) + 1)
    pc = (cyl.a[None] + s[:, None] * cyl.u[None] - o) @ R
    if (np.linalg.norm(pc, axis=1) < cyl.radius + 0.6).any():
        return slice(0, H), slice(0, W)  # passes by the lens
    z = pc[:, 2]
    front = (z > cyl.radius + 0.05) & (z < t_max + cyl.radius)
    if not front.any():
        return None
    zf = z[front]
    u = K[0, 0] * pc[front, 0] / zf + K[0, 2]
    v = K[1, 1] * pc[front, 1] / zf + K[1, 2]
    pad = K[0, 0] * (cyl.radius * 1.2 + 0.25) / (zf - cyl.radius) + 2
    c0 = int(np.clip(np.floor((u - pad).min()), 0, W))
    c1 = int(np.clip(np.ceil((u + pad).max()) + 1, 0, W))
    r0 = int(np.clip(np.floor((v - pad).min()), 0, H))
    r1 = int(np.clip(np.ceil((v + pad).max()) + 1, 0, H))
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def cylinder_hits(o, d_world, cylinders, t_max: float, R=None, K=None):
    """Nearest outside hit of each ray with any cylinder (``d_world``: three (H, W) planes).

    With the camera rotation ``R`` and matrix ``K``, only the window where a cylinder can
    appear is computed. Returns ``t`` (H, W) (inf where none), ``which`` (H, W) int16 (index,
    -1 none) and ``axial`` (H, W): the hit's distance along the axis from ``a``.
    """
    H, W = d_world[0].shape
    t_best = np.full((H, W), np.inf, np.float32)
    which = np.full((H, W), -1, np.int16)
    axial = np.zeros((H, W), np.float32)
    o = np.asarray(o, np.float64)
    for i, cyl in enumerate(cylinders):
        # Skip members that cannot be within range.
        ap = o - cyl.a
        s = np.clip(ap @ cyl.u, 0, cyl.length)
        if np.linalg.norm(ap - s * cyl.u) - cyl.radius > t_max * 1.8:
            continue
        win = (slice(0, H), slice(0, W)) if R is None else _screen_box(cyl, R, o, K, H, W, t_max)
        if win is None:
            continue
        dx, dy, dz = (p[win] for p in d_world)
        u = cyl.u.astype(np.float32)
        w = (o - cyl.a).astype(np.float32)
        du = u[0] * dx + u[1] * dy + u[2] * dz
        px, py, pz = dx - du * u[0], dy - du * u[1], dz - du * u[2]
        wu = float(w @ u)
        wp = w - wu * u
        A = px * px + py * py + pz * pz
        B = 2 * (px * wp[0] + py * wp[1] + pz * wp[2])
        C = float(wp @ wp) - cyl.radius ** 2
        if C <= 0:
            continue  # the camera is inside the member
        disc = B * B - 4 * A * C
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A)
        ax = wu + t * du
        good = (disc > 0) & (t > NEAR) & (t < t_best[win]) & (ax >= 0) & (ax <= cyl.length)
        t_best[win] = np.where(good, t, t_best[win])
        which[win] = np.where(good, np.int16(i), which[win])
        axial[win] = np.where(good, ax, axial[win])
    return t_best, which, axial


def reference_hit(o, d, tile, t_max: float, step: float = 0.0005) -> float:
    """Slow obvious reference: the first heightfield hit of one ray by tiny steps (``step``
    metres along the ray) and linear interpolation in the last one. Heights come from the
    same bilinear lookup as the renderer's (OpenCV's, with its 1/32-cell weights), so both
    solve for the same surface. Returns the z-depth or ``inf``."""
    o = np.asarray(o, np.float64)
    d = np.asarray(d, np.float64)
    dt = step / np.linalg.norm(d)
    t = np.arange(NEAR, t_max, dt)
    p = o[None] + t[:, None] * d[None]
    gx = ((p[:, 0] - tile.x0) / tile.res).astype(np.float32)
    gy = ((p[:, 1] - tile.y0) / tile.res).astype(np.float32)
    f = p[:, 2] - _remap(tile.height, gx, gy).astype(np.float64)
    neg = np.flatnonzero(f <= 0)
    if neg.size == 0:
        return np.inf
    k = neg[0]
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + dt * f[k - 1] / (f[k - 1] - f[k]))
