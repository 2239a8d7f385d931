"""models.cues: the snow cues against scipy's grey morphology, and what they respond to."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy import ndimage

from marinesnow.models.cues import dilate, erode, running_max, snow_cues


def _reference(x: np.ndarray, k: int, s: int, scale: float) -> np.ndarray:
    """The cues of one window ``(T, C, H, W)`` the slow, obvious way (scipy, loops, np.median)."""
    T, C, H, W = x.shape
    c = x[T // 2]
    spatial = np.min([c[ch] - ndimage.grey_opening(c[ch], size=(k, k), mode="nearest") for ch in range(C)], axis=0)
    per = [np.min([c[ch] - ndimage.grey_dilation(x[j, ch], size=(s, s), mode="nearest") for ch in range(C)], axis=0)
           for j in range(T) if j != T // 2]
    temporal = np.median(per, axis=0) if per else np.zeros_like(spatial)
    return np.stack([spatial, temporal]).clip(0) * scale


@pytest.mark.parametrize("T,k,s", [(5, 9, 5), (3, 5, 3), (1, 7, 3), (4 + 3, 3, 7)])
def test_cues_equal_scipys_grey_morphology(T, k, s):
    rng = np.random.default_rng(T + k)
    x = rng.uniform(-1, 1, (2, T, 3, 23, 31)).astype(np.float32)
    got = snow_cues(torch.from_numpy(x), k=k, s=s, scale=2.5).numpy()
    for b in range(2):
        np.testing.assert_allclose(got[b], _reference(x[b], k, s, 2.5), atol=1e-6)


def test_a_moving_flake_lights_both_cues_and_the_static_scene_neither():
    rng = np.random.default_rng(0)
    H, W = 48, 64
    scene = ndimage.gaussian_filter(rng.uniform(-0.6, 0.6, (3, H + 8, W + 8)), (0, 2, 2))
    # the camera pans one pixel a frame: the scene moves, its texture and edges stay put in it
    frames = np.stack([scene[:, 4:4 + H, 4 + t:4 + t + W] for t in range(-2, 3)]).astype(np.float32)
    snowy = frames.copy()
    for t in range(5):  # a 3x3 flake crossing the frame, 6 px a frame
        y, x = 20, 10 + 6 * t
        snowy[t, :, y:y + 3, x:x + 3] += 0.4
    cues = snow_cues(torch.from_numpy(snowy)[None])[0].numpy()
    flake = np.zeros((H, W), bool)
    flake[20:23, 22:25] = True
    assert (cues[:, flake] > 1.0).all()  # 0.4 in [-1, 1] units times scale 4 = 1.6 at the flake
    assert cues[1, ~flake].max() < 0.3  # the temporal cue ignores the panned scene
    clean = snow_cues(torch.from_numpy(frames)[None])[0].numpy()
    assert clean[1].max() < 0.3 and np.percentile(clean[0], 99) < 0.5


def test_cues_need_odd_windows():
    with pytest.raises(ValueError, match="odd"):
        snow_cues(torch.zeros(1, 5, 3, 8, 8), k=4)


@pytest.mark.parametrize("k", [1, 3, 5, 7, 9, 11, 15, 17])
@pytest.mark.parametrize("shape", [(2, 3, 23, 31), (1, 1, 4, 6), (3, 2, 1, 40)])
def test_running_max_dilation_and_erosion_are_max_pool_bit_for_bit(k, shape):
    # PyTorch's max-pool is the obvious reference; quantised values make ties, and windows wider than the frame occur
    rng = np.random.default_rng(k * 100 + shape[2])
    for x in (torch.from_numpy(rng.uniform(-1, 1, shape).astype(np.float32)),
              torch.from_numpy(rng.integers(0, 4, shape).astype(np.float32))):
        assert torch.equal(running_max(x, k, -1), F.max_pool2d(x, (1, k), 1, (0, k // 2)))
        assert torch.equal(running_max(x, k, -2), F.max_pool2d(x, (k, 1), 1, (k // 2, 0)))
        assert torch.equal(dilate(x, k), F.max_pool2d(x, k, 1, k // 2))
        assert torch.equal(erode(x, k), -F.max_pool2d(-x, k, 1, k // 2))
