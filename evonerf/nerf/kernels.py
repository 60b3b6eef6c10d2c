"""Numba CPU kernels of the hash encoding and of a fused Adam step.

Forward runs in parallel over points; the table gradient runs in parallel over levels, so no two
threads ever write the same table entry (no atomics); everything is float32 and writes into
buffers the caller owns. The grid rules match `encoding.reference_encode` exactly.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "encode_forward",
    "encode_backward_table",
    "encode_backward_input",
    "adam_step",
    "march_count",
    "march_fill",
    "PRIME_Y",
    "PRIME_Z",
]

PRIME_Y = 2654435761
"""Instant-NGP's spatial-hash prime of the y coordinate (x's is 1)."""
PRIME_Z = 805459861
"""Instant-NGP's spatial-hash prime of the z coordinate."""

_BLOCK = 16384
"""Points per block of the level-parallel backward: a block's gradients stay in cache for all levels."""
_FWD_BLOCK = 1024
"""Points per block of the point-parallel forward, which walks a block level by level."""


@njit(inline="always")
def _cell(x0, x1, x2, s, r, d, mask):
    """Base offsets of a point's cell along each axis and its interpolation fractions at one level.

    Dense levels index ix + iy·r + iz·r², hashed ones ix ⊕ iy·P_y ⊕ iz·P_z; both are split per axis so
    corner c's index is (a0[c&1] op a1[c>>1&1] op a2[c>>2&1]) with op = + or ⊕.
    """
    half = np.float32(0.5)
    p0 = x0 * s + half
    p1 = x1 * s + half
    p2 = x2 * s + half
    f0, f1, f2 = np.floor(p0), np.floor(p1), np.floor(p2)
    i0, i1, i2 = np.int64(f0), np.int64(f1), np.int64(f2)
    if d:
        a0, b0 = i0, i0 + 1
        a1, b1 = i1 * r, (i1 + 1) * r
        a2, b2 = i2 * r * r, (i2 + 1) * r * r
    else:
        a0, b0 = i0, i0 + 1
        a1, b1 = i1 * PRIME_Y, (i1 + 1) * PRIME_Y
        a2, b2 = i2 * PRIME_Z, (i2 + 1) * PRIME_Z
    return a0, b0, a1, b1, a2, b2, p0 - f0, p1 - f1, p2 - f2


@njit(inline="always")
def _corner(c, a0, b0, a1, b1, a2, b2, d, mask):
    o0 = b0 if c & 1 else a0
    o1 = b1 if c & 2 else a1
    o2 = b2 if c & 4 else a2
    if d:
        return o0 + o1 + o2
    return (o0 ^ o1 ^ o2) & mask


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def encode_forward(x, table, scales, res, dense, out):
    """Interpolated features of every point at every level.

    Args:
        x: (N, 3) float32 in [0, 1]. table: (L, T, F) float32. scales, res, dense: (L,) per-level grid scale,
        resolution and whether the level is indexed densely. out: (N, L*F) float32, written.
    """
    n = x.shape[0]
    n_levels, size, n_feat = table.shape
    mask = size - 1
    one = np.float32(1.0)
    n_blocks = (n + _FWD_BLOCK - 1) // _FWD_BLOCK
    for blk in prange(n_blocks):
        start = blk * _FWD_BLOCK
        stop = min(start + _FWD_BLOCK, n)
        # Level-major inside a block: one level's table stays in cache while the block's points read it.
        for lev in range(n_levels):
            tab = table[lev]
            d = dense[lev]
            s = scales[lev]
            r = res[lev]
            for i in range(start, stop):
                a0, b0, a1, b1, a2, b2, w0, w1, w2 = _cell(x[i, 0], x[i, 1], x[i, 2], s, r, d, mask)
                if n_feat == 2:
                    acc0 = np.float32(0.0)
                    acc1 = np.float32(0.0)
                    for c in range(8):
                        w = (w0 if c & 1 else one - w0) * (w1 if c & 2 else one - w1) * (w2 if c & 4 else one - w2)
                        idx = _corner(c, a0, b0, a1, b1, a2, b2, d, mask)
                        acc0 += w * tab[idx, 0]
                        acc1 += w * tab[idx, 1]
                    out[i, 2 * lev] = acc0
                    out[i, 2 * lev + 1] = acc1
                else:
                    for f in range(n_feat):
                        out[i, lev * n_feat + f] = 0.0
                    for c in range(8):
                        w = (w0 if c & 1 else one - w0) * (w1 if c & 2 else one - w1) * (w2 if c & 4 else one - w2)
                        idx = _corner(c, a0, b0, a1, b1, a2, b2, d, mask)
                        for f in range(n_feat):
                            out[i, lev * n_feat + f] += w * tab[idx, f]


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def encode_backward_table(x, grad_out, scales, res, dense, grad_table, accumulate):
    """Gradient of the loss with respect to the table, parallel over levels (race-free).

    Args:
        x: (N, 3) float32. grad_out: (N, L*F) float32. grad_table: (L, T, F) float32, zeroed first unless
        `accumulate`, then incremented.
    """
    n = x.shape[0]
    n_levels, size, n_feat = grad_table.shape
    mask = size - 1
    one = np.float32(1.0)
    if not accumulate:
        for lev in prange(n_levels):
            grad_table[lev] = 0.0
    for start in range(0, n, _BLOCK):
        stop = min(start + _BLOCK, n)
        for j in prange(n_levels):
            # Interleave coarse and fine levels so the static split gives each thread a fair share.
            lev = j // 2 if j % 2 == 0 else n_levels - 1 - j // 2
            s = scales[lev]
            r = res[lev]
            d = dense[lev]
            gt = grad_table[lev]
            for i in range(start, stop):
                a0, b0, a1, b1, a2, b2, w0, w1, w2 = _cell(x[i, 0], x[i, 1], x[i, 2], s, r, d, mask)
                if n_feat == 2:
                    g0 = grad_out[i, 2 * lev]
                    g1 = grad_out[i, 2 * lev + 1]
                    for c in range(8):
                        w = (w0 if c & 1 else one - w0) * (w1 if c & 2 else one - w1) * (w2 if c & 4 else one - w2)
                        idx = _corner(c, a0, b0, a1, b1, a2, b2, d, mask)
                        gt[idx, 0] += w * g0
                        gt[idx, 1] += w * g1
                else:
                    for c in range(8):
                        w = (w0 if c & 1 else one - w0) * (w1 if c & 2 else one - w1) * (w2 if c & 4 else one - w2)
                        idx = _corner(c, a0, b0, a1, b1, a2, b2, d, mask)
                        for f in range(n_feat):
                            gt[idx, f] += w * grad_out[i, lev * n_feat + f]


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def encode_backward_input(x, table, grad_out, scales, res, dense, grad_x):
    """Gradient of the loss with respect to the points (for camera refinement), parallel over blocks of points.

    Level-major inside a block, as the forward: walking each point through all levels reads every level's table
    for every point, and took 19.5 against 11.1 ms on 2^15 points (best of 40; the forward takes about 6).

    Args:
        x: (N, 3) float32. table: (L, T, F). grad_out: (N, L*F). grad_x: (N, 3) float32, written.
    """
    n = x.shape[0]
    n_levels, size, n_feat = table.shape
    mask = size - 1
    one = np.float32(1.0)
    n_blocks = (n + _FWD_BLOCK - 1) // _FWD_BLOCK
    for blk in prange(n_blocks):
        start = blk * _FWD_BLOCK
        stop = min(start + _FWD_BLOCK, n)
        v = np.empty(8, np.float32)  # one corner's features · the output gradient, for each corner
        for i in range(start, stop):
            grad_x[i, 0] = 0.0
            grad_x[i, 1] = 0.0
            grad_x[i, 2] = 0.0
        for lev in range(n_levels):
            s = scales[lev]
            d = dense[lev]
            tab = table[lev]
            for i in range(start, stop):
                a0, b0, a1, b1, a2, b2, w0, w1, w2 = _cell(x[i, 0], x[i, 1], x[i, 2], s, res[lev], d, mask)
                # each axis's derivative: the bilinear blend, over the other two axes, of the differences across it
                for c in range(8):
                    idx = _corner(c, a0, b0, a1, b1, a2, b2, d, mask)
                    acc = np.float32(0.0)
                    for f in range(n_feat):
                        acc += tab[idx, f] * grad_out[i, lev * n_feat + f]
                    v[c] = acc
                u0, u1, u2 = one - w0, one - w1, one - w2
                grad_x[i, 0] += s * (
                    u2 * (u1 * (v[1] - v[0]) + w1 * (v[3] - v[2])) + w2 * (u1 * (v[5] - v[4]) + w1 * (v[7] - v[6]))
                )
                grad_x[i, 1] += s * (
                    u2 * (u0 * (v[2] - v[0]) + w0 * (v[3] - v[1])) + w2 * (u0 * (v[6] - v[4]) + w0 * (v[7] - v[5]))
                )
                grad_x[i, 2] += s * (
                    u1 * (u0 * (v[4] - v[0]) + w0 * (v[5] - v[1])) + w1 * (u0 * (v[6] - v[2]) + w0 * (v[7] - v[3]))
                )


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def adam_step(param, grad, exp_avg, exp_avg_sq, lr, beta1, beta2, eps, bias1, bias2, zero_grad):
    """One fused Adam update of flat float32 arrays, in place; optionally zeroes `grad` as it reads it.

    `bias1`, `bias2` are 1 − beta^t. Matches `torch.optim.Adam` (no weight decay, no amsgrad). The scalars are
    float32 before the loop: float64 ones would make every element a conversion and the loop unvectorised (8x).
    """
    step = np.float32(lr / bias1)
    b1, b2 = np.float32(beta1), np.float32(beta2)
    c1, c2 = np.float32(1.0 - beta1), np.float32(1.0 - beta2)
    inv_sqrt_b2 = np.float32(1.0 / np.sqrt(bias2))
    e = np.float32(eps)
    for i in prange(param.shape[0]):
        g = grad[i]
        m = b1 * exp_avg[i] + c1 * g
        v = b2 * exp_avg_sq[i] + c2 * g * g
        exp_avg[i] = m
        exp_avg_sq[i] = v
        param[i] -= step * m / (np.sqrt(v) * inv_sqrt_b2 + e)
        if zero_grad:
            grad[i] = 0.0


@njit(inline="always")
def _ray_box(o0, o1, o2, d0, d1, d2, lo0, lo1, lo2, size):
    t_near = 0.0
    t_far = 1e30
    for o, d, lo in ((o0, d0, lo0), (o1, d1, lo1), (o2, d2, lo2)):
        if abs(d) < 1e-12:
            d = 1e-12
        a = (lo - o) / d
        b = (lo + size - o) / d
        if a > b:
            a, b = b, a
        t_near = max(t_near, a)
        t_far = min(t_far, b)
    return t_near, t_far


@njit(inline="always")
def _march_one(
    i, rays_o, rays_d, occupied, lo, size, boundaries, step_lo, step_hi, t_stop, out_start, out_end, fill, base
):
    g = occupied.shape[0]
    o0, o1, o2 = rays_o[i, 0], rays_o[i, 1], rays_o[i, 2]
    d0, d1, d2 = rays_d[i, 0], rays_d[i, 1], rays_d[i, 2]
    t_near, t_far = _ray_box(o0, o1, o2, d0, d1, d2, lo[0], lo[1], lo[2], size)
    count = 0
    inv_cell = g / size
    for k in range(step_lo, step_hi):
        a = np.float32(boundaries[k])
        b = np.float32(boundaries[k + 1])
        m = np.float32(0.5) * (a + b)
        if m >= t_far or a >= t_stop[i]:
            break
        if m <= t_near:
            continue
        c0 = int(np.floor((o0 - lo[0] + d0 * m) * inv_cell))
        c1 = int(np.floor((o1 - lo[1] + d1 * m) * inv_cell))
        c2 = int(np.floor((o2 - lo[2] + d2 * m) * inv_cell))
        if c0 < 0 or c1 < 0 or c2 < 0 or c0 >= g or c1 >= g or c2 >= g:
            continue
        if occupied[c0, c1, c2]:
            if fill:
                out_start[base + count] = a
                out_end[base + count] = b
            count += 1
    return count


@njit(parallel=True, cache=True, nogil=True)
def march_count(rays_o, rays_d, occupied, lo, size, boundaries, step_lo, step_hi, t_stop, counts):
    """Samples per ray of `evonerf.nerf.render.march_rays` (same rules), written into counts (R,)."""
    dummy = np.empty(0, np.float32)
    for i in prange(rays_o.shape[0]):
        counts[i] = _march_one(
            i, rays_o, rays_d, occupied, lo, size, boundaries, step_lo, step_hi, t_stop, dummy, dummy, False, 0
        )


@njit(parallel=True, cache=True, nogil=True)
def march_fill(
    rays_o, rays_d, occupied, lo, size, boundaries, step_lo, step_hi, t_stop, offsets, t_starts, t_ends, ray_indices
):
    """Packed samples of `march_rays`: ray i's samples go to [offsets[i], offsets[i] + count_i)."""
    for i in prange(rays_o.shape[0]):
        n = _march_one(
            i,
            rays_o,
            rays_d,
            occupied,
            lo,
            size,
            boundaries,
            step_lo,
            step_hi,
            t_stop,
            t_starts,
            t_ends,
            True,
            offsets[i],
        )
        for j in range(n):
            ray_indices[offsets[i] + j] = i
