"""The ``model`` enhancement method: a trained BVI-Mamba over a video, tile by tile, streaming.

Each frame's features are computed once per tile batch and reused by every window the frame is
part of (:class:`StreamingTiledModel`); tiles are blended by :func:`marinesnow.enhance.tiling.blend`.
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch

from ..models.checkpoint import load_model
from ..models.runtime import keep_freed_memory
from ..models.weights import shipped_weights
from .method import Method
from .tiling import blend, crop_border, reflect_border, tiled_apply


def frame_fingerprint(frame: torch.Tensor) -> tuple:
    """Shape and a BLAKE2b digest of a frame's bytes: equal only for the same pixels."""
    data = frame.detach().contiguous().cpu().numpy().tobytes()
    return tuple(frame.shape), hashlib.blake2b(data, digest_size=16).digest()


class StreamingTiledModel:
    """A BVI-Mamba over the windows of one video, tile by tile, each frame's features computed once.

    Call it with consecutive windows ``(T, C, H, W)`` (float, the model's range) and their
    frame indices (``windows(..., indices=True)``); it returns ``(C, H, W)`` float32, equal to
    ``tiled_apply(model, window, …, border=border)`` up to float rounding. Per batch of tiles it keeps the
    :meth:`~marinesnow.models.bvimamba.BVIMamba.frame_features` of the frames of the current
    window and drops those of frames that left it, so memory is bounded by ``T`` frames'
    features, whatever the video's length. A cached frame whose pixels differ from the frame
    now given under its index (another video through the same method) is computed afresh.
    """

    def __init__(self, model, tile: int, overlap: int, batch: int = 1, border: int = 0):
        """``border``: each frame mirrored out first (:func:`~.tiling.reflect_border`, to the model's multiple)."""
        self.model, self.tile, self.overlap, self.batch, self.border = model, tile, overlap, batch, border
        self.cache: dict[int, dict[int, list[torch.Tensor]]] = {}  # frame index -> tile batch -> features
        self.fingerprints: dict[int, tuple] = {}
        self.computed = 0  # frame-feature computations (per tile batch), for tests and logs

    def __call__(self, window: torch.Tensor, indices) -> torch.Tensor:
        indices = [int(i) for i in indices]
        if len(indices) != window.shape[0]:
            raise ValueError(f"{len(indices)} indices for a window of {window.shape[0]} frames")
        keep = set(indices)
        for t, j in enumerate(indices):
            fp = frame_fingerprint(window[t])
            if self.fingerprints.get(j) != fp:
                self.cache.pop(j, None)
                self.fingerprints[j] = fp
        for j in [j for j in self.fingerprints if j not in keep]:  # frames that left the window
            self.cache.pop(j, None)
            del self.fingerprints[j]
        window, box = reflect_border(window, self.border, self.model.config.multiple)
        _, _, h, w = window.shape
        th, tw = min(self.tile, h), min(self.tile, w)
        centre = len(indices) // 2

        def tiles(t, chunk):
            return torch.stack([window[t, :, y:y + th, x:x + tw] for y, x in chunk])

        def run_chunk(k, chunk):
            feats = []
            for t, j in enumerate(indices):
                per_frame = self.cache.setdefault(j, {})
                if k not in per_frame:
                    per_frame[k] = self.model.frame_features(tiles(t, chunk))
                    self.computed += 1
                feats.append(per_frame[k])
            window_tiles = None
            if self.model.config.snow_cues:
                window_tiles = torch.stack([tiles(t, chunk) for t in range(len(indices))], dim=1)
            return self.model.forward_features(feats, tiles(centre, chunk), window_tiles)

        return crop_border(blend(run_chunk, h, w, self.tile, self.overlap, self.batch, window.device), box)


def model_method(name: str, spec: dict):
    """The ``model`` enhancement method: a trained checkpoint, run tile by tile.

    Without a ``checkpoint`` the shipped pre-trained weights run
    (:func:`marinesnow.models.weights.shipped_weights`), so a user cleans a video with one command.
    ``cache`` (default true): reuse each frame's features across the windows it is part of
    (:class:`StreamingTiledModel`); false runs the whole model on every window. ``border``:
    each frame is mirrored at least that many pixels out first, up to the model's multiple
    (:func:`~.tiling.reflect_border`).
    """
    if not spec.get("checkpoint"):
        spec = {**spec, "checkpoint": str(shipped_weights())}
    device = torch.device(spec.get("device") or ("cuda" if torch.cuda.is_available() else "cpu"))
    if device.type == "cpu":
        keep_freed_memory()
    model = load_model(spec["checkpoint"], map_location=device).eval().to(device)
    t = int(model.num_frames)
    tile, overlap, batch = int(spec["tile"]), int(spec["overlap"]), int(spec["batch"])
    cache, border = bool(spec["cache"]), int(spec["border"])
    amp = device.type == "cuda"
    amp_dtype = torch.bfloat16 if amp and torch.cuda.is_bf16_supported() else torch.float16
    stream = StreamingTiledModel(model, tile, overlap, batch, border) if cache else None

    def run(window: np.ndarray, indices=None) -> np.ndarray:
        x = torch.from_numpy(window).to(device).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        with torch.inference_mode(), torch.autocast(device.type, dtype=amp_dtype, enabled=amp):
            if stream is not None and indices is not None:
                y = stream(x, indices)
            else:
                y = tiled_apply(model, x, tile, overlap, batch, border=border, multiple=model.config.multiple)
        img = ((y.clamp(-1, 1) + 1.0) * 127.5).round().to(torch.uint8)
        return img.permute(1, 2, 0).cpu().numpy()

    return Method(name, t, run, indexed=stream is not None)
