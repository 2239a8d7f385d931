"""The selective scan of Mamba (S6), one interface with interchangeable back ends.

For every batch ``b``, channel ``d`` and state ``n``, over positions ``t = 0 … L-1``::

    Δ   = softplus(delta + delta_bias)            (or delta + delta_bias without softplus)
    h_t = exp(Δ_t A) · h_{t-1} + Δ_t B_t u_t      (h_{-1} = 0)
    y_t = Σ_n C_t h_t + D u_t
    out = y · silu(z)                             (when z is given)

Shapes follow mamba_ssm's ``selective_scan_fn``:

* ``u``, ``delta``: ``(b, d, L)``; ``A``: ``(d, n)`` (real, negative for a stable scan);
* ``B``, ``C``: ``(b, g, n, L)`` (channel ``k`` reads group ``k // (d // g)``) or ``(b, n, L)``;
* ``D``, ``delta_bias``: ``(d,)`` or None; ``z``: ``(b, d, L)`` or None.

Returns ``out`` ``(b, d, L)`` in ``u``'s dtype (all arithmetic is float32), and with
``return_last_state`` also ``h_{L-1}`` ``(b, d, n)`` float32.

Back ends (:func:`selective_scan` ``backend=``):

* ``reference`` — the recurrence as written, one position at a time, autograd for the
  gradients. Slow; the ground truth of the tests.
* ``chunked`` — pure PyTorch, any device. The sequence is cut into chunks of ``chunk``
  positions; the chunks are scanned side by side (one vectorised step per position of a
  chunk, over all chunks at once, the chunks on the innermost, contiguous axis), the state
  entering each chunk comes from a short sequential pass over the chunk ends, and the
  gradients come from the reverse recurrence run the same way (a hand-written backward;
  the forward keeps only the chunk entries, the backward recomputes the other states a
  segment of positions at a time, in cache). Numerically safe at every chunk size: it only
  ever multiplies by decays ``exp(Δ A) ≤ 1`` and products of them, never by ``exp(-ΣΔA)`` or
  a division by a cumulative product, which is what overflows (inf, then NaN) in the
  log-space ``exp(S_t) · cumsum(exp(-S_s) …)`` formulation once a chunk decays by more than
  e^88. (Not the SSD / Mamba-2 form, a T×T matrix per chunk: that needs one decay per
  channel, and S6's ``A`` is ``(d, n)``, so it would cost T times the work of the
  recurrence per state element.)
* ``native`` — the recurrence compiled for the CPU (``scan_cpu.cpp``, see
  :mod:`marinesnow.models.native`; eight states per AVX2 vector with a vectorised exp), on
  CPU tensors, where the kernel builds. With autograd its backward recomputes each channel's
  states and runs the reverse recurrence (D, z and Δ's bias and softplus stay in autograd
  around it); ``return_last_state`` then gives the state without a gradient.
* ``mamba_ssm`` — mamba_ssm's fused CUDA kernel, when it is importable and the tensors are
  on a GPU.
* ``auto`` — ``mamba_ssm`` where it can run; else ``native`` where it can (CPU tensors, the
  kernel built; not when autograd and the last state are both wanted); else ``chunked``.
"""

from __future__ import annotations

import ctypes

import torch
import torch.nn.functional as F

from . import native
from .scan_chunked import _check, _delta, _groups, default_chunk, selective_scan_chunked

__all__ = ["BACKENDS", "available_backends", "default_chunk", "selective_scan", "selective_scan_chunked",
           "selective_scan_native", "selective_scan_reference"]

BACKENDS = ("reference", "chunked", "native", "mamba_ssm")


def _mamba_ssm_fn():
    try:
        from mamba_ssm.ops.selective_scan_interface import selective_scan_fn
    except Exception:  # ImportError, or a CUDA extension built for another torch
        return None
    return selective_scan_fn


def available_backends(device: str | torch.device = "cpu") -> list[str]:
    """The back ends that can run on ``device``."""
    out = ["reference", "chunked"]
    if torch.device(device).type == "cpu" and native.library() is not None:
        out.append("native")
    if torch.device(device).type == "cuda" and _mamba_ssm_fn() is not None:
        out.append("mamba_ssm")
    return out


def selective_scan(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                   return_last_state=False, *, backend: str = "auto", chunk: int | None = None):
    """The selective scan (see the module docstring for the shapes and the back ends).

    ``chunk``: positions per chunk for the ``chunked`` back end (default: :func:`default_chunk`).
    """
    if backend == "auto":
        if u.is_cuda:
            backend = "mamba_ssm" if _mamba_ssm_fn() is not None else "chunked"
        else:
            backend = ("native" if _native_can_run(u, delta, A, B, C, D, z, delta_bias, return_last_state=return_last_state)
                       else "chunked")
    if backend == "native":
        return selective_scan_native(u, delta, A, B, C, D, z, delta_bias, delta_softplus, return_last_state)
    if backend == "reference":
        return selective_scan_reference(u, delta, A, B, C, D, z, delta_bias, delta_softplus, return_last_state)
    if backend == "chunked":
        return selective_scan_chunked(u, delta, A, B, C, D, z, delta_bias, delta_softplus, return_last_state,
                                      chunk=chunk)
    if backend == "mamba_ssm":
        fn = _mamba_ssm_fn()
        if fn is None or not u.is_cuda:
            raise RuntimeError("the mamba_ssm back end needs mamba_ssm installed and CUDA tensors")
        return fn(u.contiguous(), delta.contiguous(), A.contiguous(), B.contiguous(), C.contiguous(),
                  None if D is None else D.contiguous(), None if z is None else z.contiguous(),
                  None if delta_bias is None else delta_bias.contiguous(), delta_softplus, return_last_state)
    raise ValueError(f"unknown selective-scan back end {backend!r}; choose one of {BACKENDS + ('auto',)}")


# --------------------------------------------------------------------------- native


def _native_can_run(*tensors, return_last_state=False) -> bool:
    ts = [t for t in tensors if t is not None]
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in ts)
    return not (grad and return_last_state) and all(t.device.type == "cpu" for t in ts) and native.library() is not None


class _NativeScan(torch.autograd.Function):
    """``y_t = Σ_n C_t h_t`` of the recurrence (no D, no z) from float32 ``u``, ``Δ`` (b, d, L),
    ``A`` (d, n) and transposed ``B``, ``C`` (b, g, L, n); first-order gradients."""

    @staticmethod
    def forward(ctx, u, dt, A, Bt, Ct):
        y, _ = _native_forward(u, dt, A, Bt, Ct, None, None)
        ctx.save_for_backward(u, dt, A, Bt, Ct)
        return y

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy):
        u, dt, A, Bt, Ct = ctx.saved_tensors
        b, d, L = u.shape
        g, n = Bt.shape[1], A.shape[1]
        gy = gy.float().contiguous()
        gu, gdt = torch.empty_like(u), torch.empty_like(dt)
        gA = torch.empty((b, d, n), dtype=torch.float32)
        gB, gC = torch.zeros_like(Bt), torch.zeros_like(Ct)
        if L:
            native.library().ms_scan_backward_f32(
                (ctypes.c_int64 * 5)(b, d, L, n, g), u.data_ptr(), dt.data_ptr(), A.data_ptr(), Bt.data_ptr(),
                Ct.data_ptr(), gy.data_ptr(), gu.data_ptr(), gdt.data_ptr(), gA.data_ptr(), gB.data_ptr(),
                gC.data_ptr(), torch.get_num_threads())
        else:
            gA.zero_()
        return gu, gdt, gA.sum(0), gB, gC


def _native_forward(u, dt, A, Bt, Ct, D, z):
    """The kernel's forward on float32 contiguous operands (``D``, ``z`` optional): (out, last)."""
    b, d, L = u.shape
    g, n = Bt.shape[1], A.shape[1]
    out = torch.empty((b, d, L), dtype=torch.float32)
    last = torch.zeros((b, d, n), dtype=torch.float32)
    if L:
        native.library().ms_scan_forward_f32(
            (ctypes.c_int64 * 5)(b, d, L, n, g), u.data_ptr(), dt.data_ptr(), A.data_ptr(), Bt.data_ptr(),
            Ct.data_ptr(), None if D is None else D.data_ptr(), None if z is None else z.data_ptr(), out.data_ptr(),
            last.data_ptr(), torch.get_num_threads())
    return out, last


def selective_scan_native(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                          return_last_state=False):
    """The compiled CPU recurrence (float32, see the module docstring); RuntimeError where it
    cannot run (a non-CPU tensor, or the kernel not built: :func:`native.problem`)."""
    b, d, L, n = _check(u, delta, A, B, C)
    ts = [t for t in (u, delta, A, B, C, D, z, delta_bias) if t is not None]
    if any(t.device.type != "cpu" for t in ts):
        raise RuntimeError("the native selective scan runs on CPU tensors")
    if native.library() is None:
        raise RuntimeError(f"the native selective scan is unavailable: {native.problem()}")
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in ts)
    dt = _delta(delta, delta_bias, delta_softplus).contiguous()  # Δ: vectorised here, in autograd
    Bt, Ct = (_groups(M).float().transpose(-1, -2) for M in (B, C))  # (b, g, L, n): a position's states contiguous
    if Bt.shape[1] != Ct.shape[1]:  # one group count for both: repeat the coarser one
        g = max(Bt.shape[1], Ct.shape[1])
        Bt, Ct = (M.repeat_interleave(g // M.shape[1], dim=1) for M in (Bt, Ct))
    Bt, Ct, uf, Af = Bt.contiguous(), Ct.contiguous(), u.float().contiguous(), A.float().contiguous()
    if not grad:
        f32 = [None if t is None else t.detach().float().contiguous() for t in (D, z)]
        out, last = _native_forward(uf.detach(), dt.detach(), Af.detach(), Bt.detach(), Ct.detach(), *f32)
        out = out.to(u.dtype)
        return (out, last) if return_last_state else out
    y = _NativeScan.apply(uf, dt, Af, Bt, Ct)
    if D is not None:
        y = y + uf * D.float()[:, None]
    if z is not None:
        y = y * F.silu(z.float())
    y = y.to(u.dtype)
    if return_last_state:
        with torch.no_grad():
            _, last = _native_forward(uf, dt, Af, Bt, Ct, None, None)
        return y, last
    return y


# --------------------------------------------------------------------------- reference


def selective_scan_reference(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                             return_last_state=False):
    """The recurrence one position at a time (float32, autograd). The ground truth."""
    b, d, L, n = _check(u, delta, A, B, C)
    dtype = u.dtype
    uf = u.float()
    dt = _delta(delta, delta_bias, delta_softplus)
    Bg, Cg = _groups(B).float(), _groups(C).float()
    k = d // Bg.shape[1]
    Bd = Bg.repeat_interleave(k, dim=1)  # (b, d, n, L): each channel's B
    Cd = _groups(C).float().repeat_interleave(d // Cg.shape[1], dim=1)
    dA = torch.exp(dt.unsqueeze(2) * A.float().unsqueeze(-1))  # (b, d, n, L)
    dBu = (dt * uf).unsqueeze(2) * Bd  # (b, d, n, L)
    h = uf.new_zeros(b, d, n)
    ys = []
    # unbind, not [..., t]: the backward of one unbind is one stack, that of L index
    # operations is L full-size scatters
    for a_t, bu_t, c_t in zip(dA.unbind(-1), dBu.unbind(-1), Cd.unbind(-1)):
        h = a_t * h + bu_t
        ys.append((h * c_t).sum(-1))
    y = torch.stack(ys, dim=-1) if ys else uf.new_zeros(b, d, 0)
    if D is not None:
        y = y + uf * D.float()[:, None]
    if z is not None:
        y = y * F.silu(z.float())
    y = y.to(dtype)
    return (y, h) if return_last_state else y
