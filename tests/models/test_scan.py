"""The selective-scan back ends against the sequential reference: outputs, gradients, safety.

The native (compiled) back end's tests skip where no C++ compiler builds it,
except in CI (CI=true), where that is a failure."""

from __future__ import annotations

import os

import pytest
import torch

from marinesnow.models import native
from marinesnow.models.scan import (
    available_backends,
    default_chunk,
    selective_scan,
    selective_scan_chunked,
    selective_scan_native,
    selective_scan_reference,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.detach().double(), b.detach().double()
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


def operands(rng: torch.Generator, b, d, L, n, g, *, D=True, z=True, bias=True, grouped=True, delta_scale=0.5):
    def r(*shape, scale=1.0, shift=0.0):
        return (torch.randn(*shape, generator=rng) * scale + shift).requires_grad_()

    B_shape = (b, g, n, L) if grouped else (b, n, L)
    return {
        "u": r(b, d, L), "delta": r(b, d, L, scale=delta_scale),
        "A": (-torch.rand(d, n, generator=rng) * 4 - 0.05).requires_grad_(),
        "B": r(*B_shape), "C": r(*B_shape),
        "D": r(d) if D else None, "z": r(b, d, L) if z else None, "delta_bias": r(d, scale=0.3) if bias else None,
    }


def run(fn, ops, softplus=True, **kw):
    out = fn(ops["u"], ops["delta"], ops["A"], ops["B"], ops["C"], ops["D"], ops["z"], ops["delta_bias"],
             softplus, **kw)
    w = torch.randn(out.shape, generator=torch.Generator().manual_seed(7))
    leaves = [v for v in ops.values() if v is not None]
    grads = torch.autograd.grad((out * w).sum(), leaves)
    return out, grads


def seeded_case(b, d, L, n, g, seed):
    """The operands of a case, with D, z, the bias, grouping and softplus varied by the seed."""
    opts = dict(D=seed % 2 == 0, z=seed % 3 != 0, bias=seed % 4 != 1, grouped=seed % 5 != 0 or g == 1)
    if not opts["grouped"]:
        g = 1
    return operands(torch.Generator().manual_seed(seed), b, d, L, n, g, **opts), seed % 6 != 5


# Random shapes: lengths that are and are not multiples of the chunk, chunks of 1, of L, beyond L.
CASES = []
_g = torch.Generator().manual_seed(2024)
for i in range(14):
    g = [1, 2, 4][i % 3]
    d = g * int(torch.randint(1, 4, (1,), generator=_g))
    L = int(torch.randint(1, 70, (1,), generator=_g))
    chunk = [None, 1, 3, 7, L, L + 5, 16][i % 7]
    CASES.append((1 + i % 2, d, L, int(torch.randint(1, 9, (1,), generator=_g)), g, chunk, i))


@pytest.mark.parametrize("b,d,L,n,g,chunk,seed", CASES)
def test_chunked_equals_reference_outputs_and_gradients(b, d, L, n, g, chunk, seed):
    ops, softplus = seeded_case(b, d, L, n, g, seed)
    ref, ref_g = run(selective_scan_reference, ops, softplus)
    out, out_g = run(selective_scan_chunked, ops, softplus, chunk=chunk)
    assert out.shape == ref.shape == (b, d, L)
    assert rel(out, ref) <= 1e-5
    for name, x, y in zip([k for k, v in ops.items() if v is not None], out_g, ref_g):
        assert x.shape == y.shape
        assert rel(x, y) <= 1e-5, name


@pytest.mark.parametrize("L,chunk", [(300, 37), (2000, None)])
def test_chunked_equals_reference_at_longer_lengths(L, chunk):
    # many chunks, a padded last one, and backward segments that do not divide the chunk
    ops = operands(torch.Generator().manual_seed(L), 2, 4, L, 6, 2)
    ref, ref_g = run(selective_scan_reference, ops)
    out, out_g = run(selective_scan_chunked, ops, chunk=chunk)
    assert rel(out, ref) <= 1e-5
    for name, x, y in zip([k for k, v in ops.items() if v is not None], out_g, ref_g):
        assert rel(x, y) <= 1e-5, name


def test_default_chunk_keeps_a_step_in_cache_with_enough_chunks():
    from marinesnow.models import scan_chunked as scan

    for L, state in [(16384, 2048), (4096, 4096), (1024, 8192), (256, 16384), (20, 64), (5, 1), (1, 1)]:
        T = default_chunk(L, state)
        nc = -(-L // T)
        assert 1 <= T <= L and nc * T >= L
        assert T <= -(-L // min(L, scan._MIN_CHUNKS))  # no longer than 16 chunks would make them
        assert nc * state <= max(scan._SLICE_ELEMENTS, min(L, scan._MIN_CHUNKS) * state)
    assert default_chunk(16384, 2048) == 256  # the bench's shape: the measured best


def test_last_state_matches():
    ops = operands(torch.Generator().manual_seed(3), 2, 4, 29, 5, 2)
    with torch.no_grad():
        y1, h1 = selective_scan_reference(*ops.values(), True, True)
        y2, h2 = selective_scan_chunked(*ops.values(), True, True, chunk=6)
    assert h2.shape == (2, 4, 5) and rel(h2, h1) <= 1e-5 and rel(y2, y1) <= 1e-5


@pytest.mark.parametrize("chunk", [1, 8, 64, 256])
def test_chunked_is_finite_where_the_decay_underflows(chunk):
    # Δ ≈ 30 and A down to -16: a chunk decays by up to e^-120000. The log-space cumsum form
    # would need exp(+120000) (inf, then inf·0 = NaN); the chunked scan only multiplies decays.
    rng = torch.Generator().manual_seed(5)
    ops = operands(rng, 1, 4, 256, 16, 2, delta_scale=0.0)
    with torch.no_grad():
        ops["delta"].fill_(30.0)
        ops["A"].copy_(-torch.arange(1, 17).float().repeat(4, 1))
    ref, ref_g = run(selective_scan_reference, ops)
    out, out_g = run(selective_scan_chunked, ops, chunk=chunk)
    assert torch.isfinite(out).all() and all(torch.isfinite(x).all() for x in out_g)
    assert rel(out, ref) <= 1e-5
    for x, y in zip(out_g, ref_g):
        assert rel(x, y) <= 1e-5


def test_dispatch_and_errors():
    ops = operands(torch.Generator().manual_seed(1), 1, 2, 10, 3, 1)
    args = [ops[k] for k in ("u", "delta", "A", "B", "C")]
    with torch.no_grad():
        auto = selective_scan(*args, backend="auto")
        assert rel(auto, selective_scan(*args, backend="reference")) <= 1e-5
    assert "chunked" in available_backends("cpu") and "mamba_ssm" not in available_backends("cpu")
    with pytest.raises(ValueError, match="unknown selective-scan back end"):
        selective_scan(*args, backend="cuda-magic")
    with pytest.raises(RuntimeError, match="mamba_ssm"):
        selective_scan(*args, backend="mamba_ssm")
    with pytest.raises(ValueError, match="groups"):
        selective_scan(args[0], args[1], args[2], torch.zeros(1, 3, 3, 10), torch.zeros(1, 3, 3, 10))
    assert default_chunk(16384, 2048) * 128 >= 16384 and default_chunk(1) == 1


@pytest.mark.skipif("mamba_ssm" not in available_backends("cuda" if torch.cuda.is_available() else "cpu"),
                    reason="mamba_ssm's CUDA kernel is not importable here")
def test_mamba_ssm_equals_reference():  # runs on a GPU machine with mamba_ssm installed
    ops = operands(torch.Generator().manual_seed(11), 2, 8, 300, 16, 4)
    ops = {k: (v.detach().cuda().requires_grad_() if v is not None else None) for k, v in ops.items()}
    ref, ref_g = run(selective_scan_reference, ops)
    out, out_g = run(lambda *a: selective_scan(*a, backend="mamba_ssm"), ops)
    assert rel(out, ref) <= 1e-4
    for x, y in zip(out_g, ref_g):
        assert rel(x, y) <= 1e-3


# --------------------------------------------------------------------------- native


@pytest.fixture(scope="module")
def kernel():
    if native.library() is None:
        why = f"the native kernels did not build: {native.problem()}"
        if os.environ.get("CI"):
            pytest.fail(f"CI must test the native scan, but {why}")
        pytest.skip(why)


def _forward(fn, ops, softplus=True):
    with torch.no_grad():
        return fn(ops["u"], ops["delta"], ops["A"], ops["B"], ops["C"], ops["D"], ops["z"], ops["delta_bias"],
                  softplus, True)


# CASES (n from 1 to 8: the scalar states loop, and AVX2 at n = 8) plus the model's n = 16 and 24
NATIVE_CASES = [c[:5] + (c[6],) for c in CASES] + [(2, 8, 45, 16, 4, 100), (1, 6, 33, 24, 2, 101), (1, 4, 17, 16, 1, 102)]


@pytest.mark.parametrize("b,d,L,n,g,seed", NATIVE_CASES)
def test_native_equals_reference_outputs_and_last_state(kernel, b, d, L, n, g, seed):
    ops, softplus = seeded_case(b, d, L, n, g, seed)
    ref, ref_h = _forward(selective_scan_reference, ops, softplus)
    out, out_h = _forward(selective_scan_native, ops, softplus)
    assert out.shape == ref.shape == (b, d, L) and out_h.shape == ref_h.shape == (b, d, n)
    assert rel(out, ref) <= 1e-5 and rel(out_h, ref_h) <= 1e-5


def test_native_is_finite_where_the_decay_underflows(kernel):
    ops = operands(torch.Generator().manual_seed(5), 1, 4, 256, 16, 2, delta_scale=0.0)
    with torch.no_grad():
        ops["delta"].fill_(30.0)
        ops["A"].copy_(-torch.arange(1, 17).float().repeat(4, 1))
    ref, _ = _forward(selective_scan_reference, ops)
    out, _ = _forward(selective_scan_native, ops)
    assert torch.isfinite(out).all() and rel(out, ref) <= 1e-5


@pytest.mark.parametrize("b,d,L,n,g,seed", NATIVE_CASES)
def test_native_gradients_equal_the_references(kernel, b, d, L, n, g, seed):
    ops, softplus = seeded_case(b, d, L, n, g, seed)
    ref, ref_g = run(selective_scan_reference, ops, softplus)
    out, out_g = run(selective_scan_native, ops, softplus)
    assert rel(out, ref) <= 1e-5
    for name, x, y in zip([k for k, v in ops.items() if v is not None], out_g, ref_g):
        assert x.shape == y.shape
        assert rel(x, y) <= 1e-5, name


def test_native_with_mixed_groups_and_two_threads(kernel):
    # channels (forward) and groups, which own B's and C's gradients (backward), are split
    # between threads: the same bits as one thread
    ops = operands(torch.Generator().manual_seed(8), 2, 8, 500, 16, 4)
    ops["C"] = ops["C"][:, :2].detach().clone().requires_grad_()  # C with fewer groups than B
    ref, ref_g = run(selective_scan_reference, ops)
    _, ref_h = _forward(selective_scan_reference, ops)

    def native_run():
        return (*run(selective_scan_native, ops), _forward(selective_scan_native, ops)[1])

    one, one_g, one_h = native_run()
    torch.set_num_threads(2)
    try:
        two, two_g, two_h = native_run()
    finally:
        torch.set_num_threads(1)
    assert rel(one, ref) <= 1e-5 and rel(one_h, ref_h) <= 1e-5
    assert torch.equal(one, two) and torch.equal(one_h, two_h)
    for x, y, w in zip(one_g, ref_g, two_g):
        assert rel(x, y) <= 1e-5 and torch.equal(x, w)


def test_auto_takes_native_on_the_cpu_but_chunked_for_a_last_state_with_gradients(kernel):
    ops = operands(torch.Generator().manual_seed(4), 1, 4, 40, 16, 2)
    args = [ops[k] for k in ("u", "delta", "A", "B", "C", "D", "z", "delta_bias")]
    assert "native" in available_backends("cpu")
    with torch.no_grad():
        assert torch.equal(selective_scan(*args, True, backend="auto"), selective_scan(*args, True, backend="native"))
    y = selective_scan(*args, True, backend="auto")
    assert torch.equal(y, selective_scan(*args, True, backend="native"))
    y, h = selective_scan(*args, True, True, backend="auto")  # the chunked one: its state has a gradient
    assert h.requires_grad
    y, h = selective_scan(*args, True, True, backend="native")  # the native one gives it without
    assert not h.requires_grad and rel(h, selective_scan_reference(*args, True, True)[1]) <= 1e-5


def test_ss2d_block_gives_the_same_output_with_either_cpu_back_end(kernel):
    from marinesnow.models.ss2d import SS2D

    torch.manual_seed(0)
    m = SS2D(8, d_state=16).eval()
    x = torch.randn(2, 12, 10, 8)
    with torch.no_grad():
        fast = m(x)
        m.scan_backend = "chunked"
        slow = m(x)
    assert rel(fast, slow) <= 1e-5
