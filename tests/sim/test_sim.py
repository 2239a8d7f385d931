"""The synthetic footage: ground truth that agrees with the rendered pixels.

Small frames and few of them (the whole file runs in well under a minute on two cores); no
mocks: every test renders with the real renderer.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from marinesnow.clips import video
from marinesnow.errors import UserError
from marinesnow.sim import DEFAULTS, Recording, raycast, resolve_spec, simulate_recording
from marinesnow.sim.camera import read_tum
from marinesnow.sim.gusts import gust_series
from marinesnow.sim.noise import gaussian_field, normal_table
from marinesnow.sim.snow import STAMPS, Particles, footprint_radius, power_law_cdf, sample_diameters, splat

REPO = Path(__file__).resolve().parents[2]

TINY = {"width": 96, "height": 64, "duration_s": 0.4, "max_range_m": 5.0, "depth_every": 2,
        "start_x_m": 34, "snow": {"density_per_m3": 600}}


def rotation_angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


@pytest.fixture(scope="module")
def tiny_recording(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("sim") / "tiny"
    meta = simulate_recording(TINY, out, "tiny")
    return out, meta


# ---------------------------------------------------------------------------- outputs


def test_outputs_are_complete_and_consistent(tiny_recording):
    out, meta = tiny_recording
    n = meta["frame_count"]
    assert n == 4
    snowy = video.read_video(out / "video.mkv")
    clean = video.read_video(out / "clean.mkv")
    assert snowy.shape == clean.shape == (n, 64, 96, 3)
    intr = json.loads((out / "intrinsics.json").read_text())
    assert (intr["width"], intr["height"]) == (96, 64)
    assert intr["fx"] > 0 and intr["cx"] == pytest.approx(47.5)
    times, poses = read_tum(out / "poses.txt")
    assert len(poses) == n and np.allclose(times, np.arange(n) / 10)
    for R, _ in poses:
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) == pytest.approx(1, abs=1e-6)
    depth = np.load(out / "depth.npz")
    assert list(depth["frames"]) == [0, 2]
    assert depth["depth"].shape == (2, 64, 96) and depth["depth"].dtype == np.float32
    snow = np.load(out / "snow.npz")
    assert snow["alpha"].shape == (n, 64, 96) and snow["alpha"].dtype == np.uint8
    assert snow["visible"].shape == (n,) and snow["particles"].shape[1] == 7
    assert np.array_equal(np.bincount(snow["particles"][:, 0].astype(int), minlength=n), snow["visible"])
    assert snow["visible"].min() > 0, "heavy snow: every frame shows particles"
    assert meta["spec"]["snow"]["density_per_m3"] == 600 and meta["seeds"]["snow"] == DEFAULTS["snow"]["seed"]


def test_rerun_is_byte_identical(tiny_recording, tmp_path):
    out, _ = tiny_recording
    again = tmp_path / "tiny"
    simulate_recording(TINY, again, "tiny")
    for name in sorted(p.name for p in out.iterdir()):
        if name in ("video.mp4", "clean.mp4"):
            continue  # lossy deliveries: below
        assert (out / name).read_bytes() == (again / name).read_bytes(), name
    # x264 through PyAV is not byte-reproducible between encodes, even on one thread (the
    # packets of two encodes of the same frames differ): the delivered H.264 copies must decode
    # to the same frames within the codec's own error, and everything lossless stays exact.
    a, b = video.read_video(out / "video.mp4").astype(float), video.read_video(again / "video.mp4").astype(float)
    assert a.shape == b.shape
    lossless = video.read_video(out / "video.mkv").astype(float)[:, : a.shape[1], : a.shape[2]]
    assert np.abs(a - b).mean() <= np.abs(a - lossless).mean()


def test_another_particle_seed_changes_only_the_snow(tiny_recording, tmp_path):
    out, _ = tiny_recording
    spec = {**TINY, "snow": {**TINY["snow"], "seed": 99}}
    other = tmp_path / "other"
    simulate_recording(spec, other, "tiny")
    assert (out / "clean.mkv").read_bytes() == (other / "clean.mkv").read_bytes()
    assert (out / "video.mkv").read_bytes() != (other / "video.mkv").read_bytes()


def test_h264_delivery_decodes_frame_exact_through_the_clip_stage(tmp_path):
    from fractions import Fraction

    from marinesnow.clips.extract import extract_clip

    spec = {**TINY, "duration_s": 2.4, "delivery": {"crf": 18, "gop": 5}}
    out = tmp_path / "rec"
    simulate_recording(spec, out, "rec")
    info = video.probe(out / "video.mp4")
    assert info.frame_count == 24 and (info.width, info.height) == (96, 64)
    lossless = video.read_video(out / "video.mkv").astype(float)
    delivered = video.read_video(out / "video.mp4")
    assert delivered.shape == lossless.shape
    # lossy (a real codec) but close: each decoded frame is nearest to its own lossless frame
    err = ((delivered.astype(float)[:, None] - lossless[None]) ** 2).mean(axis=(2, 3, 4))
    assert np.array_equal(err.argmin(1), np.arange(24)) and 0 < err.diagonal().max() < 30
    # the clean twin delivered the same way: frame for frame its lossless twin through the codec,
    # with no snow (nearer the lossless clean twin than the snowy delivery is)
    clean = video.read_video(out / "clean.mkv").astype(float)
    clean_delivered = video.read_video(out / "clean.mp4").astype(float)
    assert clean_delivered.shape == clean.shape
    err_c = ((clean_delivered[:, None] - clean[None]) ** 2).mean(axis=(2, 3, 4))
    assert np.array_equal(err_c.argmin(1), np.arange(24)) and 0 < err_c.diagonal().max() < 30
    assert err_c.diagonal().mean() < ((delivered.astype(float) - clean) ** 2).mean()
    # a clip that starts between keyframes (frames 7-18): the clip stage seeks to the keyframe
    # before, decodes forward and keeps exactly those frames, bit for bit as decoded
    clip = tmp_path / "clip.mkv"
    side = extract_clip(out / "video.mp4", Fraction(7, 10), Fraction(19, 10), clip)
    got = video.read_video(clip)
    assert side["frame_count"] == 12 and side["first_frame_index"] == 7
    assert np.array_equal(got, delivered[7:19])


def test_a_failed_render_leaves_nothing(tmp_path):
    with pytest.raises(UserError, match="snow.size_min_mm"):
        simulate_recording({**TINY, "snow": {"size_min_mm": 20.0}}, tmp_path / "bad", "bad")
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------- the snow layer


def test_snowy_frame_differs_from_its_clean_twin_only_where_particles_are():
    rec = Recording(resolve_spec(TINY))
    changed_total = 0
    for fr in rec.frames(0, 3):
        diff = np.any(fr.snowy != fr.clean, axis=-1)
        assert not diff[fr.alpha == 0].any(), "pixels without snow must be the clean twin's, bit for bit"
        # and the snow layer is not empty where particles are bright
        strong = fr.alpha > 0.05
        assert strong.any() and diff[strong].mean() > 0.9
        changed_total += diff.sum()
        # every visible particle brightens the pixel at its centre
        for u, v, *_ in fr.particles[fr.particles[:, 5] > 0.05]:
            iu, iv = int(round(u)), int(round(v))
            if 0 <= iu < 96 and 0 <= iv < 64:
                assert fr.snowy[iv, iu].astype(int).sum() > fr.clean[iv, iu].astype(int).sum()
    assert changed_total > 0


def test_hover_background_is_static_at_noise_level():
    spec = resolve_spec({**TINY, "path": "hover", "duration_s": 1.5, "width": 128, "height": 72,
                         "snow": {"density_per_m3": 300}})
    rec = Recording(spec)
    frames = list(rec.frames())
    poses = [f.pose for f in frames]
    # the camera does not move at all (jitter_px 0)...
    for R, c in poses[1:]:
        assert np.array_equal(R, poses[0][0]) and np.array_equal(c, poses[0][1])
    snowy = np.stack([f.snowy for f in frames]).astype(np.float32)
    clean = np.stack([f.clean for f in frames]).astype(np.float32)
    alpha = np.stack([f.alpha for f in frames])
    med = np.median(snowy, axis=0)
    resid = snowy - med
    away = (alpha < 1e-3)[..., None].repeat(3, -1)
    # Expected: sensor noise (std from the noise model at the pixel's level) plus the median's
    # own noise (about 1.25 sigma / sqrt(n)) plus a little lamp flicker.
    s = spec["sensor"]
    y = clean.mean(0) / 255
    sigma = np.sqrt(s["noise_shot"] * y + s["noise_read"] ** 2) * 255
    expected = np.sqrt(np.mean(sigma ** 2) * (1 + 1.57 / len(frames)))
    measured = float(resid[away].std())
    assert 0.7 * expected < measured < 1.3 * expected, (measured, expected)
    # ...and the residual is large where particles are.
    strong = (alpha > 0.05)[..., None].repeat(3, -1)
    assert strong.sum() > 50 and np.abs(resid[strong]).mean() > 3 * measured


def test_hover_jitter_stays_sub_pixel():
    spec = resolve_spec({**TINY, "path": "hover", "duration_s": 3.0, "camera": {"jitter_px": 0.3}})
    rec = Recording(spec)
    R0 = rec.poses[0][0]
    shifts = [np.radians(rotation_angle_deg(R.T @ R0)) * rec.intr.fx for R, _ in rec.poses]
    assert 0 < max(shifts) < 1.0


def test_particle_sizes_follow_the_power_law():
    rng = np.random.default_rng(0)
    d = sample_diameters(rng, 20000, 0.4e-3, 15e-3, 2.7)
    assert d.min() >= 0.4e-3 and d.max() <= 15e-3
    # Kolmogorov-Smirnov distance to the parametric CDF (critical value at 1 %: 1.63/sqrt(n))
    d.sort()
    ecdf = np.arange(1, d.size + 1) / d.size
    ks = np.abs(ecdf - power_law_cdf(d, 0.4e-3, 15e-3, 2.7)).max()
    assert ks < 1.63 / np.sqrt(d.size)
    # heavy-tailed: most tiny, a few large
    assert np.median(d) < 0.8e-3 and (d > 5e-3).mean() > 0.002
    # the maximum-likelihood slope recovers the parameter
    slopes = np.linspace(2.0, 3.4, 141)
    ll = [np.sum(np.log((s - 1) / (0.4e-3 ** (1 - s) - 15e-3 ** (1 - s))) - s * np.log(d)) for s in slopes]
    assert abs(slopes[int(np.argmax(ll))] - 2.7) < 0.05


def test_particle_population_density_sizes_and_albedo():
    p = resolve_spec({"snow": {"density_per_m3": 400, "albedo_sigma": 0.3, "albedo_median": 0.4,
                               "gusts": {"log_std": 0, "patchiness": 0}}})["snow"]
    parts = Particles(p, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert parts.cap == 1 and parts.present(1.0).all()  # steady snow: every particle, always
    # Inside the smallest cube all size classes overlap: there the full distribution holds.
    L = p["box_m"][0]
    centre = Particles.box_centre(np.zeros(3), np.array([1.0, 0, 0]), L)
    inner = np.all(np.abs(parts.wrapped(np.zeros(3), np.array([1.0, 0, 0])).T - centre) < L / 2 * 0.999, axis=1)
    n = inner.sum()
    expected = p["density_per_m3"] * L ** 3
    assert abs(n - expected) < 4 * np.sqrt(expected)
    d = np.sort(parts.diam[inner])
    ks = np.abs(np.arange(1, n + 1) / n - power_law_cdf(d, p["size_min_mm"] * 1e-3, p["size_max_mm"] * 1e-3,
                                                        p["size_slope"])).max()
    assert ks < 1.63 / np.sqrt(n)
    la = np.log(parts.albedo[parts.albedo < 1.0])
    assert abs(np.median(la) - np.log(0.4)) < 0.02 and abs(la.std() - 0.3) < 0.02


def test_snow_density_comes_in_gusts_and_patches_around_the_configured_mean():
    g = {"log_std": 0.5, "tau_s": 3.0, "patchiness": 0.0, "patch_m": 2.0}
    m = gust_series(g, 4, 100000, 0.1)
    assert abs(m.mean() - 1) < 0.05 and abs(np.log(m).std() - 0.5) < 0.03
    lag = int(3.0 / 0.1)
    x = np.log(m) - np.log(m).mean()
    assert 0.3 < np.mean(x[lag:] * x[:-lag]) / x.var() < 0.9  # correlated over seconds, not frames
    # within 20 s at 10 fps the density moves by a factor of 2-5 (every seed tried)
    ratios = [gust_series(g, s, 200, 0.1).max() / gust_series(g, s, 200, 0.1).min() for s in range(20)]
    assert np.median(ratios) > 2 and min(ratios) > 1.5 and max(ratios) < 8
    # the population follows the factor: particles present in the inner cube ~ density * m
    p = resolve_spec({"snow": {"density_per_m3": 200, "gusts": g}})["snow"]
    parts = Particles(p, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    L = p["box_m"][0]
    centre = Particles.box_centre(np.zeros(3), np.array([1.0, 0, 0]), L)
    inner = np.all(np.abs(parts.wrapped(np.zeros(3), np.array([1.0, 0, 0])).T - centre) < L / 2 * 0.999, axis=1)
    for f in (0.5, 1.0, 2.0):
        expected = 200 * f * L ** 3
        assert abs((parts.present(f) & inner).sum() - expected) < 4 * np.sqrt(expected)
    # patches: 1 m cells of the cube hold very different numbers (Poisson alone: ~+-7 %)
    p = resolve_spec({"snow": {"density_per_m3": 200, "gusts": {"log_std": 0, "patchiness": 0.6,
                                                                 "patch_m": 2.0}}})["snow"]
    parts = Particles(p, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    X = parts.wrapped(np.zeros(3), np.array([1.0, 0, 0]))
    inner = np.all(np.abs(X.T - centre) < L / 2 * 0.999, axis=1)
    on = parts.present(1.0) & inner
    cells = [(on & (X[0] >= c0) & (X[0] < c0 + 1) & (X[1] >= c1) & (X[1] < c1 + 1)).sum()
             for c0 in np.arange(-0.8, 3.2) for c1 in np.arange(-2, 2)]
    assert np.std(cells) > 4 * np.sqrt(np.mean(cells))


def test_particles_drift_in_all_directions_not_falling():
    p = resolve_spec({"snow": {"density_per_m3": 50, "current_mps": [0.0, 0.0, 0.0]}})["snow"]
    parts = Particles(p, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    start = parts.pos.copy()
    for _ in range(20):
        parts.advance(0.1)
    step = (parts.pos - start).T
    # turbulent, isotropic, slow: comparable spread on every axis; the net sinking is the
    # small configured speed, much less than the turbulent spread (not falling rain)
    spread = step.std(0)
    assert spread.min() > 0.5 * spread.max()
    sink = -p["sink_mps"] * 2.0
    assert abs(step[:, 2].mean() - sink) < 4 * spread[2] / np.sqrt(len(step))
    assert spread[2] > 3 * abs(sink)
    assert 0.005 < float(np.sqrt((step ** 2).sum(1)).mean()) < 0.1  # centimetres in 2 s


def test_particle_image_conserves_energy_and_blurs_with_defocus():
    H, W = 120, 160
    depth = np.zeros((H, W), np.float32)  # open water behind
    optics = {"aperture_m": 0.012, "focus_m": 1.6, "psf_px": 0.6}
    fx = 100.0
    zs = np.array([0.3, 0.8, 1.6, 3.0])
    diam = np.full(4, 2e-3)
    radius, r_g = footprint_radius(diam, zs, fx, optics)
    # in focus: the lens blur; away from focus the disc grows (fastest towards the camera)
    assert radius[2] == pytest.approx(np.hypot(r_g[2], 0.6))
    assert radius[0] > radius[1] > radius[2] and radius[3] > radius[2]
    a = np.array([[40.0, 60.0], [80.0, 30.0], [120.0, 60.0], [80.0, 90.0]])
    b = a + np.array([[6.0, 0.0], [0, 0], [0, 0], [0, 3.0]])  # two move during the exposure
    area = np.pi * r_g ** 2
    rad = np.array([[1.0, 0.9, 0.8], [0.5, 0.5, 0.5], [0.2, 0.3, 0.4], [2.0, 2.0, 2.0]])
    S, A, kmax = splat(a, b, radius, area, rad, zs, depth)
    assert S.sum(axis=(0, 1)) == pytest.approx((rad * area[:, None]).sum(0), rel=1e-4)
    assert A.sum() == pytest.approx(area.sum(), rel=1e-4)
    # a blurred particle's peak is lower; a moving one is smeared along its motion
    assert kmax[0] < kmax[1] < kmax[2]
    # hidden behind a surface in front of it: not drawn
    wall = np.full((H, W), 0.5, np.float32)
    S2, A2, _ = splat(a, b, radius, area, rad, zs, wall)
    assert A2.sum() == pytest.approx(area[0], rel=1e-4)  # only the particle at 0.3 m is in front


def reference_splat(a, b, radius, area, radiance, z, depth, rim):
    """Slow obvious splatting: one particle at a time, float64, every pixel of its stamp."""
    H, W = depth.shape
    S = np.zeros((H, W, 3))
    A = np.zeros((H, W))
    kmax = np.zeros(len(radius))
    for i in range(len(radius)):
        r = np.sqrt(np.float32(radius[i]) ** 2 + np.float32(0.25))
        seg = (b[i] - a[i]).astype(np.float32)
        soft = 0.6 + 0.45 * r
        size = 2 * np.ceil(r + 0.5 * soft + 0.5 * np.hypot(*seg) + 1.0) + 1
        if size > STAMPS[-1]:
            continue
        s = next(s for s in STAMPS if s >= size)
        cx, cy = np.floor(0.5 * (a[i] + b[i]).astype(np.float32)).astype(int)
        ys, xs = np.mgrid[cy - s // 2:cy + s // 2 + 1, cx - s // 2:cx + s // 2 + 1]
        q = np.stack([xs - a[i][0], ys - a[i][1]], -1)
        tt = np.clip((q @ seg) / max(seg @ seg, 1e-12), 0, 1)
        dist = np.linalg.norm(q - tt[..., None] * seg, axis=-1)
        k = np.clip((r - dist) / soft + 0.5, 0, 1)
        if r > 2.0:  # the rim of a defocused disc
            k = k * (1 + rim * np.clip((r - 2.0) / 4.0, 0, 1) * np.clip(dist / r, 0, 1) ** 4)
        k /= max(k.sum(), 1e-12)
        kmax[i] = k.max()
        for (y, x), kv in np.ndenumerate(k):
            py, px = ys[y, x], xs[y, x]
            if 0 <= py < H and 0 <= px < W and (depth[py, px] == 0 or z[i] < depth[py, px]):
                A[py, px] += kv * area[i]
                S[py, px] += kv * area[i] * radiance[i]
    return S, A, kmax


def test_splat_matches_the_slow_reference():
    rng = np.random.default_rng(5)
    H, W, n = 48, 64, 60
    a = rng.uniform([-10, -10], [W + 10, H + 10], (n, 2))
    b = a + rng.normal(0, 2, (n, 2))
    radius = np.exp(rng.uniform(np.log(0.2), np.log(9.0), n))  # a few of each stamp size
    area = rng.uniform(0.01, 3.0, n)
    rad = rng.uniform(0, 2, (n, 3))
    z = rng.uniform(0.2, 4.0, n)
    depth = np.where(rng.uniform(size=(H, W)) < 0.3, 0, rng.uniform(0.5, 3.0, (H, W))).astype(np.float32)
    S, A, kmax = splat(a, b, radius, area, rad, z, depth, rim=0.15)
    Sr, Ar, kr = reference_splat(a, b, radius, area, rad, z, depth, rim=0.15)
    assert A.sum() > 10 and (A > 0).sum() > 500  # discs of every size, on screen and off it
    # float32 kernels against float64: they differ only at the discs' edges, by ~1e-7 of a disc
    assert np.allclose(S, Sr, rtol=1e-4, atol=1e-5) and np.allclose(A, Ar, rtol=1e-4, atol=1e-5)
    assert np.allclose(kmax, kr, rtol=1e-4, atol=1e-7)


def test_elongated_particles_keep_their_area_and_stretch_along_their_axis():
    H, W = 80, 80
    depth = np.zeros((H, W), np.float32)
    a = b = np.array([[40.0, 40.0]])
    ang = np.deg2rad(30)
    moments = []
    for stretch in (1.0, 3.0):
        shape = np.array([[stretch, np.cos(ang), np.sin(ang), 0, 0, 0, 0]])
        S, A, _ = splat(a, b, np.array([3.0]), np.array([20.0]), np.ones((1, 3)), np.array([1.0]), depth, shape=shape)
        assert abs(A.sum() - 20.0) < 1e-3  # the alpha integrates to the (opacity x) projected area
        yy, xx = np.mgrid[:H, :W]
        u = (xx - 40) * np.cos(ang) + (yy - 40) * np.sin(ang)
        v = -(xx - 40) * np.sin(ang) + (yy - 40) * np.cos(ang)
        moments.append(((A * u * u).sum() / A.sum(), (A * v * v).sum() / A.sum()))
    (u1, v1), (u3, v3) = moments
    assert abs(u1 / v1 - 1) < 0.02
    assert 6 < u3 / v3 < 10 and abs(v3 - v1) < 0.1 * v1  # ~stretch^2 along the axis, same across
    # lumps break the ellipse's symmetry (the 3rd harmonic: not point-symmetric)
    shape = np.array([[1.0, 1.0, 0.0, 0.0, 0.0, 0.3, 0.0]])
    _, A, _ = splat(a, b, np.array([6.0]), np.array([20.0]), np.ones((1, 3)), np.array([1.0]), depth, shape=shape)
    assert np.abs(A - A[::-1, ::-1]).max() > 0.05 * A.max()


def test_streaks_grow_with_relative_speed_and_exposure():
    from marinesnow.sim.snow import Particles
    from marinesnow.sim.snowlayer import snow_layer

    def streaks(**over):
        spec = {"width": 160, "height": 90, "duration_s": 0.2, "max_range_m": 5.0, "start_x_m": 34, **over}
        spec["snow"] = {"density_per_m3": 300, "current_mps": [0.0, 0.0, 0.0], "turbulence_mps": 0.005,
                        "gusts": {"log_std": 0, "patchiness": 0}}
        rec = Recording(resolve_spec(spec))
        parts = Particles(rec.spec["snow"], rec.poses[0][1], rec.poses[0][0][:, 2])
        L, depth = rec.background(*rec.poses[1])
        parts.advance(1 / rec.fps)
        _, _, tab = snow_layer(rec, 1, parts, depth, L)
        near = tab["z"] < 2.0
        return float(np.median(tab["streak"][near] / tab["z"][near] ** -1))  # px per (1/m)

    base = streaks(exposure_s=0.02)
    assert 1.7 < streaks(exposure_s=0.04) / base < 2.3  # twice the exposure, twice the streak
    fast = streaks(exposure_s=0.02, camera={"speed_mps": 0.66})
    assert 1.6 < fast / base < 2.4  # twice the survey speed
    still = streaks(exposure_s=0.02, path="hover", camera={"jitter_px": 0.0})
    assert still < 0.2 * base  # a hovering camera: only the particles' own slow drift


def test_backscatter_cone_brightens_with_snow_density_and_falls_with_range():
    spec = {"width": 160, "height": 90, "duration_s": 0.1, "max_range_m": 5.0, "start_x_m": 34,
            "snow": {"gusts": {"log_std": 0, "patchiness": 0}}}
    rec = Recording(resolve_spec(spec))
    open_water = np.zeros((90, 160), np.float32)
    h1, h2 = rec.water.haze(open_water, 0.02), rec.water.haze(open_water, 0.04)
    assert h1.min() >= 0 and np.allclose(h2, 2 * h1, rtol=1e-5)  # linear in the density
    # the cone: brightest where the beams are (lower half, lamps tilted down) and dark far off axis
    g = h1[..., 1]
    assert g.max() > 3 * np.percentile(g, 5)
    # along a ray, the light scattered per metre falls with range (1/d^2 and attenuation) ...
    s, cum, _, _ = rec.water.backscatter_table(beta=np.ones(3), ambient=False)
    centre = cum[:, cum.shape[1] // 2, cum.shape[2] // 2, 1]
    per_m = np.diff(centre) / np.diff(s)
    far = s[1:] > 1.0
    assert np.all(np.diff(per_m[far]) < 0) and per_m[far][-1] < 0.05 * per_m[far][0]
    # ... so a near wall shows less veil than open water, which shows the whole beam
    wall = np.full((90, 160), 0.5, np.float32)
    assert rec.water.haze(wall, 0.02)[..., 1].mean() < 0.7 * g.mean()
    # in the rendered frames (both: the haze is turbidity, part of the clean twin's water too)
    frs = [next(Recording(resolve_spec(dict(spec, snow={"density_per_m3": dens, "gusts": {"log_std": 0, "patchiness": 0}}))
                                ).frames(0, 1)) for dens in (200, 800)]
    free = (frs[0].alpha < 1e-3) & (frs[1].alpha < 1e-3)
    lo, hi = [fr.clean[free].astype(float).mean() for fr in frs]
    none = next(Recording(resolve_spec(dict(spec, snow={"haze_m2": 0.0, "gusts": {"log_std": 0, "patchiness": 0}}))
                          ).frames(0, 1)).clean[free].astype(float).mean()
    assert hi - none > 2.5 * (lo - none) > 0


def test_waters_and_seabeds_give_their_own_palettes():
    # a kind's table gives defaults, the spec's own keys win
    full = resolve_spec({"water": {"type": "oceanic", "phase_g": 0.7}, "scene": {"seabed": "rock"}})
    assert full["water"]["attenuation_per_m"] == [0.52, 0.12, 0.08] and full["water"]["phase_g"] == 0.7
    assert full["scene"]["rocks"]["cobbles_per_m2"] > resolve_spec({})["scene"]["rocks"]["cobbles_per_m2"]
    assert resolve_spec({"water": {"type": "turbid", "attenuation_per_m": [1, 1, 1]}})["water"]["attenuation_per_m"] == [1, 1, 1]
    with pytest.raises(UserError, match="water.type"):
        resolve_spec({"water": {"type": "milky"}})

    def mean_rgb(**over):
        spec = {"width": 128, "height": 72, "duration_s": 0.1, "start_x_m": 5, "snow": {"density_per_m3": 0}, **over}
        return next(Recording(resolve_spec(spec)).frames(0, 1)).clean.reshape(-1, 3).astype(float).mean(0)

    coastal, oceanic, turbid = (mean_rgb(water={"type": t}) for t in ("coastal", "oceanic", "turbid"))
    assert oceanic[2] / oceanic[1] > 1.05 * coastal[2] / coastal[1]  # bluer (clear water: blue goes farthest)
    assert turbid[0] > turbid[2] and turbid[1] > turbid[2] and coastal[0] < coastal[2]  # brown, not green
    veg, mud = mean_rgb(scene={"seabed": "vegetation"}), mean_rgb(scene={"seabed": "mud"})
    assert veg[2] < 0.97 * coastal[2] and mud.sum() < coastal.sum()  # dark weed; silt darker than sand


def test_auto_exposure_and_white_balance_drift_in_both_frames():
    spec = {"width": 64, "height": 36, "duration_s": 30.0, "path": "hover", "start_x_m": 21,
            "sensor": {"flicker": 0.0, "exposure_drift": 0.05, "wb_drift": 0.02}}
    rec = Recording(resolve_spec(spec))
    ev = np.log(rec.flicker)
    assert abs(ev.std() - 0.05) < 0.005
    # it hunts: swings back (negative correlation at about the swing's half period), slowly
    half = int(rec.fps * 2.0)
    x = ev - ev.mean()
    assert np.mean(x[half:] * x[:-half]) < 0 < np.mean(x[1:] * x[:-1])
    assert np.all(rec.wb_drift[:, 1] == 1) and 0.01 < np.log(rec.wb_drift[:, [0, 2]]).std() < 0.03
    # the clean twin sees it too (the camera, not the snow): a static camera's frames change
    frames = list(Recording(resolve_spec({**spec, "duration_s": 3.0})).frames(0, 30))
    m = np.array([f.clean.reshape(-1, 3).astype(float).mean(0) for f in frames])
    assert m[:, 1].max() - m[:, 1].min() > 1.0
    steady = list(Recording(resolve_spec({**spec, "duration_s": 3.0, "sensor": {"flicker": 0.0, "exposure_drift": 0.0,
                                                                              "wb_drift": 0.0}})).frames(0, 30))
    m0 = np.array([f.clean.reshape(-1, 3).astype(float).mean(0) for f in steady])
    assert m0[:, 1].max() - m0[:, 1].min() < 0.3


def test_snow_statistics_count_size_and_contrast_of_bright_blobs():
    from marinesnow.sim.realism import snow_statistics

    rng = np.random.default_rng(2)
    img = np.full((120, 160, 3), 60, np.uint8) + rng.integers(0, 3, (120, 160, 3)).astype(np.uint8)
    cv2.circle(img, (30, 30), 3, (120, 120, 120), -1)      # 29 px, +60
    cv2.rectangle(img, (80, 60), (81, 61), (90, 90, 90), -1)  # 4 px, +30
    img[100, 140] = 200                                       # 1 px, +140
    rock = np.zeros((120, 160), np.float32)
    cv2.circle(rock, (40, 95), 30, 40.0, -1)
    rock = cv2.GaussianBlur(rock, (0, 0), 1.0)                # a bright boulder (lens-blurred edge): not snow
    img = np.clip(img + rock[..., None], 0, 255).astype(np.uint8)
    s = snow_statistics(img, threshold=12)
    assert s["particles"] == 3
    assert sorted(s["areas"]) == [1, 4, 29]
    assert np.allclose(sorted(s["contrast"]), [30, 60, 140], atol=3)
    # on a rendered frame the blobs the snow adds (snowy minus its clean twin: the seabed's own
    # bright specks count too, as they would in real footage) are the simulator's particles of
    # at least that contrast
    spec = {"width": 320, "height": 180, "duration_s": 0.3, "start_x_m": 34, "snow": {"density_per_m3": 600}}
    counts = [(snow_statistics(fr.snowy)["particles"] - snow_statistics(fr.clean)["particles"],
               int((fr.particles[:, 5] >= 12 / 255).sum())) for fr in Recording(resolve_spec(spec)).frames(0, 3)]
    for added, truth in counts:
        assert truth > 50 and 0.6 * truth < added < 1.4 * truth, counts


def test_gaussian_field_is_standard_normal_and_reproducible():
    q = normal_table()
    assert q.dtype == np.float32 and np.all(np.diff(q) > 0)
    assert abs(float(np.mean(q.astype(np.float64) ** 2)) - 1) < 1e-6 and abs(float(q.mean())) < 1e-6
    z = gaussian_field(np.random.default_rng(3), (300, 400, 3))
    assert z.shape == (300, 400, 3) and z.dtype == np.float32
    assert np.array_equal(z, gaussian_field(np.random.default_rng(3), (300, 400, 3)))
    assert not np.array_equal(z, gaussian_field(np.random.default_rng(4), (300, 400, 3)))
    # against the exact normal: moments, quantiles (Kolmogorov distance), no correlation
    zf = z.ravel().astype(np.float64)
    assert abs(zf.mean()) < 0.005 and abs(zf.std() - 1) < 0.005
    from statistics import NormalDist
    xs = np.linspace(-3, 3, 61)
    emp = np.searchsorted(np.sort(zf), xs) / zf.size
    assert np.abs(emp - np.array([NormalDist().cdf(x) for x in xs])).max() < 0.003
    assert abs(np.corrcoef(z[:, :-1].ravel(), z[:, 1:].ravel())[0, 1]) < 0.01
    assert abs(np.corrcoef(z[..., 0].ravel(), z[..., 1].ravel())[0, 1]) < 0.01


def test_fast_ray_kernels_match_their_obvious_versions():
    rng = np.random.default_rng(7)
    for n in (1, 4096, 2 * raycast.REMAP_COLS + 123, 40_000):
        a = rng.standard_normal(n).astype(np.float32)
        b = rng.standard_normal(n).astype(np.float32)
        b[::7] = np.inf
        cond = rng.uniform(size=n) < 0.4
        assert np.array_equal(raycast._sel(raycast._mask(cond), a, b), np.where(cond, a, b))
        neg = rng.uniform(size=(9, n)) < 0.15
        assert np.array_equal(raycast._leading(neg), np.where(neg.any(0), np.argmax(neg, 0), 9))
    # bilinear lookups of long and 1-D maps (blocks of REMAP_COLS and a short rest) agree with
    # one lookup per point, for one and several channels
    for src in (rng.standard_normal((50, 70)).astype(np.float32), rng.standard_normal((50, 70, 4)).astype(np.float32)):
        for shape in ((2 * raycast.REMAP_COLS + 123,), (3, 11_000), (5, 7)):
            gx = rng.uniform(-2, 72, shape).astype(np.float32)
            gy = rng.uniform(-2, 52, shape).astype(np.float32)
            got = raycast._remap(src, gx, gy)
            assert got.shape == shape + src.shape[2:]
            pick = rng.choice(gx.size, min(300, gx.size), replace=False)
            for i in pick:
                x, y = gx.reshape(-1)[i:i + 1, None], gy.reshape(-1)[i:i + 1, None]
                one = cv2.remap(src, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                assert np.array_equal(got.reshape((-1,) + src.shape[2:])[i], one.reshape(src.shape[2:]))


def test_near_particles_are_larger_and_brighter():
    spec = resolve_spec({**TINY, "width": 160, "height": 90, "duration_s": 0.2, "snow": {"density_per_m3": 800}})
    tab = np.concatenate([f.particles for f in Recording(spec).frames()])
    z, radius, contrast = tab[:, 2], tab[:, 3], tab[:, 5]
    near, far = z < 0.6, (z > 1.5) & (z < 3.0)
    assert near.sum() > 5 and far.sum() > 5
    assert np.median(radius[near]) > 2 * np.median(radius[far])
    assert np.median(contrast[near]) > np.median(contrast[far])


# ---------------------------------------------------------------------------- geometry


@pytest.fixture(scope="module")
def survey_frame():
    spec = resolve_spec({"duration_s": 0.1, "width": 320, "height": 180, "start_x_m": 6.0, "max_range_m": 7.0})
    rec = Recording(spec)
    R, c = rec.poses[0]
    L, depth = rec.background(R, c)
    Rf = R.astype(np.float32)
    d = tuple(Rf[i, 0] * rec.ru + Rf[i, 1] * rec.rv + Rf[i, 2] for i in range(3))
    return rec, R, c, depth, d


def test_depth_agrees_with_the_geometry(survey_frame):
    rec, R, c, depth, d = survey_frame
    t_cy, which, axial = raycast.cylinder_hits(c, d, rec.tile.cylinders, rec.max_range)
    seen = depth > 0
    assert seen.mean() > 0.8
    on_cyl = seen & np.isclose(depth, t_cy, rtol=0, atol=1e-5)
    on_ground = seen & ~on_cyl
    assert on_cyl.mean() > 0.03, "the pipeline is in view"
    # every seabed pixel's 3-D point lies on the heightfield ...
    P = [c[i] + depth * d[i] for i in range(3)]
    h = raycast.sample(rec.tile, rec.tile.height, P[0][on_ground], P[1][on_ground])
    resid = np.abs(P[2][on_ground] - h)
    assert np.percentile(resid, 99) < 1e-3 and np.median(resid) < 1e-4
    # ... every cylinder pixel's on its cylinder ...
    for i in np.unique(which[on_cyl]):
        m = on_cyl & (which == i)
        cy = rec.tile.cylinders[i]
        p = np.stack([P[0][m], P[1][m], P[2][m]], 1) - cy.a
        r = np.linalg.norm(p - (p @ cy.u)[:, None] * cy.u, axis=1)
        assert np.abs(r - cy.radius).max() < 1e-3
    # ... and it is the first surface along the ray: the slow reference agrees, within a
    # fraction of the pixel's footprint (relief narrower than two pixels may be stepped over)
    rng = np.random.default_rng(1)
    ii, jj = np.nonzero(on_ground & (t_cy == np.inf))
    pick = rng.choice(len(ii), 150, replace=False)
    ok = 0
    for k in pick:
        i, j = ii[k], jj[k]
        ray = np.array([d[0][i, j], d[1][i, j], d[2][i, j]], np.float64)
        ref = raycast.reference_hit(c, ray, rec.tile, rec.max_range, step=0.0005)
        foot = depth[i, j] / rec.intr.fx / max(-ray[2] / np.linalg.norm(ray), 0.1)
        ok += abs(depth[i, j] - ref) <= max(0.003, 0.5 * foot)
    assert ok >= 0.97 * len(pick)


def test_poses_agree_with_the_rendered_motion():
    """Relative rotation from SIFT matches + essential matrix vs the ground-truth poses."""
    spec = resolve_spec({"duration_s": 1.1, "start_x_m": 6.0, "max_range_m": 7.0, "snow": {"density_per_m3": 20, "haze_m2": 0.0},
                         "path_seed": 2, "camera": {"wander": {"yaw_deg": 10.0, "pitch_deg": 5.0}}})
    rec = Recording(spec)
    a, b = 0, 10
    R0, c0 = rec.poses[a]
    R1, c1 = rec.poses[b]
    f0 = next(rec.frames(a, a + 1)).clean
    f1 = next(rec.frames(b, b + 1)).clean
    R_gt = R1.T @ R0            # camera a -> camera b
    assert rotation_angle_deg(R_gt) > 1.5, "the test needs real rotation between the frames"
    sift = cv2.SIFT_create()
    g0, g1 = (cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in (f0, f1))
    k0, d0 = sift.detectAndCompute(g0, None)
    k1, d1 = sift.detectAndCompute(g1, None)
    matches = [m for m, n in cv2.BFMatcher().knnMatch(d0, d1, k=2) if m.distance < 0.75 * n.distance]
    assert len(matches) > 100, "the scene has texture to match"
    p0 = np.float64([k0[m.queryIdx].pt for m in matches])
    p1 = np.float64([k1[m.trainIdx].pt for m in matches])
    K = rec.intr.K
    E, inl = cv2.findEssentialMat(p0, p1, K, method=cv2.RANSAC, prob=0.9999, threshold=0.5)
    _, R_est, t_est, _ = cv2.recoverPose(E, p0, p1, K, mask=inl)
    assert rotation_angle_deg(R_est.T @ R_gt) < 1.0
    # the translation direction agrees too (up to scale)
    t_gt = R1.T @ (c0 - c1)
    cosang = float(t_est.ravel() @ t_gt / np.linalg.norm(t_gt))
    assert cosang > 0.95


# ---------------------------------------------------------------------------- config and CLI


def test_bad_specs_name_the_key():
    with pytest.raises(UserError, match=r"simulate.recordings.x.snow.densty"):
        resolve_spec({"snow": {"densty": 3}}, "simulate.recordings.x")
    with pytest.raises(UserError, match=r"\.path: must be one of survey, hover"):
        resolve_spec({"path": "orbit"}, "r")
    with pytest.raises(UserError, match=r"\.fps: must be positive"):
        resolve_spec({"fps": 0}, "r")
    with pytest.raises(UserError, match=r"water.attenuation_per_m: must be a list of 3 numbers"):
        resolve_spec({"water": {"attenuation_per_m": [0.1, 0.2]}}, "r")
    assert resolve_spec({"preset": "paper"})["width"] == 2048


def test_schema_documents_every_spec_key():
    schema = yaml.safe_load((REPO / "workflow" / "schemas" / "config.schema.yaml").read_text())
    rec = schema["properties"]["simulate"]["properties"]["recordings"]["additionalProperties"]

    def keys(d: dict, s: dict, where=""):
        assert set(d) == set(s["properties"]), where
        for k, v in d.items():
            if isinstance(v, dict):
                keys(v, s["properties"][k], f"{where}.{k}")

    keys(DEFAULTS, rec)


def test_demo_config_renders_valid_specs():
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    recs = cfg["simulate"]["recordings"]
    assert {"survey_lowsnow", "hover_heavysnow", "eval_heavy", "eval_light"} <= set(recs)
    full = {n: resolve_spec(s, n) for n, s in recs.items()}
    assert full["hover_heavysnow"]["duration_s"] >= 20
    # the clean clips come from at least three scenes with different waters and seabeds, 40 s or more
    clean = {c["recording"] for c in cfg["clean_clips"].values()}
    kinds = {(full[r]["scene"]["seed"], full[r]["scene"]["seabed"], full[r]["water"]["type"]) for r in clean}
    assert len({k[0] for k in kinds}) >= 3 and len({k[1] for k in kinds}) >= 3 and len({k[2] for k in kinds}) >= 3
    assert sum(full[r]["duration_s"] for r in clean) >= 40
    assert full["hover_heavysnow"]["path"] == "hover"
    for name in ("eval_heavy", "eval_light"):
        e = full[name]
        # a stretch of the scene the training footage (survey and hover, with what they see
        # ahead, up to max_range_m) does not show
        for train in ("survey_lowsnow", "hover_heavysnow"):
            t = full[train]
            reach = t["start_x_m"] + 1.25 * t["camera"]["speed_mps"] * t["duration_s"] * (t["path"] == "survey")
            assert e["start_x_m"] > reach + t["max_range_m"], (name, train)
        assert e["snow"]["seed"] not in (full["survey_lowsnow"]["snow"]["seed"], full["hover_heavysnow"]["snow"]["seed"])
    assert full["eval_heavy"]["snow"]["density_per_m3"] > 4 * full["eval_light"]["snow"]["density_per_m3"]
    assert any(s["preset"] == "paper" and s["optional"] for s in full.values())
    for s in full.values():
        if s["preset"] == "demo":
            assert (s["width"], s["height"], s["fps"]) == (640, 360, 10)


def test_cli_preview_and_errors(tmp_path):
    cfg = {"simulate": {"out_dir": str(tmp_path / "demo"), "recordings": {
        "a": {**TINY, "duration_s": 0.2},
        "b": {**TINY, "path": "hover", "duration_s": 0.2, "optional": True}}}}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    exe = [sys.executable, "-m", "marinesnow.cli", "simulate", "--config", str(path)]
    r = subprocess.run(exe + ["--preview", str(tmp_path / "sheet.png")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    sheet = cv2.imread(str(tmp_path / "sheet.png"))
    assert sheet.shape[0] > 2 * 300 and sheet.shape[1] > 2 * 560  # two rows, clean | snowy
    r = subprocess.run(exe + ["-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "demo" / "a" / "video.mkv").exists() and not (tmp_path / "demo" / "b").exists()
    r = subprocess.run(exe + ["--only", "nope"], capture_output=True, text=True)
    assert r.returncode == 2 and "has no 'nope'" in r.stderr and "Traceback" not in r.stderr
