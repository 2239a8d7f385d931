"""The ``chunked`` selective-scan back end (see :mod:`marinesnow.models.scan` for the
interface and the reference): chunks scanned side by side, a hand-written backward, and the
shape checks every back end shares."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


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


# --------------------------------------------------------------------------- chunked


def default_chunk(L: int, state: int = 1) -> int:
    """Positions per chunk for a scan of length ``L`` whose state has ``state = b·d·n`` elements.

    Every vectorised step works on ``nc · state`` elements (``nc = ⌈L / T⌉`` chunks, the
    innermost, contiguous axis). Per step the Python cost is fixed and the arithmetic grows
    with ``nc``; a slice of at most 128 K floats (512 KB) keeps a step's few tensors in L2.
    Measured on the bench's shape (L = 128², state 2048, 1 thread, side by side): T = 256
    (nc 64) is best, T = 512 a few % slower, T = 128 (1 MB slices) about 15 % slower.
    """
    L, state = max(int(L), 1), max(int(state), 1)
    nc = max(1, min(L, _SLICE_ELEMENTS // state, int(math.isqrt(L))))
    nc = max(nc, min(L, _MIN_CHUNKS))
    return -(-L // nc)


# One step's slice of the state (nc·b·d·n floats) that stays in cache; and the fewest chunks
# worth a vectorised step at all (below this the steps are too small to amortise Python).
_SLICE_ELEMENTS = 1 << 17
_MIN_CHUNKS = 16
# Positions per segment of the backward's reverse sweep (its states are recomputed a segment at a time).
_SEGMENT = 8


class _Layout:
    """Chunk layout: position ``t = c·T + j`` lives at ``[j, …, c]``, chunks innermost.

    A ``(*rows, L)`` tensor becomes ``(T, *rows, nc)`` (one 2-D transpose), zero-padded at
    the end to ``nc·T`` (a padded position has Δ = 0: decay 1, input 0, so the state passes
    through unchanged). Slice ``[j]`` is contiguous with the chunks innermost, so every
    broadcast of a step (over ``n`` or over the channels) runs along contiguous memory.
    """

    def __init__(self, L: int, T: int):
        self.L, self.T = L, T
        self.nc = max(1, -(-L // T))
        self.pad = self.nc * T - L

    def to_steps(self, x: torch.Tensor) -> torch.Tensor:  # (*rows, L) -> (T, *rows, nc)
        rows = x.shape[:-1]
        if self.pad:
            x = F.pad(x, (0, self.pad))
        return x.reshape(-1, self.T).t().contiguous().reshape(self.T, *rows, self.nc)

    def from_steps(self, x: torch.Tensor) -> torch.Tensor:  # (T, *rows, nc) -> (*rows, L)
        rows = x.shape[1:-1]
        x = x.reshape(self.T, -1).t().reshape(*rows, self.nc * self.T)
        return x[..., : self.L].contiguous()


class _Steps:
    """The scan's operands in chunk layout, as views that broadcast against a state.

    States are ``(b, g, k, n, nc)``: one position of every chunk. ``dt0``, ``u0``, ``x0``
    (Δ·u): ``(T, b, g, k, nc)``; ``B0``, ``C0``: ``(T, b, g, n, nc)``; per position ``j``,
    ``dt[j]``, ``x[j]``: ``(b, g, k, 1, nc)``, ``B[j]``, ``C[j]``: ``(b, g, 1, n, nc)``;
    ``A``: ``(g, k, n, 1)``.
    """

    def __init__(self, lay: _Layout, dt0, u0, A, B0, C0):
        self.lay, self.T = lay, lay.T
        self.dt0, self.u0, self.B0, self.C0 = dt0, u0, B0, C0
        _, b, g, k, nc = dt0.shape
        n = A.shape[1]
        self.shape = (b, g, k, n, nc)
        self.x0 = dt0 * u0
        # per-position views (unbound once: indexing a tensor per step costs more than the step)
        self.dt, self.x = dt0.unsqueeze(-2).unbind(0), self.x0.unsqueeze(-2).unbind(0)
        self.B, self.C = B0.unsqueeze(3).unbind(0), C0.unsqueeze(3).unbind(0)
        self.A = A.float().reshape(g, k, n, 1)

    @classmethod
    def of(cls, lay: _Layout, dt, u, A, B, C):
        """From ``dt`` (Δ, softplus applied), ``u``: ``(b, d, L)``; ``B``, ``C``: ``(b, g, n, L)``."""
        b, d, L = u.shape
        g = B.shape[1]
        return cls(lay, lay.to_steps(dt.reshape(b, g, d // g, L)), lay.to_steps(u.float().reshape(b, g, d // g, L)),
                   A, lay.to_steps(B.float()), lay.to_steps(C.float()))

    def decay(self, j: int, out: torch.Tensor) -> torch.Tensor:
        """``exp(Δ_j A)`` of every chunk's position ``j``, into ``out``. Always <= 1."""
        return torch.mul(self.dt[j], self.A, out=out).exp_()

    def decay_over(self, first: int = 0) -> torch.Tensor:
        """``exp(A Σ_{j >= first} Δ_j)`` per chunk, the decay across it: ``(b, g, k, n, nc)``, <= 1."""
        return torch.exp(self.dt0[first:].sum(0).unsqueeze(-2) * self.A)

    def step(self, h: torch.Tensor, j: int, a: torch.Tensor) -> torch.Tensor:
        """``h ← exp(Δ_j A) h + Δ_j u_j B_j`` in place (``a`` is scratch)."""
        return h.mul_(self.decay(j, a)).addcmul_(self.x[j], self.B[j])

    def chunk_entries(self):
        """The state entering each chunk and the state after the last position, ``(b, g, k, n, nc)``.

        Each chunk's end state from zero (one sweep over the positions, all chunks at
        once), then the entries one chunk after the other: ``h0_c = decay_{c-1} h0_{c-1} + end_{c-1}``.
        """
        h = torch.mul(self.x[0], self.B[0])
        a = torch.empty_like(h)
        for j in range(1, self.T):
            self.step(h, j, a)
        return _carry(h, self.decay_over())


def _carry(end: torch.Tensor, decay: torch.Tensor):
    """``e_0 = 0, e_c = decay_{c-1} e_{c-1} + end_{c-1}`` over the last axis; returns ``(e, decay_last e_last + end_last)``."""
    end, decay = end.movedim(-1, 0).contiguous(), decay.movedim(-1, 0).contiguous()
    e = torch.zeros_like(end)
    for c in range(1, e.shape[0]):
        torch.addcmul(end[c - 1], decay[c - 1], e[c - 1], out=e[c])
    last = torch.addcmul(end[-1], decay[-1], e[-1])
    return e.movedim(0, -1).contiguous(), last


def _carry_back(start: torch.Tensor, inner: torch.Tensor, first: torch.Tensor) -> torch.Tensor:
    """Adjoints flowing into each chunk's last position from the next one (the reverse of :func:`_carry`).

    ``start``: each chunk's chunk-local adjoint at its first position; ``inner``: the decay
    from a chunk's last position back to its first; ``first``: the decay of a chunk's first
    position. ``g_{nc-1} = 0, g_c = first_{c+1} (start_{c+1} + inner_{c+1} g_{c+1})``.
    """
    start, inner, first = (t.movedim(-1, 0).contiguous() for t in (start, inner, first))
    g = torch.zeros_like(start)
    for c in range(g.shape[0] - 2, -1, -1):
        torch.mul(first[c + 1], torch.addcmul(start[c + 1], inner[c + 1], g[c + 1]), out=g[c])
    return g.movedim(0, -1).contiguous()


class _ChunkedScan(torch.autograd.Function):
    @staticmethod
    def forward(ctx, u, delta, A, B, C, D, z, delta_bias, softplus, T):
        b, d, L = u.shape
        lay = _Layout(L, T)
        dt = delta.float() if delta_bias is None else delta.float() + delta_bias.float()[:, None]
        st = _Steps.of(lay, F.softplus(dt) if softplus else dt, u, A, _groups(B), _groups(C))
        h0, last = st.chunk_entries()
        # the outputs: the sweep again from the true entries, y_j = Σ_n C_j h_j
        h, a, tmp = h0.clone(), torch.empty_like(h0), torch.empty_like(h0)
        ys = st.x0.new_empty(st.x0.shape)
        for j in range(T):
            st.step(h, j, a)
            torch.sum(torch.mul(h, st.C[j], out=tmp), -2, out=ys[j])
        if D is not None:
            ys.addcmul_(st.u0, D.float().reshape(*st.shape[1:3], 1))
        y = lay.from_steps(ys).reshape(b, d, L)
        out = y if z is None else y * F.silu(z.float())
        # kept for the backward: Δ, B and C in chunk layout (in place of the inputs they are made
        # of; Δ after the softplus, whose derivative σ = 1 − exp(−softplus) it gives back), u
        # itself (usually alive anyway: a view of what the caller keeps), the chunk entries
        # (1/T of the states) and, when gated, y before the gate; every other state is recomputed
        ctx.save_for_backward(st.dt0, u, A, st.B0, st.C0, D, z, h0, y if z is not None else None)
        ctx.lay, ctx.softplus = lay, softplus
        # the inputs' dtypes and ranks, for the gradients
        ctx.like = [None if x is None else (x.dtype, x.dim()) for x in (u, delta, A, B, C, D, z, delta_bias)]
        ctx.mark_non_differentiable(last)
        return out.to(u.dtype), last.reshape(b, d, A.shape[1])

    @staticmethod
    def backward(ctx, dout, _dlast):
        dt0, u, A, B0, C0, D, z, h0, y = ctx.saved_tensors
        lay, softplus, like = ctx.lay, ctx.softplus, ctx.like
        _, b, g, k, nc = dt0.shape
        u0 = lay.to_steps(u.float().reshape(b, g, k, lay.L))
        st = _Steps(lay, dt0, u0, A, B0, C0)
        T, L = lay.T, lay.L

        dout = dout.float()
        dz = None
        if z is not None:
            zf = z.float()
            sz = torch.sigmoid(zf)
            dz = dout * y * sz * (1 + zf * (1 - sz))  # silu'(z) = σ(z)(1 + z(1 − σ(z)))
            dy = dout * zf * sz
        else:
            dy = dout
        dys = lay.to_steps(dy.reshape(b, g, k, L))  # (T, b, g, k, nc)
        x, Bs, Cs, dts, dyl = st.x, st.B, st.C, st.dt, dys.unsqueeze(-2).unbind(0)

        # The states, recomputed from the chunk entries: one sweep keeps every S-th (the entry
        # of each segment of S positions) and takes dC_j = Σ_k dy_j h_j on the way; the reverse
        # sweep below recomputes a segment at a time into cache-sized buffers.
        S = min(T, _SEGMENT)
        entries = h0.new_empty(-(-T // S), *h0.shape)
        dC = torch.empty_like(B0)  # (T, b, g, n, nc)
        a, tmp = torch.empty_like(h0), torch.empty_like(h0)
        h = h0.clone()
        for j in range(T):
            if j % S == 0:
                entries[j // S].copy_(h)
            st.step(h, j, a)
            torch.sum(torch.mul(h, dyl[j], out=tmp), 2, out=dC[j])

        # The adjoint G_t = dL/dh_t follows G_t = C_t dy_t + exp(Δ_{t+1} A) G_{t+1}: chunk-local
        # sweeps from each chunk's end, then what flows into each chunk's end from the next one,
        # then the sweep again from those, with the gradients of every position on the way.
        # (A reverse sweep rather than Σ_j C_j dy_j Π_{i<=j} a_i along the forward one: such
        # running products of decays linger in the subnormal range, and subnormals are slow.)
        G = torch.mul(dyl[T - 1], Cs[T - 1])
        for j in range(T - 2, -1, -1):
            G.mul_(st.decay(j + 1, a)).addcmul_(dyl[j], Cs[j])
        G = _carry_back(G, st.decay_over(1), st.decay(0, torch.empty_like(h0)))

        accA = torch.zeros_like(h0)
        q = torch.empty_like(h0)
        ddt = torch.empty_like(st.x0)  # (T, b, g, k, nc)
        GB = torch.empty_like(st.x0)
        dB = torch.empty_like(dC)
        decays = h0.new_empty(S, *h0.shape)  # a_j = exp(Δ_j A) over a segment
        carried = h0.new_empty(S, *h0.shape)  # a_j h_{j-1}
        a_next = torch.empty_like(h0)  # a_{j+1} for the last position of a segment
        for s in range(entries.shape[0] - 1, -1, -1):
            j0, j1 = s * S, min(T, (s + 1) * S)
            h.copy_(entries[s])
            for j in range(j0, j1):
                st.decay(j, decays[j - j0])
                torch.mul(h, decays[j - j0], out=carried[j - j0])
                if j < j1 - 1:
                    torch.addcmul(carried[j - j0], x[j], Bs[j], out=h)
            for j in range(j1 - 1, j0 - 1, -1):
                i = j - j0
                if j < T - 1:
                    G.mul_(decays[i + 1] if j + 1 < j1 else a_next)
                G.addcmul_(dyl[j], Cs[j])  # G_j
                torch.mul(G, carried[i], out=q)  # dL/da_j · a_j
                accA.addcmul_(q, dts[j])
                torch.sum(q.mul_(st.A), -2, out=ddt[j])
                torch.sum(torch.mul(G, Bs[j], out=q), -2, out=GB[j])
                torch.sum(torch.mul(G, x[j], out=q), 2, out=dB[j])
            a_next.copy_(decays[0])

        return _input_grads(lay, like, softplus, dt0, u0, D, dys, ddt, GB, accA, dB, dC, dz)


def _input_grads(lay, like, softplus, dt0, u0, D, dys, ddt, GB, accA, dB, dC, dz):
    """The backward's per-step gradients, back in the inputs' layouts and dtypes."""
    _, b, g, k, _ = dt0.shape
    d, L, n = g * k, lay.L, accA.shape[-2]
    ddt.addcmul_(GB, u0)  # dL/dΔ; GB = dL/d(Δu)
    if softplus:
        ddt.mul_(torch.expm1(-dt0).neg_())  # softplus' = σ(pre) = 1 − exp(−softplus(pre))
    du = GB.mul_(dt0)
    dD = None
    if D is not None:
        du.addcmul_(dys, D.float().reshape(g, k, 1))
        dD = (dys * u0).sum((0, 1, 4)).reshape(d)
    dA = accA.sum((0, -1)).reshape(d, n)
    du = lay.from_steps(du).reshape(b, d, L)
    ddelta = lay.from_steps(ddt).reshape(b, d, L)
    dB, dC = lay.from_steps(dB), lay.from_steps(dC)  # (b, g, n, L)
    if like[3][1] == 3:
        dB = dB.squeeze(1)
    if like[4][1] == 3:
        dC = dC.squeeze(1)
    ddelta_bias = ddelta.sum((0, 2)) if like[7] is not None else None

    def cast(grad, i):
        return None if grad is None or like[i] is None else grad.to(like[i][0])

    return (cast(du, 0), cast(ddelta, 1), cast(dA, 2), cast(dB, 3), cast(dC, 4), cast(dD, 5), cast(dz, 6),
            cast(ddelta_bias, 7), None, None)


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
