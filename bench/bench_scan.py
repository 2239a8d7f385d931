"""Benchmark: the selective scan at the paper's first-stage length.

L = 128×128 (a 512×512 input after the patch-4 embedding), d_inner 32 × 4 directions, d_state
16, batch 1, grouped B/C (one group per direction), softplus Δ with bias, skip D: exactly
what SS2D hands the scan. Peers, on the same input in the same run:

  * ``reference`` — the recurrence one position at a time (autograd for the backward), the
    ground truth of the tests (goal: chunked ≥ 20× faster);
  * ``mamba_ssm`` — the fused CUDA kernel, with ``--device cuda`` where it is installed.

    .venv/bin/python bench/bench_scan.py [--repeats 5] [--device cpu] [--threads 1] [--clock cpu|wall]

CPU timings are medians, by default in CPU seconds of this process with one torch thread
(other jobs on a shared machine stretch wall time, not the CPU time a computation needs) and
in wall seconds with several threads (where CPU seconds add up the threads, spinning
included); CUDA timings are wall seconds after a synchronise. Read the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from marinesnow.models.scan import available_backends, default_chunk, selective_scan


def operands(L: int, d_inner: int, n: int, K: int, device: str):
    g = torch.Generator().manual_seed(0)
    d = K * d_inner

    def r(*s, scale=1.0, shift=0.0):
        return (torch.randn(*s, generator=g) * scale + shift).to(device).requires_grad_()

    return dict(u=r(1, d, L), delta=r(1, d, L, scale=0.5, shift=-1.0),
                A=(-torch.arange(1, n + 1, dtype=torch.float32).repeat(d, 1)).to(device).requires_grad_(),
                B=r(1, K, n, L), C=r(1, K, n, L), D=r(d), delta_bias=r(d, scale=0.3))


def timed(fn, repeats: int, cuda: bool, clock: str = "cpu") -> float:
    ts = []
    now = time.process_time if clock == "cpu" and not cuda else time.perf_counter
    for _ in range(repeats):
        if cuda:
            torch.cuda.synchronize()
        t0 = now()
        fn()
        if cuda:
            torch.cuda.synchronize()
        ts.append(now() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=128, help="L = side²")
    ap.add_argument("--d-inner", type=int, default=32)
    ap.add_argument("--d-state", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ref-repeats", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--clock", choices=["cpu", "wall"], help="default: cpu with one thread, else wall")
    ap.add_argument("--chunk", type=int, help="positions per chunk (default: default_chunk)")
    a = ap.parse_args()
    clock = a.clock or ("cpu" if a.threads == 1 else "wall")
    torch.set_num_threads(a.threads)
    cuda = a.device.startswith("cuda")
    L, K = a.side * a.side, 4
    ops = operands(L, a.d_inner, a.d_state, K, a.device)
    args = [ops[k] for k in ("u", "delta", "A", "B", "C", "D")]

    def fwd(backend):
        with torch.no_grad():
            selective_scan(*args, None, ops["delta_bias"], True, backend=backend, chunk=a.chunk)

    def fwd_bwd(backend):
        out = selective_scan(*args, None, ops["delta_bias"], True, backend=backend, chunk=a.chunk)
        torch.autograd.grad(out.sum(), list(ops.values()))

    chunk = a.chunk or default_chunk(L, K * a.d_inner * a.d_state)
    print(f"selective scan: b 1, d {K}×{a.d_inner}, n {a.d_state}, L {L} (chunk {chunk}); device {a.device}, "
          f"{torch.get_num_threads()} thread(s); medians of {a.repeats} (reference: {a.ref_repeats}), {clock} seconds")
    with torch.no_grad():  # the back ends agree before they are timed
        y1 = selective_scan(*args, None, ops["delta_bias"], True, backend="chunked", chunk=a.chunk)
        y0 = selective_scan(*args, None, ops["delta_bias"], True, backend="reference")
        err = float((y1 - y0).norm() / y0.norm())
    print(f"chunked vs reference: relative error {err:.1e}")
    t = {}
    for name, fn, reps in (("chunked fwd", lambda: fwd("chunked"), a.repeats),
                           ("chunked fwd+bwd", lambda: fwd_bwd("chunked"), a.repeats),
                           ("reference fwd", lambda: fwd("reference"), a.ref_repeats),
                           ("reference fwd+bwd", lambda: fwd_bwd("reference"), a.ref_repeats)):
        t[name] = timed(fn, reps, cuda, clock)
        print(f"{name:22s} {t[name]:8.3f} s", flush=True)
    lines = [f"scan L={L} fwd: chunked {t['chunked fwd']:.3f} s | reference {t['reference fwd']:.3f} s | "
             f"reference/chunked = {t['reference fwd'] / t['chunked fwd']:.1f}x (goal >= 20x)",
             f"scan L={L} fwd+bwd: chunked {t['chunked fwd+bwd']:.3f} s | reference {t['reference fwd+bwd']:.3f} s | "
             f"reference/chunked = {t['reference fwd+bwd'] / t['chunked fwd+bwd']:.1f}x (goal >= 20x)"]
    if cuda and "mamba_ssm" in available_backends(a.device):
        t["mamba fwd+bwd"] = timed(lambda: fwd_bwd("mamba_ssm"), a.repeats, cuda, clock)
        lines.append(f"scan L={L} fwd+bwd: mamba_ssm {t['mamba fwd+bwd']:.4f} s | chunked {t['chunked fwd+bwd']:.4f} s | "
                     f"chunked/mamba_ssm = {t['chunked fwd+bwd'] / t['mamba fwd+bwd']:.1f}x")
    print("figure | peer | ratio")
    for line in lines:
        print(line)


if __name__ == "__main__":
    main()
