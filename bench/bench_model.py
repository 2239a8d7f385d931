"""Benchmark: one BVI-Mamba training step (forward + backward + Adam) of the paper preset.

Default: 1×5×3×256×256 on the CPU. Peer, on the same input in the same run: the same step with
the ``reference`` selective scan (``--peer-reference``; slow), otherwise the figure stands
alone. On a GPU: ``--device cuda --size 512`` (AMP bf16) and ``--scan mamba_ssm`` where it is
installed; the peer there is the ``chunked`` scan.

    .venv/bin/python bench/bench_model.py [--size 256] [--repeats 3] [--device cpu] [--threads 1]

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
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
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
