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
  chunk, over all chunks at once), the state entering each chunk comes from a short
  sequential pass over the chunk ends, and the gradients come from the reverse recurrence
  run the same way (a hand-written backward; states are recomputed, not stored between
  forward and backward). Numerically safe at every chunk size: it only ever multiplies by
  decays ``exp(Δ A) ≤ 1`` and products of them, never by ``exp(-ΣΔA)`` or a division by a
  cumulative product, which is what overflows (inf, then NaN) in the log-space
  ``exp(S_t) · cumsum(exp(-S_s) …)`` formulation once a chunk decays by more than e^88.
* ``mamba_ssm`` — mamba_ssm's fused CUDA kernel, when it is importable and the tensors are
  on a GPU.
* ``auto`` — ``mamba_ssm`` where it can run, else ``chunked``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

BACKENDS = ("reference", "chunked", "mamba_ssm")


def _mamba_ssm_fn():
    try:
        from mamba_ssm.ops.selective_scan_interface import selective_scan_fn
    except Exception:  # ImportError, or a CUDA extension built for another torch
        return None
    return selective_scan_fn


def available_backends(device: str | torch.device = "cpu") -> list[str]:
    """The back ends that can run on ``device``."""
    out = ["reference", "chunked"]
    if torch.device(device).type == "cuda" and _mamba_ssm_fn() is not None:
        out.append("mamba_ssm")
    return out


def selective_scan(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                   return_last_state=False, *, backend: str = "auto", chunk: int | None = None):
    """The selective scan (see the module docstring for the shapes and the back ends).

    ``chunk``: positions per chunk for the ``chunked`` back end (default: about √L).
    """
    if backend == "auto":
        backend = "mamba_ssm" if u.is_cuda and _mamba_ssm_fn() is not None else "chunked"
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


def _check(u, delta, A, B, C):
    b, d, L = u.shape
    if delta.shape != u.shape:
        raise ValueError(f"delta {tuple(delta.shape)} must match u {tuple(u.shape)}")
    if A.dim() != 2 or A.shape[0] != d:
        raise ValueError(f"A must be (d={d}, n), got {tuple(A.shape)}")
    n = A.shape[1]
    for name, M in (("B", B), ("C", C)):
        if M.dim() not in (3, 4) or M.shape[0] != b or M.shape[-2] != n or M.shape[-1] != L:
            raise ValueError(f"{name} must be (b, g, n, L) or (b, n, L) with b={b}, n={n}, L={L}; "
                             f"got {tuple(M.shape)}")
        if M.dim() == 4 and d % M.shape[1]:
            raise ValueError(f"{name} has {M.shape[1]} groups, which do not divide d={d}")
    return b, d, L, n


def _groups(M: torch.Tensor) -> torch.Tensor:
    return M.unsqueeze(1) if M.dim() == 3 else M


def _delta(delta, delta_bias, softplus):
    dt = delta.float()
    if delta_bias is not None:
        dt = dt + delta_bias.float()[:, None]
    return F.softplus(dt) if softplus else dt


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


# --------------------------------------------------------------------------- chunked


# Elements of one step's state slice (nc·b·d·n) worth keeping in cache: about 1 MB of float32.
_SLICE_BUDGET = 1 << 18


def default_chunk(L: int, state: int = 1) -> int:
    """Positions per chunk for a scan of length ``L`` whose state has ``state = b·d·n`` elements.

    Each vectorised step works on ``nc · state`` elements (``nc`` chunks). The step count is
    ``2T + nc`` (two sweeps within the chunks, one over the chunk ends), smallest at
    ``nc = √(2L)``; ``nc`` is capped so that one step's slice stays cache-sized.
    """
    L = max(int(L), 1)
    nc = max(1, min(int(round(math.sqrt(2 * L))), _SLICE_BUDGET // max(int(state), 1), L))
    return -(-L // nc)


class _Layout:
    """Step-major chunk layout: position ``t = c·T + j`` lives at ``[j, c]``.

    A ``(b, *ch, L)`` tensor becomes ``(T, nc, b, *ch)``, zero-padded at the end to ``nc·T``
    (a padded position has Δ = 0: decay 1, input 0, so the state passes through unchanged).
    Every slice ``[j]`` is contiguous: one vectorised step advances all chunks at once.
    """

    def __init__(self, L: int, T: int):
        self.L, self.T = L, T
        self.nc = max(1, -(-L // T))
        self.pad = self.nc * T - L

    def to_steps(self, x: torch.Tensor) -> torch.Tensor:  # (b, *ch, L) -> (T, nc, b, *ch)
        x = F.pad(x, (0, self.pad))
        x = x.reshape(*x.shape[:-1], self.nc, self.T)
        nd = x.dim()
        return x.permute(nd - 1, nd - 2, *range(nd - 2)).contiguous()

    def from_steps(self, x: torch.Tensor) -> torch.Tensor:  # (T, nc, b, *ch) -> (b, *ch, L)
        nd = x.dim()
        x = x.permute(*range(2, nd), 1, 0)
        return x.reshape(*x.shape[:-2], self.nc * self.T)[..., : self.L].contiguous()


class _Steps:
    """The scan's operands in step layout, and the vectorised steps over them.

    ``dts`` Δ and ``x`` Δ·u: ``(T, nc, b, g, k)``; ``Bs``, ``Cs``: ``(T, nc, b, g, n)``;
    ``A``: ``(g, k, n)``. States are ``(nc, b, g, k, n)``: one slice, all chunks.
    """

    def __init__(self, dts, uf, A, Bs, Cs):
        self.dts, self.uf, self.A, self.Bs, self.Cs = dts, uf, A, Bs, Cs
        self.x = dts * uf
        self.T = dts.shape[0]

    def decay(self, j: int, out: torch.Tensor) -> torch.Tensor:
        """``exp(Δ_j A)`` of every chunk's position ``j``, into ``out``. Always <= 1."""
        torch.mul(self.dts[j].unsqueeze(-1), self.A, out=out)
        return out.exp_()

    def step(self, h: torch.Tensor, j: int, a: torch.Tensor) -> torch.Tensor:
        """``h ← exp(Δ_j A) h + Δ_j u_j B_j`` in place (``a`` is scratch)."""
        h.mul_(self.decay(j, a))
        return h.addcmul_(self.x[j].unsqueeze(-1), self.Bs[j].unsqueeze(-2))

    def total_decay(self, first: int = 0) -> torch.Tensor:
        """``exp(A Σ_{j >= first} Δ_j)`` per chunk: the decay across it. Always <= 1."""
        return torch.exp(self.dts[first:].sum(0).unsqueeze(-1) * self.A)

    def entry_states(self):
        """The state entering each chunk ``(nc, b, g, k, n)`` and the final state ``(b, g, k, n)``.

        Every chunk's end state from zero (a sweep over the chunk positions, all chunks at
        once), then the entries sequentially over the chunk ends.
        """
        h = self.x.new_zeros(*self.x.shape[1:], self.A.shape[-1])
        a = torch.empty_like(h)
        for j in range(self.T):
            self.step(h, j, a)
        total = self.total_decay()
        h0 = torch.zeros_like(h)
        for c in range(1, h.shape[0]):
            torch.addcmul(h[c - 1], total[c - 1], h0[c - 1], out=h0[c])
        return h0, torch.addcmul(h[-1], total[-1], h0[-1])

    def outputs(self, h0: torch.Tensor) -> torch.Tensor:
        """``y = Σ_n C h`` at every position ``(T, nc, b, g, k)``, from the chunk entries."""
        h, a = h0.clone(), torch.empty_like(h0)
        y = torch.empty_like(self.x)
        for j in range(self.T):
            self.step(h, j, a)
            y[j] = torch.einsum("cbgkn,cbgn->cbgk", h, self.Cs[j])
        return y

    def states(self, h0: torch.Tensor) -> torch.Tensor:
        """Every state ``(T, nc, b, g, k, n)`` (the backward needs them all)."""
        H = h0.new_empty(self.T, *h0.shape)
        a = torch.empty_like(h0)
        prev = h0
        for j in range(self.T):
            torch.mul(prev, self.decay(j, a), out=H[j])
            H[j].addcmul_(self.x[j].unsqueeze(-1), self.Bs[j].unsqueeze(-2))
            prev = H[j]
        return H


class _ChunkedScan(torch.autograd.Function):
    @staticmethod
    def _operands(u, delta, A, B, C, delta_bias, softplus, T):
        b, d, L = u.shape
        Bg, Cg = _groups(B), _groups(C)
        g, n = Bg.shape[1], A.shape[1]
        k = d // g
        lay = _Layout(L, T)
        pre = delta.float() if delta_bias is None else delta.float() + delta_bias.float()[:, None]
        dt = F.softplus(pre) if softplus else pre
        steps = _Steps(lay.to_steps(dt.reshape(b, g, k, L)), lay.to_steps(u.float().reshape(b, g, k, L)),
                       A.float().reshape(g, k, n), lay.to_steps(Bg.float()), lay.to_steps(Cg.float()))
        return lay, steps, pre

    @staticmethod
    def forward(ctx, u, delta, A, B, C, D, z, delta_bias, softplus, T):
        b, d, L = u.shape
        lay, st, _ = _ChunkedScan._operands(u, delta, A, B, C, delta_bias, softplus, T)
        h0, last = st.entry_states()
        y = lay.from_steps(st.outputs(h0)).reshape(b, d, L)
        if D is not None:
            y = y + u.float() * D.float()[:, None]
        out = y if z is None else y * F.silu(z.float())
        ctx.save_for_backward(u, delta, A, B, C, D, z, delta_bias)
        ctx.softplus, ctx.T = softplus, T
        ctx.mark_non_differentiable(last)
        return out.to(u.dtype), last.reshape(b, d, A.shape[1])

    @staticmethod
    def backward(ctx, dout, _dlast):
        u, delta, A, B, C, D, z, delta_bias = ctx.saved_tensors
        softplus, T = ctx.softplus, ctx.T
        b, d, L = u.shape
        n = A.shape[1]
        lay, st, pre = _ChunkedScan._operands(u, delta, A, B, C, delta_bias, softplus, T)
        g, k = st.A.shape[:2]
        h0, _ = st.entry_states()
        H = st.states(h0)  # recomputed, not kept from the forward: memory stays O(inputs)

        dout = dout.float()
        dz = None
        if z is not None:
            zf = z.float()
            sz = torch.sigmoid(zf)
            y = lay.from_steps(torch.matmul(H, st.Cs.unsqueeze(-1)).squeeze(-1)).reshape(b, d, L)
            if D is not None:
                y = y + u.float() * D.float()[:, None]
            dz = dout * y * sz * (1 + zf * (1 - sz))  # silu'(z) = σ(z)(1 + z(1 − σ(z)))
            dy = dout * zf * sz
        else:
            dy = dout
        dD = (dy * u.float()).sum((0, 2)) if D is not None else None
        dys = lay.to_steps(dy.reshape(b, g, k, L))  # (T, nc, b, g, k)

        # The adjoint G_t = dL/dh_t follows the reverse recurrence G_t = C_t dy_t + a_{t+1} G_{t+1}:
        # chunk-local sweeps from each chunk's end, then what flows into each chunk's end from
        # the next one, then the sweep again with the gradients of every position on the way.
        a = torch.empty_like(h0)
        G = torch.zeros_like(h0)
        for j in range(T - 1, -1, -1):
            if j < T - 1:
                G.mul_(st.decay(j + 1, a))
            G.addcmul_(dys[j].unsqueeze(-1), st.Cs[j].unsqueeze(-2))
        inner = st.total_decay(1)  # decay from a chunk's end back to its first position
        first = st.decay(0, torch.empty_like(h0))
        nc = G.shape[0]
        G0 = G
        G = torch.zeros_like(G0)  # a_{next,0} G_{next,0}: flows into each chunk's last position
        for c in range(nc - 1, 0, -1):
            torch.mul(first[c], torch.addcmul(G0[c], inner[c], G[c]), out=G[c - 1])

        accA = torch.zeros_like(h0)
        q = torch.empty_like(h0)
        ddt = torch.empty_like(st.x)
        GB = torch.empty_like(st.x)
        dB = torch.empty_like(st.Bs)
        dC = torch.empty_like(st.Cs)
        for j in range(T - 1, -1, -1):
            if j < T - 1:
                G.mul_(a)  # a = decay(j + 1), from the previous iteration
            G.addcmul_(dys[j].unsqueeze(-1), st.Cs[j].unsqueeze(-2))  # G_j
            st.decay(j, a)
            torch.mul(G, a, out=q).mul_(H[j - 1] if j else h0)  # dL/da_j · a_j
            accA.addcmul_(q, st.dts[j].unsqueeze(-1))
            GB[j] = torch.matmul(G, st.Bs[j].unsqueeze(-1)).squeeze(-1)
            ddt[j] = q.mul_(st.A).sum(-1)
            dB[j] = torch.matmul(st.x[j].unsqueeze(-2), G).squeeze(-2)
            dC[j] = torch.matmul(dys[j].unsqueeze(-2), H[j]).squeeze(-2)
        ddt.addcmul_(GB, st.uf)
        dA = accA.sum((0, 1)).reshape(d, n)
        du = lay.from_steps(GB.mul_(st.dts)).reshape(b, d, L)
        if D is not None:
            du = du + dy * D.float()[:, None]
        dB, dC = lay.from_steps(dB), lay.from_steps(dC)  # (b, g, n, L)
        if B.dim() == 3:
            dB = dB.squeeze(1)
        if C.dim() == 3:
            dC = dC.squeeze(1)
        ddelta = lay.from_steps(ddt).reshape(b, d, L)
        if softplus:
            ddelta = ddelta * torch.sigmoid(pre)
        ddelta_bias = ddelta.sum((0, 2)) if delta_bias is not None else None

        def cast(grad, like):
            return None if grad is None or like is None else grad.to(like.dtype)

        return (cast(du, u), cast(ddelta, delta), cast(dA, A), cast(dB, B), cast(dC, C), cast(dD, D),
                cast(dz, z), cast(ddelta_bias, delta_bias), None, None)


def selective_scan_chunked(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                           return_last_state=False, chunk: int | None = None):
    """The chunked back end (see the module docstring); ``chunk`` defaults to :func:`default_chunk`."""
    b, d, L, n = _check(u, delta, A, B, C)
    T = default_chunk(L, b * d * n) if chunk is None else int(chunk)
    if T < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    T = min(T, max(L, 1))
    if L == 0:
        out = u.new_zeros(b, d, 0)
        return (out, u.new_zeros(b, d, n, dtype=torch.float32)) if return_last_state else out
    out, last = _ChunkedScan.apply(u, delta, A, B, C, D, z, delta_bias, bool(delta_softplus), T)
    return (out, last) if return_last_state else out
