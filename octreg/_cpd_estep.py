"""The E-step of nonrigid CPD (Myronenko & Song 2010, Fig. 4) for large target clouds.

For GMM centroids t_m (M, 3) and data x_n (N, 3) it returns, per centroid, the sums
p1 = sum_n P_mn, s1 = sum_n P_mn (x_n - t_m), s2 = sum_n P_mn |x_n - t_m|^2 with
P_mn = K_mn / (sum_m K_mn + c), K_mn = exp(-|x_n - t_m|^2 / (2 sigma^2)) and pycpd's outlier
term c = (2 pi sigma^2)^(3/2) w / (1 - w) M / N, without the M x N matrix. While the kernel
is wide beside the blocks of tiles (the first iterations, when no centroid can be truncated)
the sums come from the kernel interpolated on Chebyshev grids (``_cpd_chebyshev``) wherever
that costs less and holds its error bound; otherwise, from the direct tiles:

- the target is split once into tiles of <= _TILE_POINTS points; a tile meets only the
  centroids that can hold more than _TRUNCATION of the largest responsibility of one of its
  points (a bound from ball distances): all of them while sigma is large, a few dozen later;
- K of a tile is exp of a float32 product of [1, u, |u|^2] (u = (x - o) / rho about the
  tile's centre o, radius rho) with per-centroid coefficients, so float32 keeps ~1e-7 relative
  accuracy on the kernel; tile sums go back to the origin and are accumulated in float64;
- a batch's tiles go through the compiled kernel (``octreg/_cpd_native.c``, built by setup.py
  where a C compiler is found; ``native``), which fuses the product, exp and the sums in one
  pass over the kernel: 2-3 times numpy's speed per pair (docs/notes.md#cpd-speed). Without
  it, numpy's passes: ``np.exp``, not ``np.exp2`` (numpy has SIMD float32 exp loops for
  x86-64-v3 (AVX2) and v4, exp2 only for v4 (AVX-512), so without AVX-512 exp2 is scalar
  libm), over groups of tiles as stacked matrix products of about _BLOCK_ENTRIES entries
  (cache sized) with OpenBLAS held to one thread, whose thread pool only slows these small
  products down (``_cpd_blas.single_threaded_blas``);
- batches of _TILE_BATCH tiles are independent tasks, run on a pool of threads when given
  (``_cpd_blas.worker_pool``); their partial sums are added in batch order, so the result is
  the same bit for bit with any number of threads;
- kernel rows whose float32 sum underflows (a target point >~ 9 sigma from every centroid)
  are recomputed in float64 relative to their largest entry, so every target point keeps its
  full weight, as in exact arithmetic.
"""

from __future__ import annotations

import contextvars
import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import _cpd_chebyshev as chebyshev

try:                       # the optional compiled kernel (setup.py); numpy's passes without it
    from ._cpd_native import batch_sums as _native_batch_sums
except ImportError:
    _native_batch_sums = None

_TRUNCATION = 1e-5         # responsibilities below this share of a row's largest are dropped
_TILE_POINTS = 256         # target points per tile (split at the median: 129-256)
_TILE_BATCH = 32           # tiles whose candidates are found together (a thread's task)
_BLOCK_ENTRIES = 1 << 18   # float32 kernel entries per stacked product (fits a 2 MB cache)
_EXPONENT_FLOOR = -69.31471805599453   # ln 2^-100: kernel floor, keeps float32 normal
_TINY_SUM = 1e-18          # float32 kernel row sums below this are recomputed in float64
_EXACT_ENTRIES = 1 << 20   # pairs per chunk of the float64 fallback (``exact_expectation``)


@dataclass(frozen=True)
class Moments:
    """E-step sums per centroid m about its position t_m: p1 (M,), s1 (M, 3) [m], s2 (M,) [m^2]
    as in the module docstring; pairs: centroid-target pairs evaluated one by one (none when
    the kernel was interpolated)."""

    p1: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    pairs: int


@dataclass(frozen=True)
class Tiles:
    """The target split into T tiles of at most n points: centres (T, 3) o and radii (T,) rho
    [m] of balls holding them; basis (T, n, 5) float32 rows b = [1, u, |u|^2],
    u = (x - o) / rho (zero rows pad short tiles), and its (T, 5, n) transpose basis_t;
    shift (T, 5, 5) A with [1, x, |x|^2] = A b; blocks: the runs of tiles the interpolated
    E-step may take (``_cpd_chebyshev.Blocks``)."""

    centres: np.ndarray
    radii: np.ndarray
    basis: np.ndarray
    basis_t: np.ndarray
    shift: np.ndarray
    blocks: tuple


def make_tiles(X: np.ndarray) -> Tiles:
    """Split (N, 3) X [m] into the leaves of a balanced k-d tree (median splits of the widest
    axis) of <= _TILE_POINTS points, in depth-first order (neighbouring tiles adjacent)."""
    tree = cKDTree(X, leafsize=_TILE_POINTS, balanced_tree=True, compact_nodes=True)
    parts, stack = [], [tree.tree]
    while stack:
        node = stack.pop()
        if node.split_dim == -1:
            parts.append(tree.indices[node.start_idx:node.end_idx])
        else:
            stack += [node.greater, node.lesser]
    sizes = np.array([len(p) for p in parts])
    tile, starts = np.repeat(np.arange(len(parts)), sizes), np.cumsum(sizes) - sizes
    P = X[np.concatenate(parts)]
    o = (np.minimum.reduceat(P, starts) + np.maximum.reduceat(P, starts)) / 2
    rho = np.sqrt(np.maximum.reduceat(np.sum((P - o[tile]) ** 2, axis=1), starts))
    r = np.maximum(rho, np.finfo(float).tiny)
    u = (P - o[tile]) / r[tile, None]                # O(1) entries: no float32 subnormals
    basis = np.zeros((len(parts), sizes.max(), 5), np.float32)
    basis[tile, np.arange(len(P)) - starts[tile]] = np.column_stack(
        [np.ones(len(u)), u, np.sum(u * u, axis=1)])
    shift = np.zeros((len(o), 5, 5))
    shift[:, 0, 0], shift[:, 1:4, 0], shift[:, 4, 0] = 1.0, o, np.sum(o * o, axis=1)
    shift[:, [1, 2, 3], [1, 2, 3]] = r[:, None]
    shift[:, 4, 1:4], shift[:, 4, 4] = 2 * r[:, None] * o, r * r
    return Tiles(o, rho, basis, np.ascontiguousarray(basis.transpose(0, 2, 1)), shift,
                 _blocks(P, o, tile, np.arange(len(P)) - starts[tile], len(parts)))


def _blocks(P: np.ndarray, o: np.ndarray, tile: np.ndarray, row: np.ndarray, T: int) -> tuple:
    """The interpolated E-step's blocks (``_cpd_chebyshev.make_blocks``) of the T tiles: the
    sorted points P (N, 3) [m] at (tile, row), short tiles padded at their centres o (T, 3)
    with weight 0."""
    points = np.repeat(o[:, None, :], row.max() + 1, axis=1)
    weights = np.zeros(points.shape[:2])
    points[tile, row], weights[tile, row] = P, 1.0
    return tuple(chebyshev.make_blocks(points, weights, k) for k in chebyshev.LEVELS if k < T)


def expectation(T: np.ndarray, tiles: Tiles, sigma2: float, w: float, n_target: int,
                pool=None) -> Moments:
    """E-step sums for (M, 3) centroids T [m] over the tiled target (module docstring); the
    batches of tiles run on ``pool`` (a concurrent.futures executor) when given, their
    partial sums added in batch order: the same result, bit for bit, with or without it."""
    M = len(T)
    c = (2 * np.pi * sigma2) ** 1.5 * w / (1 - w) * M / n_target
    f = -1.0 / (2 * sigma2)                          # exp(-d^2 / (2 sigma^2)) = exp(f d^2)
    g = np.zeros((5, M + 1))                         # exponent f |x - t|^2 = g_t . [1, x, |x|^2]
    g[:, :M] = np.vstack([f * np.sum(T * T, axis=1), -2 * f * T.T, np.full(M, f)])
    g[0, M] = _EXPONENT_FLOOR                        # column M: padding, 2^-100 per entry
    Tq = np.vstack([-2 * T.T, np.sum(T * T, axis=1)])     # [o, 1] . Tq = |t - o|^2 - |o|^2
    smooth = _interpolated(T, tiles, Tq, sigma2, c, pool)
    acc, pairs = np.zeros((5, M + 1)), 0             # sum_n P_mn [1, x_n, |x_n|^2]
    if smooth is not None:
        acc[:, :M] = smooth
    else:
        pairs = _direct(acc, T, tiles, g, Tq, sigma2, c, pool)
    p1, px = acc[0, :M], acc[1:4, :M].T
    s2 = acc[4, :M] - 2 * np.sum(T * px, axis=1) + p1 * np.sum(T * T, axis=1)
    return Moments(p1, px - p1[:, None] * T, s2, pairs)


def _interpolated(T, tiles: Tiles, Tq, sigma2: float, c: float, pool):
    """(5, M) sums by the interpolated kernel (``_cpd_chebyshev``) where that costs less than
    the direct tiles and holds its error bound, else None."""
    def direct_pairs():
        return int(_candidates(Tq, tiles, slice(0, len(tiles.radii)), sigma2)[1].sum()) \
            * tiles.basis.shape[1]
    cost = chebyshev.NATIVE_ENTRY_COST if native() else 1.0
    most = tiles.basis.shape[0] * tiles.basis.shape[1] * len(T)
    chosen = chebyshev.plan(tiles.blocks, len(T), float(np.sqrt(sigma2)), direct_pairs, cost,
                            most)
    return None if chosen is None else chebyshev.sums(T, sigma2, c, chosen, pool)


def _direct(acc, T, tiles: Tiles, g, Tq, sigma2: float, c: float, pool) -> int:
    """Add the direct tiles' sums to acc (5, M + 1) (module docstring); the pairs evaluated."""
    batches = [slice(first, first + _TILE_BATCH)
               for first in range(0, len(tiles.radii), _TILE_BATCH)]
    # each task runs in a copy of the caller's context: numpy's errstate is a context variable
    contexts = [contextvars.copy_context() for _ in batches]
    parts = (pool.map if pool is not None else map)(
        lambda b, ctx: ctx.run(_batch_sums, b, T, tiles, g, Tq, sigma2, c), batches, contexts)
    pairs = 0
    for part, count in parts:
        acc += part
        pairs += count
    return pairs


def _batch_sums(batch: slice, T, tiles: Tiles, g, Tq, sigma2: float, c: float):
    """(5, M + 1) sums sum_n P_mn [1, x_n, |x_n|^2] over the target points of one batch of
    tiles, and the centroid-target pairs evaluated (``expectation``): by the compiled kernel
    when it is built (``native``), its tiles with underflowing rows and every tile without
    it by numpy's passes."""
    M, n = len(T), tiles.basis.shape[1]
    found = _candidates(Tq, tiles, batch, sigma2)
    idx, width, far = found
    acc = np.zeros((5, M + 1))
    if not native():
        _numpy_sums(acc, batch, found, T, tiles, g, sigma2, c)
        return acc, int(width.sum()) * n
    for j in _native_sums(acc, batch, found, g, tiles, c):
        t = slice(batch.start + j, batch.start + j + 1)
        _numpy_sums(acc, t, (idx[j:j + 1], width[j:j + 1], far[j:j + 1]), T, tiles, g,
                    sigma2, c)
    return acc, int(width.sum()) * n


def native() -> bool:
    """True when the E-step's direct tiles run in the compiled kernel (``octreg/_cpd_native.c``,
    built by setup.py where a C compiler is found); the environment variable
    EYESIM_CPD_NATIVE=0 turns it off (numpy's passes, for comparison)."""
    return _native_batch_sums is not None and os.environ.get("EYESIM_CPD_NATIVE", "1") != "0"


def _native_sums(acc, batch: slice, found, g, tiles: Tiles, c: float) -> np.ndarray:
    """Add the batch's sums to acc (5, M + 1) by the compiled kernel; the indices (within the
    batch) of the tiles it left out because a row's float32 sum underflowed."""
    idx, width, _ = found
    M1 = acc.shape[1]
    cols = None if width.min() == M1 - 1 else np.ascontiguousarray(idx, np.intp)
    basis, shift = tiles.basis[batch], tiles.shift[batch]
    bad = np.zeros(len(width), np.uint8)
    _native_batch_sums(basis, shift, g, cols, np.ascontiguousarray(width, np.intp), c,
                       _TINY_SUM, acc, bad, len(width), basis.shape[1], M1,
                       M1 - 1 if cols is None else cols.shape[1])
    return np.flatnonzero(bad)


def _numpy_sums(acc, tiles_slice: slice, found, T, tiles: Tiles, g, sigma2: float,
                c: float) -> None:
    """Add the sums of the tiles ``tiles_slice`` with their candidates ``found`` to acc
    (5, M + 1) by numpy's passes, in groups of about _BLOCK_ENTRIES kernel entries."""
    M, n, f = len(T), tiles.basis.shape[1], g[4, 0]     # f = -1 / (2 sigma^2)
    idx, width, far = found
    floor = (f * (far + tiles.radii[tiles_slice]) ** 2 < _EXPONENT_FLOOR).tolist()
    for k, m, full in _groups(width.tolist(), n, M):
        t = slice(tiles_slice.start + k.start, tiles_slice.start + k.stop)
        cols = None if full else idx[k, :m]
        exact = (T, idx[k, :m], tiles.centres[t], tiles.radii[t], sigma2, c)
        S = _tile_sums(_coefficients(g, tiles.shift[t], cols), tiles.basis[t],
                       tiles.basis_t[t], any(floor[k]), exact)
        # the shift to the origin is float64; cast first (numpy's mixed-type matmul is slow)
        _accumulate(acc, tiles.shift[t], S.astype(np.float64), cols)


def exact_expectation(T: np.ndarray, X: np.ndarray, sigma2: float, w: float) -> Moments:
    """The same sums in float64 over every pair, each target row scaled by its largest kernel
    entry (O(M N) work, chunked to <= _EXACT_ENTRIES entries): the fallback where the float32
    tiles lose the exponent (sigma tiny beside a tile's radius: exp overflows)."""
    M, N = len(T), len(X)
    c = (2 * np.pi * sigma2) ** 1.5 * w / (1 - w) * M / N
    p1, px, s2 = np.zeros(M), np.zeros((M, 3)), np.zeros(M)
    step = max(1, _EXACT_ENTRIES // max(M, 1))
    for start in range(0, N, step):
        x = X[start:start + step]
        D = np.sum((x[:, None, :] - T[None]) ** 2, axis=2)          # (n, M)
        e = -D / (2 * sigma2)
        top = e.max(axis=1, keepdims=True)
        K = np.exp(e - top)
        with np.errstate(over="ignore"):
            outlier = c * np.exp(-top) if c > 0 else 0.0
        P = K / (K.sum(axis=1, keepdims=True) + outlier)
        p1 += P.sum(axis=0)
        px += P.T @ x
        s2 += np.sum(P * D, axis=0)
    return Moments(p1, px - p1[:, None] * T, s2, M * N)


def _coefficients(g: np.ndarray, shift: np.ndarray, cols) -> np.ndarray:
    """(B, 5, m) float32 exponent coefficients on each tile's basis b (A^T g_t, A = shift) of
    the centroids ``cols`` (B, m) of B tiles, or of all M when cols is None."""
    G = g[:, :-1] if cols is None else np.take(g, cols, axis=1).transpose(1, 0, 2)
    return (shift.transpose(0, 2, 1) @ G).astype(np.float32)


def _accumulate(acc: np.ndarray, shift: np.ndarray, S: np.ndarray, cols) -> None:
    """Add the (B, 5, m) tile sums S (tile bases) of the centroids ``cols`` (B, m; None: all M)
    to the (5, M + 1) sums about the origin ``acc`` (column M collects the padding)."""
    M = acc.shape[1] - 1
    if cols is None:                                 # one product: sum_t A_t S_t
        acc[:, :M] += shift.transpose(1, 0, 2).reshape(5, -1) @ S.reshape(-1, M)
    else:
        bins = cols[:, None, :] + (M + 1) * np.arange(5)[:, None]
        acc += np.bincount(bins.ravel(), (shift @ S).ravel(),
                           minlength=5 * (M + 1)).reshape(5, M + 1)


def _candidates(Tq: np.ndarray, tiles: Tiles, batch: slice, sigma2: float):
    """Centroids that can matter to each tile of the batch, from Tq = [-2 T^T; |t|^2] (4, M):
    (B, W) indices padded with M, their (B,) counts and a bound of their distance to the
    tile's centre o [m]. Each t with |x - t|^2 <= d_0(x)^2 + 2 sigma^2 ln(1/_TRUNCATION) for a
    point x of the ball (o, rho), d_0 its nearest centroid, lies within
    reach = rho + sqrt((min_m |t_m - o| + rho)^2 + 2 sigma^2 ln(1/_TRUNCATION)) of o."""
    o, rho = tiles.centres[batch], tiles.radii[batch]
    M, oo = Tq.shape[1], np.sum(o * o, axis=1)
    e = np.column_stack([o, np.ones(len(o))]) @ Tq                 # e = |t - o|^2 - |o|^2
    near = np.sqrt(np.maximum(e.min(axis=1) + oo, 0.0))
    reach = rho + np.sqrt((near + rho) ** 2 + 2 * sigma2 * np.log(1 / _TRUNCATION))
    keep = e <= (reach ** 2 - oo)[:, None]
    counts = np.count_nonzero(keep, axis=1)
    far = np.minimum(reach, np.sqrt(np.maximum(e.max(axis=1) + oo, 0.0)))
    every = np.broadcast_to(np.arange(M), keep.shape)
    if counts.min() == M:
        return every, counts, far
    idx = np.full((len(o), counts.max()), M)
    idx[np.arange(counts.max()) < counts[:, None]] = every[keep]   # both in row-major order
    return idx, counts, far


def _groups(width: list, n: int, M: int):
    """(slice, widest, full) for runs of consecutive tiles whose (n x widest) kernel blocks
    together hold about _BLOCK_ENTRIES entries; full: every tile of the run meets all M."""
    start, widest, full = 0, 0, True
    for j, w in enumerate(width):
        if j > start and (j - start + 1) * n * max(widest, w) > _BLOCK_ENTRIES:
            yield slice(start, j), widest, full
            start, widest, full = j, 0, True
        widest, full = max(widest, w), full and w == M
    yield slice(start, len(width)), widest, full


def _tile_sums(coef, basis, basis_t, floor: bool, exact) -> np.ndarray:
    """(B, 5, m) float32 sum_n P_nm b_n over B tiles, K = exp(basis @ coef) (B, n, m);
    floor: clamp exponents that would give (very slow) float32 subnormals;
    exact = (T, idx, o, rho, sigma2, c) to recompute underflowing rows."""
    K = basis @ coef
    if floor:
        np.maximum(K, _EXPONENT_FLOOR, out=K)
    np.exp(K, out=K)
    den = K @ np.ones(K.shape[2], np.float32)
    q = 1 / (den + np.float32(exact[5]))
    if den.min() < _TINY_SUM:
        T, idx, o, rho, sigma2, c = exact
        for j, i in zip(*np.nonzero(den < _TINY_SUM)):
            x = o[j] + basis[j, i, 1:4].astype(np.float64) * rho[j]
            K[j, i], q[j, i] = _stable_row(T, idx[j], x, sigma2, c)
    return (basis_t * q[:, None, :]) @ K


def _stable_row(T: np.ndarray, src: np.ndarray, x: np.ndarray, sigma2: float, c: float):
    """Kernel row of a target point x to the centroids T[src] (index len(T): padding, kernel 0)
    in float64, scaled by its largest entry, and 1 / (sum + c) in that scale."""
    real = src < len(T)
    e = np.full(len(src), -np.inf)
    e[real] = -np.sum((T[src[real]] - x) ** 2, axis=1) / (2 * sigma2)
    K = np.exp(e - e.max())
    with np.errstate(over="ignore"):
        outlier = c * np.exp(-e.max()) if c > 0 else 0.0     # c = 0: no outlier term (not 0 inf)
    q = 1.0 / (K.sum() + outlier)
    return K.astype(np.float32), np.float32(q)
