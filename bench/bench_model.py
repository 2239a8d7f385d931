"""Benchmark: one BVI-Mamba training step (forward + backward + Adam) of the paper preset.

Default: 1×5×3×256×256 on the CPU. Peer, on the same input in the same run: the same step with
the ``reference`` selective scan (``--peer-reference``; slow), otherwise the figure stands
alone. On a GPU: ``--device cuda --size 512`` (AMP bf16) and ``--scan mamba_ssm`` where it is
installed; the peer there is the ``chunked`` scan.

    .venv/bin/python bench/bench_model.py [--size 256] [--repeats 3] [--device cpu] [--threads 1]
    .venv/bin/python bench/bench_model.py --deform [--size 384]   # the DCN kernel alone, inference

``--deform`` times the pure PyTorch modulated deformable convolution as the front end calls it
at full resolution (tiny: 8 channels, 2 offset groups; paper: 16 channels, 8 groups; learned-
sized offsets), ``deform_conv2d_torch`` against its plain peer ``deform_conv2d_simple``.

CPU timings are medians in CPU seconds of this process (one torch thread by default);
CUDA timings are wall seconds after a synchronise.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch.nn.functional as F

from marinesnow.models.bvimamba import build_model, count_parameters


def step_time(model, x, y, opt, repeats: int, cuda: bool, amp: bool) -> float:
    ts = []
    for i in range(repeats + 1):  # the first is a warm-up
        if cuda:
            torch.cuda.synchronize()
        t0 = time.perf_counter() if cuda else time.process_time()
        with torch.autocast("cuda" if cuda else "cpu", dtype=torch.bfloat16, enabled=amp):
            pred = model(x)
        loss = F.l1_loss(pred.float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if cuda:
            torch.cuda.synchronize()
        dt = (time.perf_counter() if cuda else time.process_time()) - t0
        if i:
            ts.append(dt)
    return statistics.median(ts)


def deform_bench(size: int, repeats: int) -> list[str]:
    from marinesnow.models.deform import deform_conv2d_torch
    from marinesnow.models.deform_reference import deform_conv2d_simple

    lines = []
    g = torch.Generator().manual_seed(0)
    for name, C, G in (("tiny", 8, 2), ("paper", 16, 8)):
        x = torch.randn(1, C, size, size, generator=g)
        off = torch.randn(1, 2 * G * 9, size, size, generator=g) * 1.5
        mask = torch.rand(1, G * 9, size, size, generator=g)
        w, b = torch.randn(C, C, 3, 3, generator=g), torch.randn(C, generator=g)
        times = {}
        with torch.inference_mode():
            for fn in (deform_conv2d_simple, deform_conv2d_torch):
                fn(x, off, w, b, 1, 1, 1, mask)
                ts = []
                for _ in range(repeats):
                    t0 = time.process_time()
                    fn(x, off, w, b, 1, 1, 1, mask)
                    ts.append(time.process_time() - t0)
                times[fn.__name__] = statistics.median(ts)
        fast, simple = times["deform_conv2d_torch"], times["deform_conv2d_simple"]
        print(f"DCN {name} 1x{C}x{size}x{size}, {G} groups: torch {fast * 1e3:.0f} ms, simple {simple * 1e3:.0f} ms")
        lines.append(f"DCN {name} {size}²: deform_conv2d_torch {fast * 1e3:.0f} ms | deform_conv2d_simple "
                     f"{simple * 1e3:.0f} ms | {simple / fast:.2f}x")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--scan", default="chunked")
    ap.add_argument("--peer-scan", default=None, help="also time the step with this scan back end")
    ap.add_argument("--no-amp", action="store_true")
    ap.add_argument("--deform", action="store_true", help="time the DCN kernel alone (CPU, inference)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    if a.deform:
        lines = deform_bench(a.size, max(a.repeats, 5))
        print("figure | peer | ratio")
        print("\n".join(lines))
        return
    cuda = a.device.startswith("cuda")
    amp = cuda and not a.no_amp
    torch.manual_seed(0)
    model = build_model(a.preset, scan_backend=a.scan).to(a.device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = (torch.rand(a.batch, model.config.frames, 3, a.size, a.size) * 2 - 1).to(a.device)
    y = (torch.rand(a.batch, 3, a.size, a.size) * 2 - 1).to(a.device)
    n = count_parameters(model)
    print(f"BVI-Mamba {a.preset}: {n:,} parameters; step at {a.batch}×{model.config.frames}×3×{a.size}×{a.size} on "
          f"{a.device} ({torch.get_num_threads()} thread(s){', AMP bf16' if amp else ''}); median of {a.repeats}")
    t = step_time(model, x, y, opt, a.repeats, cuda, amp)
    print(f"scan {a.scan:10s} {t:8.2f} s/step")
    if cuda:
        print(f"peak GPU memory {torch.cuda.max_memory_allocated() / 2**30:.1f} GiB")
    lines = []
    if a.peer_scan:
        model.set_scan_backend(a.peer_scan)
        tp = step_time(model, x, y, opt, a.repeats, cuda, amp)
        print(f"scan {a.peer_scan:10s} {tp:8.2f} s/step")
        lines.append(f"paper step {a.size}²: {a.scan} {t:.2f} s | {a.peer_scan} {tp:.2f} s | "
                     f"{a.peer_scan}/{a.scan} = {tp / t:.1f}x")
    else:
        lines.append(f"paper step {a.size}²: {a.scan} {t:.2f} s | (no peer) | -")
    print("figure | peer | ratio")
    for line in lines:
        print(line)


if __name__ == "__main__":
    main()
