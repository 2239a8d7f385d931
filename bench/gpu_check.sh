#!/usr/bin/env bash
# The prepared GPU check: one table of what only a CUDA machine can show.
#
#   0. which deformable kernel runs; torchvision's against ours (time, difference) where it imports
#   1. the mamba_ssm selective-scan back end against the chunked one (outputs and gradients)
#   2. the paper preset's training step at 512x512 with AMP (bf16), samples/s
#   3. model enhancement at 2048x1080 (paper preset, the demo config's tile/overlap), frames/s
#   4. COLMAP dense PatchMatch stereo + fusion on a rendered 8-frame sequence (pycolmap with CUDA)
#
# Without a CUDA device (or without mamba_ssm / a CUDA pycolmap) each part that needs it prints
# one SKIP line and the CPU-only parts still run (the chunked scan against the reference; the
# deformable kernel in use). Budget: well under 10 minutes on one H100 (each part is bounded).
#
#   bash bench/gpu_check.sh            # PYTHON=... to pick the interpreter (default: python)
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
exec "${PYTHON:-python}" - <<'EOF'
import statistics, sys, tempfile, time
import numpy as np
import torch
import torch.nn.functional as F
import yaml

rows = []
def row(check, result, note=""):
    rows.append((check, result, note))
    print(f"{check}: {result} {note}", flush=True)

cuda = torch.cuda.is_available()
dev = torch.device("cuda" if cuda else "cpu")
print(f"torch {torch.__version__}, device {torch.cuda.get_device_name(0) if cuda else 'cpu (no CUDA: CPU-only mode)'}")
from marinesnow.models import deform
row("deformable conv kernel", deform.backend())
if deform._TV is not None:  # ours against torchvision's, the paper preset's full-resolution DCN
    gen = torch.Generator().manual_seed(0)
    x, off = torch.randn(1, 16, 512, 512, generator=gen), torch.randn(1, 144, 512, 512, generator=gen) * 1.5
    mask, w = torch.rand(1, 72, 512, 512, generator=gen), torch.randn(16, 16, 3, 3, generator=gen)
    x, off, mask, w = (t.to(dev) for t in (x, off, mask, w))
    def timed(fn):
        fn(); torch.cuda.synchronize() if cuda else None
        t0 = time.perf_counter()
        for _ in range(5):
            out = fn()
        torch.cuda.synchronize() if cuda else None
        return (time.perf_counter() - t0) / 5, out
    with torch.inference_mode():
        t_tv, y_tv = timed(lambda: deform._TV(x, off, w, padding=1, mask=mask))
        t_ours, y_ours = timed(lambda: deform.deform_conv2d_torch(x, off, w, None, 1, 1, 1, mask))
    row("DCN 16ch 512² (8 groups): torchvision vs ours", f"{t_tv * 1e3:.1f} ms vs {t_ours * 1e3:.1f} ms",
        f"(max diff {(y_tv - y_ours).abs().max().item():.1e})")
else:
    row("DCN torchvision vs ours", "SKIP", "(torchvision does not import beside this torch)")

# 1. scan back ends --------------------------------------------------------------------
from marinesnow.models.scan import available_backends, selective_scan
def scan_operands(L, d=128, n=16, b=1, g=4):
    gen = torch.Generator().manual_seed(0)
    t = lambda *s, scale=1.0: (torch.randn(*s, generator=gen) * scale).to(dev).requires_grad_()
    return dict(u=t(b, d, L), delta=t(b, d, L, scale=0.5), A=(-torch.rand(d, n, generator=gen) - 0.1).to(dev).requires_grad_(),
                B=t(b, g, n, L), C=t(b, g, n, L), D=t(d), delta_bias=t(d, scale=0.1))
def scan_diff(a, b, L):
    ops = scan_operands(L)
    outs, grads = [], []
    for backend in (a, b):
        y = selective_scan(**ops, delta_softplus=True, backend=backend)
        g = torch.autograd.grad(y.square().sum(), list(ops.values()))
        outs.append(y.detach()); grads.append(g)
    dy = (outs[0] - outs[1]).abs().max().item() / outs[1].abs().max().item()
    dg = max(((x - y).abs().max() / y.abs().max().clamp_min(1e-12)).item() for x, y in zip(*grads))
    return f"max rel diff out {dy:.1e}, grads {dg:.1e}"
if cuda and "mamba_ssm" in available_backends(dev):
    row("scan mamba_ssm vs chunked (L=16384)", scan_diff("mamba_ssm", "chunked", 128 * 128))
else:
    row("scan mamba_ssm vs chunked", "SKIP", "(needs CUDA and mamba_ssm)")
    dev_save, dev = dev, torch.device("cpu")
    row("scan chunked vs reference (CPU, L=512)", scan_diff("chunked", "reference", 512))
    dev = dev_save

# 2. paper training step at 512² with AMP ------------------------------------------------
from marinesnow.models.bvimamba import build_model
if cuda:
    model = build_model("paper").to(dev).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = torch.rand(1, 5, 3, 512, 512, device=dev) * 2 - 1
    y = torch.rand(1, 3, 512, 512, device=dev) * 2 - 1
    ts = []
    for i in range(6):
        torch.cuda.synchronize(); t0 = time.perf_counter()
        with torch.autocast("cuda", dtype=torch.bfloat16):
            pred = model(x)
        loss = F.l1_loss(pred.float(), y)
        opt.zero_grad(set_to_none=True); loss.backward(); opt.step()
        torch.cuda.synchronize()
        if i: ts.append(time.perf_counter() - t0)
    row("train paper 512² bf16 AMP", f"{1 / statistics.median(ts):.2f} samples/s",
        f"(peak {torch.cuda.max_memory_allocated() / 2**30:.1f} GiB)")
    del model, opt
else:
    row("train paper 512² AMP", "SKIP", "(needs CUDA)")

# 3. enhancement at 2048x1080 ------------------------------------------------------------
if cuda:
    from marinesnow.enhance.method import windows
    from marinesnow.enhance.model import model_method
    from marinesnow.models.checkpoint import save_model
    spec = yaml.safe_load(open("config/config.yaml"))["enhance"]["methods"]["bvimamba"]
    with tempfile.TemporaryDirectory() as tmp:
        save_model(build_model("paper"), f"{tmp}/paper.pt")
        m = model_method("bvimamba", dict(spec, checkpoint=f"{tmp}/paper.pt", device="cuda", cache=True))
        rng = np.random.default_rng(0)
        frames = [(rng.random((1080, 2048, 3)) * 255).astype(np.uint8) for _ in range(m.window + 8)]
        it = windows(iter(frames), m.window, indices=True)
        for _ in range(m.window):
            m(*next(it)[::-1])
        torch.cuda.synchronize(); t0 = time.perf_counter()
        for _ in range(8):
            m(*next(it)[::-1])
        torch.cuda.synchronize()
        row("enhance paper 2048x1080", f"{8 / (time.perf_counter() - t0):.2f} frames/s",
            f"(tile {spec['tile']}, overlap {spec['overlap']}, batch {spec['batch']})")
else:
    row("enhance 2048x1080 on CUDA", "SKIP", "(needs CUDA)")

# 4. COLMAP dense PatchMatch ---------------------------------------------------------------
import pycolmap
if cuda and pycolmap.has_cuda:
    from marinesnow.metrics import dense, groundtruth, sfm, synthetic
    images, depths, poses, K = synthetic.render_sequence(8, 320, 180, step=0.06)
    with tempfile.TemporaryDirectory() as work:
        t0 = time.perf_counter()
        rec = sfm.run_sfm(images, range(len(images)), sfm.SfmOptions(max_image_size=0), K=K, workdir=work)
        pcd, stats = dense.dense_from_sfm({i: images[i] for i in rec.registered}, rec,
                                          dense.DenseOptions(backend="colmap"), workdir=work)
        est = np.stack([rec.poses[f] for f in rec.registered])
        align = groundtruth.align_poses(est, poses[rec.registered])
        err = groundtruth.depth_agreement(align.apply(np.asarray(pcd.points)), poses, K, depths)
        row("COLMAP PatchMatch dense (8 frames 320x180)", f"{stats['dense_points']} points",
            f"({np.mean(err <= 0.02):.0%} within 2% of the true depth; {time.perf_counter() - t0:.0f} s)")
else:
    row("COLMAP dense PatchMatch", "SKIP", "(needs CUDA and pycolmap built with CUDA)")

print("\n| check | result | note |\n| --- | --- | --- |")
for r in rows:
    print("| " + " | ".join(r) + " |")
EOF
