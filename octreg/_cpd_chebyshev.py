"""The E-step sums of nonrigid CPD by Chebyshev interpolation of the kernel, in the place of the
fast Gauss transform that Myronenko & Song 2010 use for them: for the wide kernels of the first
iterations, where no centroid is far enough from any target point to be truncated and the exact
sums cost one exp per centroid-target pair.

The kernel k(x, t) = exp(-|x - t|^2 / (2 sigma^2)) = prod_d g(x_d - t_d) is separable, so
interpolating it in x on a tensor grid of q_x x q_y x q_z Chebyshev nodes xi over a block of
target points gives k(x, t) ~= sum_ijk Sx_i(x_x) Sy_j(x_y) Sz_k(x_z) gx_i(t) gy_j(t) gz_k(t),
S the 1-D Lagrange weights, g_d = g(xi_d - t_d): the sums over a block meet the M centroids
only through the node kernels, (q_x + q_y + q_z) M exps instead of n M, and the rest is
matrix products over the grid. The blocks are runs of consecutive tiles of ``_cpd_estep``
(subtrees of its k-d tree), stacked so that every product runs over all of them at once.

Error: interpolating a 1-D Gaussian of width sigma on q Chebyshev nodes over an interval of
half-width h errs by at most max|g^(q)| h^q / (2^(q-1) q!) <= 2.18 (h / (2 sigma))^q / sqrt(q!)
for every shift t (Cramer's bound on Hermite functions, |H_q(y)| e^(-y^2/2) <= 1.0865
sqrt(2^q q!)); the tensor product of three interpolants of factors <= 1 errs by about the sum
of the three, so each q_d is the least with 2.18 (h_d / (2 sigma))^q / sqrt(q!) <=
_ENTRY_ERROR / 3. The node kernels are float32 exps, as the direct tiles' kernel: ~1e-7
relative on each entry besides. A block whose row sums could lose more than _ROW_ERROR of
themselves to the interpolation (target points far from every centroid) makes the caller keep
the direct tiles.

Hand-written: numpy, scipy and open3d have no Gauss transform, and FGT libraries (figtree)
are not dependencies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_ENTRY_ERROR = 1e-8        # bound on |interpolated - exact| of one kernel entry (entries <= 1)
_ROW_ERROR = 1e-5          # largest share of a row sum the interpolation may get wrong
MAX_NODES = 32             # nodes per axis at most (beyond: the direct tiles are cheaper)
LEVELS = (4, 16, 64)       # tiles per block tried (runs of consecutive k-d tree leaves)
_CHUNKS = 2                # blocks split into this many tasks (fixed: the same sums always)
# costs in units of one direct kernel entry (an exp and three passes), x86-64 AVX2
_MAC_COST = 0.03           # a multiply-add in a matrix product
_PASS_COST = 0.2           # one elementwise operation on a small array
_EXP_COST = 1.5            # one node kernel (float32 exp and the casts)
# a direct entry in the compiled kernel (``_cpd_estep.native``): fitted to seed 000's size
# (bench/bench_cpd.py), where its direct tiles beat the interpolation at sigma 3.2-1.0 mm
NATIVE_ENTRY_COST = 0.2


@dataclass(frozen=True)
class Blocks:
    """The tiles' points in B blocks of consecutive tiles, each in its own principal frame
    (the kernel is rotation invariant; on a retina a block's third axis is the normal, across
    which it is thin): local (B, n, 3) [m] coordinates along the columns of R (B, 3, 3) about
    the block's mean point origin (B, 3); offset (B, n, 3) [m] = x - origin in the clouds'
    frame; weights (B, n) 1 for a point, 0 for padding; half (3,) [m] the largest half-extent
    of any block along each local axis."""

    local: np.ndarray
    origin: np.ndarray
    R: np.ndarray
    offset: np.ndarray
    weights: np.ndarray
    half: np.ndarray


def make_blocks(points: np.ndarray, weights: np.ndarray, per_block: int) -> Blocks:
    """Blocks of ``per_block`` consecutive tiles of the tiles' points (T, n, 3) [m] with
    weights (T, n); a short last block is padded with its first tile's rows at weight 0."""
    P, W = _stacked(points, per_block), _stacked(weights, per_block).copy()
    if len(points) % per_block:
        W[-1, (len(points) % per_block) * points.shape[1]:] = 0.0
    # batched matrix products rather than reductions over the middle axis (numpy's slow case)
    origin = (W[:, None, :] @ P)[:, 0] / W.sum(axis=1)[:, None]
    offset = P - origin[:, None]
    scatter = (offset * W[..., None]).transpose(0, 2, 1) @ offset
    R = np.ascontiguousarray(np.linalg.eigh(scatter)[1][:, :, ::-1])   # widest axis first
    local = offset @ R
    across = np.ascontiguousarray(local.transpose(0, 2, 1))             # (B, 3, n)
    half = (across.max(axis=2) - across.min(axis=2)).max(axis=0) / 2
    return Blocks(local, origin, R, offset, W, half)


def _stacked(values: np.ndarray, per_block: int) -> np.ndarray:
    """(T, n, ...) per-tile rows as (ceil(T / per_block), per_block n, ...) blocks of
    consecutive tiles, a short last block padded with repeats of its first tile."""
    pad = -len(values) % per_block
    if pad:
        first = (len(values) // per_block) * per_block
        values = np.concatenate([values, np.repeat(values[first:first + 1], pad, axis=0)])
    return values.reshape(-1, per_block * values.shape[1], *values.shape[2:])


def nodes_needed(half_width: float, sigma: float) -> int:
    """Least q <= MAX_NODES with 2.18 (h / (2 sigma))^q / sqrt(q!) <= _ENTRY_ERROR / 3 for an
    interval of half-width h = ``half_width`` [m] (module docstring); MAX_NODES + 1 when none
    is enough."""
    log_r = math.log(max(half_width / (2.0 * sigma), 1e-300))
    for q in range(1, MAX_NODES + 1):
        if math.log(2.18) + q * log_r - 0.5 * math.lgamma(q + 1) <= math.log(_ENTRY_ERROR / 3):
            return q
    return MAX_NODES + 1


def plan(levels, M: int, sigma: float, direct_pairs, entry_cost: float = 1.0,
         most_pairs: int | None = None):
    """The cheapest (Blocks, grid shape) of ``levels`` to interpolate against M centroids at
    kernel width sigma [m], or None when the direct tiles cost less: ``direct_pairs()`` the
    kernel entries they would evaluate, each at ``entry_cost`` (1 for numpy's passes,
    NATIVE_ENTRY_COST for the compiled kernel); ``most_pairs``, a bound of them (every tile
    against every centroid), spares the call when even that many would cost less."""
    best = None
    for blocks in levels:
        shape = tuple(nodes_needed(h, sigma) for h in blocks.half)
        if max(shape) <= MAX_NODES:
            cost = _cost(*blocks.weights.shape, M, shape)
            if best is None or cost < best[0]:
                best = (cost, blocks, shape)
    if best is None or (most_pairs is not None and best[0] >= entry_cost * most_pairs) \
            or best[0] >= entry_cost * direct_pairs():
        return None
    return best[1], best[2]


def _cost(B: int, n: int, M: int, shape) -> float:
    """Cost of ``block_sums`` over B blocks of n points (module constants)."""
    qx, qy, qz = shape
    mac = qx * qy * qz * 6 * (M + n)
    passes = qy * qz * (M + 2 * n) + 5 * qx * (M + n) + 8 * n * (qx + qy + qz)
    return B * (mac * _MAC_COST + passes * _PASS_COST + (qx + qy + qz) * M * _EXP_COST)


def sums(T: np.ndarray, sigma2: float, c: float, chosen, pool=None) -> np.ndarray | None:
    """(5, M) E-step sums of the centroids T (M, 3) [m] over ``chosen`` = (Blocks, grid
    shape) (``plan``), in _CHUNKS tasks on ``pool`` when given, added in order (the same
    result with or without it); None as ``block_sums``."""
    blocks, shape = chosen
    parts = np.array_split(np.arange(len(blocks.local)), min(_CHUNKS, len(blocks.local)))
    out = list((pool.map if pool is not None else map)(
        lambda which: block_sums(blocks, which, T, sigma2, c, shape), parts))
    return None if any(o is None for o in out) else sum(out[1:], out[0])


def block_sums(blocks: Blocks, which: np.ndarray, T: np.ndarray, sigma2: float, c: float,
               shape: tuple[int, int, int]) -> np.ndarray | None:
    """(5, M) sums sum_n P_mn [1, x_n, |x_n|^2] over the blocks ``which`` (indices) against
    the centroids T (M, 3) [m], P as in ``_cpd_estep`` (outlier term c), each block's kernel
    interpolated on a grid of ``shape`` nodes over its box in its frame; None when a row sum
    could be off by more than _ROW_ERROR."""
    offset, weights, origin = blocks.offset[which], blocks.weights[which], blocks.origin[which]
    local = blocks.local[which]
    t = (T[None] - origin[:, None]) @ blocks.R[which]                 # (B, M, 3) local frames
    (Sx, gx), (Sy, gy), (Sz, gz) = (_axis(local[..., d], t[..., d], q, sigma2)
                                    for d, q in enumerate(shape))
    B, M = len(local), len(T)
    qx, qy, qz = shape
    H = (gy[:, :, None, :] * gz[:, None, :, :]).reshape(B, qy * qz, M)   # gy_j gz_k
    k_nodes = gx @ H.transpose(0, 2, 1)              # (B, qx, qy qz): sum_m of the kernel
    yz = _outer(Sy, Sz)                              # (B, qy qz, n) float32
    A = k_nodes.transpose(0, 2, 1).astype(np.float32) @ Sx
    den = np.einsum("bkn,bkn->bn", A, yz, dtype=np.float64)      # interpolated row sums
    if den.min() < M * _ENTRY_ERROR / _ROW_ERROR:
        return None
    q = weights / (den + c)
    # the weighted points on the grid, W[b, (i, a), (j, k)] = sum_n Sx_i basis_a Sy_j Sz_k,
    # basis = q [1, x - o, |x - o|^2] about each block's mean (float32 keeps ~1e-7 of it)
    basis = np.concatenate([q[:, None], q[:, None] * offset.transpose(0, 2, 1),
                            (q * np.sum(offset ** 2, axis=2))[:, None]], axis=1)
    W = _outer(Sx, basis.astype(np.float32)) @ yz.transpose(0, 2, 1)
    Y = (W.astype(np.float64) @ H).reshape(B, qx, 5, M)    # contract y and z, then x
    return _from_local(np.einsum("biam,bim->bam", Y, gx), origin)


def _from_local(S: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(5, M) sums of [1, x, |x|^2] from the blocks' (B, 5, M) sums of [1, x - o, |x - o|^2]
    about their origins o (B, 3)."""
    p, s, r = S[:, 0], S[:, 1:4], S[:, 4]
    px = s + origin[:, :, None] * p[:, None, :]
    x2 = r + 2 * np.einsum("bd,bdm->bm", origin, s) + np.sum(origin ** 2, axis=1)[:, None] * p
    return np.concatenate([p.sum(axis=0)[None], px.sum(axis=0), x2.sum(axis=0)[None]])


def _axis(x: np.ndarray, t: np.ndarray, q: int, sigma2: float):
    """(B, q, n) float32 Lagrange weights of the blocks' coordinates x (B, n) on q Chebyshev
    nodes of each block's interval, and the (B, q, M) 1-D kernels g(xi - t) to the
    centroids' coordinates t (B, M) in the same frames (float32 exps)."""
    lo, hi = x.min(axis=1, keepdims=True), x.max(axis=1, keepdims=True)
    hi = np.maximum(hi, lo + 1e-12)                 # a flat block: distinct nodes all the same
    k = np.arange(q)
    xi = (lo + hi) / 2 + (hi - lo) / 2 * np.cos((2 * k + 1) * np.pi / (2 * q))   # (B, q)
    e = (-(xi[:, :, None] - t[:, None, :]) ** 2 / (2 * sigma2)).astype(np.float32)
    return _lagrange(x, xi).astype(np.float32), np.exp(e, out=e).astype(np.float64)


def _lagrange(x: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """(B, q, n) Lagrange basis of the Chebyshev nodes xi (B, q) at x (B, n), by the
    barycentric formula with the first-kind weights (-1)^k sin((2k + 1) pi / (2q)); exact at
    a node (a point on a node gets weight 1 there). The points run along the last axis, so
    that numpy's loops over them are long."""
    q = xi.shape[1]
    k = np.arange(q)
    w = ((-1.0) ** k * np.sin((2 * k + 1) * np.pi / (2 * q)))[None, :, None]
    d = x[:, None, :] - xi[:, :, None]
    hit = d == 0
    r = w / np.where(hit, 1.0, d)
    S = r / r.sum(axis=1, keepdims=True)
    if hit.any():
        cols = hit.any(axis=1)                       # (B, n)
        S.transpose(0, 2, 1)[cols] = hit.transpose(0, 2, 1)[cols]
    return S


def _outer(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(Bt, a b, n) outer products over the middle axes of (Bt, a, n) A and (Bt, b, n) B."""
    return (A[:, :, None, :] * B[:, None, :, :]).reshape(len(A), -1, A.shape[2])
