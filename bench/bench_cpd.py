"""Nonrigid CPD benchmark in seed 000's setting: the uncorrected OCT surface (apparent radius
20.6 mm, 2.8 µm axial steps, 100 µm off) at 300 µm (1 156 points over 10 x 10 mm) against
an iiOCT cloud (a 10 x 10 mm grid at 50 µm on the 9.356 mm model eye, 10 µm noise, 40 401
points). eyesim's ``cpd_nonrigid`` beside the exact dense float64 algorithm (pycpd's
equations, written out below), pycpd and probreg, each in its own process, all in one run:
wall time, peak memory, and agreement (max |difference| of the transformed points) with the
exact algorithm. Then the alpha sweep of Fig. 8 and the 4-NN transfer to the dense OCT cloud.
One row runs the lateral-penalised variant (alpha_x = alpha_y = LATERAL_RATIO alpha_z) against
the exact algorithm with the same per-axis alpha. Three diagnostic rows run eyesim with one
E-step thread, with the E-step's direct tiles through numpy's passes instead of the compiled
kernel (octreg/_cpd_native.c: the code before it, and what runs where setup.py found no C
compiler), and without the interpolated E-step of the wide kernels
(``octreg._cpd_chebyshev``). Then the scaling past the dense kernel's 4 096-node crossover:
2 025 vs 8 100 nodes, 5 iterations, a wide and a narrow kernel. The header says what the speed
depends on: CPU, AVX-512, whether the compiled E-step kernel is built, numpy's exp dispatch
(the numpy path's), the BLAS thread controls found, E-step threads, and `uptime` (the machine
is shared: the load beside every figure; the header and footer print it).

    .venv/bin/python bench/bench_cpd.py [--repeats 7] [--skip-pycpd] [--skip-probreg]
                                        [--skip-scaling] [--quick] [--json PATH]

--quick: 2 repeats, without pycpd, probreg and the scaling runs; --json PATH: the figures as
rows (bench/figures.py).

alpha (regularisation, m^-2) is pycpd's alpha with points in metres. Seed 000 gives no unit;
its largest alpha, 2, is pycpd's default (alpha = beta = 2), so its values are taken as for
coordinates in mm: alpha sigma^2 is dimensionless, so 0.0003 mm^-2 = 300 m^-2; beta = 2 mm;
tolerance 1e-9 m^2 (pycpd's 0.001 in mm^2). The scenarios read alpha per µm² instead (beta
2 µm, docs/notes.md#cpd-units), where the kernel is the identity; this benchmark keeps the mm
reading because its 2 mm kernel is the full, non-diagonal case that the E- and M-step timings
and the comparison with pycpd and probreg are about.
Anchors: target <= 0.5 s, >= 100x pycpd in the same run and <= 1 GiB here; seed 000: CPD
7.9-63.2 s (i5 laptop); issue 15: 2 000 vs 8 000 nodes took 1.9 s vs 194 s before the low-rank
kernel.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cpd_reference import (  # noqa: E402
    BETA,
    DIAGNOSTIC,
    EXACT,
    OURS,
    TOLERANCE,
    importable,
    run_isolated,
)
from figures import Figure, write_json  # noqa: E402

from octreg import cpd as octreg_cpd  # noqa: E402
from sim.eye import model_eye  # noqa: E402

R_OCT = 20.6e-3                       # apparent OCT radius before CC (seed 000)
ALPHAS_MM = (2.0, 0.0003, 0.00005)    # Fig. 8, coordinates in mm
MAIN_ALPHA_MM = 0.0003                # seed 000's choice for the model eye (Fig. 8b)
LATERAL_RATIO = 1e8                   # alpha_xy / alpha_z of the lateral-penalised row
FIGURES: list[Figure] = []            # what --json writes, collected where it is printed


def _grid(half: float, nx: int, ny: int) -> np.ndarray:
    x, y = np.linspace(-half, half, nx), np.linspace(-half, half, ny)
    return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)


def make_clouds(seed: int = 0):
    """(source (M, 3), dense OCT (K, 3), target (N, 3)) [m], eye frame; the source is the OCT
    surface on a 300 µm lateral grid (34 x 34), the dense OCT at 24.4 x 97.6 µm."""
    rng = np.random.default_rng(seed)
    eye = model_eye()
    tgt = eye.surface(_grid(5e-3, 201, 201))
    tgt += rng.normal(scale=10e-6, size=(len(tgt), 1)) * tgt / np.linalg.norm(tgt, axis=1,
                                                                              keepdims=True)
    return _oct(eye, _grid(4.95e-3, 34, 34)), _oct(eye, _grid(5e-3, 410, 103)), tgt


def _oct(eye, xy: np.ndarray) -> np.ndarray:
    """The model eye as the OCT shows it before CC: flattened to R_OCT, 2.8 µm axial steps,
    100 µm off after the initial alignment."""
    sag = R_OCT - np.sqrt(R_OCT ** 2 - np.sum(xy ** 2, axis=1))
    z = np.round((-eye.radius + sag + eye.height(xy)) / 2.8e-6) * 2.8e-6
    return np.column_stack([xy, z]) + [100e-6, -50e-6, 30e-6]


def _row(name: str, res, ref) -> str:
    if isinstance(res, str):
        return f"{name:34s} {'not run: ' + res}"
    t = np.array(res["times"])
    tt = f"{t.min():.3f} / {np.median(t):.3f}" if len(t) > 1 else f"{t[0]:.2f} (once)"
    traced = f"{res['traced'] / 2**20:.0f}"
    agree = np.abs(res["T"] - ref).max() * 1e6
    return (f"{name:34s} {tt:>16s} {res['iterations']:>5d} {traced:>10s} "
            f"{res['rss'] / 2**20:>8.0f} {res['rss_growth'] / 2**20:>8.0f} {agree:>11.4f}")


def main(repeats: int, skip_pycpd: bool, skip_probreg: bool, skip_scaling: bool) -> None:
    Y, dense, X = make_clouds()
    print(machine())
    print(f"CPD: {len(Y)} source points (OCT at 300 µm) x {len(X)} target points (iiOCT), "
          f"alpha {MAIN_ALPHA_MM:g} mm^-2 = {MAIN_ALPHA_MM * 1e6:g} m^-2, beta {BETA * 1e3:g} mm, "
          f"tolerance {TOLERANCE:g} m^2; load {os.getloadavg()[0]:.2f}")
    print(f"{'method':34s} {'wall s min/med':>16s} {'iter':>5s} {'traced MiB':>10s} "
          f"{'RSS MiB':>8s} {'growth':>8s} {'vs exact µm':>11s}")
    rows, refs, ours = _comparison(Y, X, repeats, skip_pycpd, skip_probreg)
    ref = refs[MAIN_ALPHA_MM]
    V = octreg_cpd.voxel_downsample(dense, 300e-6)
    _beside_exact(f"eyesim, 3-D voxels (M = {len(V)})", V, X, MAIN_ALPHA_MM * 1e6, repeats)
    lateral = octreg_cpd.lateral_alpha(MAIN_ALPHA_MM * 1e6, LATERAL_RATIO)
    lateral_ref = _beside_exact(f"eyesim, alpha_xy = {LATERAL_RATIO:g} alpha_z", Y, X, lateral,
                                repeats)
    um = (MAIN_ALPHA_MM * 1e12, 2e-6)          # the same numbers read per µm² and in µm
    _beside_exact("eyesim, alpha/beta read in µm", Y, X, um[0], repeats, (um[1],))
    print("(exact: the dense algorithm in cpd_reference.py; pycpd and probreg once each, "
          "probreg with the exact run's iteration count; its G is float32, which the M-step's "
          "(diag(P1) G + alpha sigma^2 I) amplifies at small alpha: it agrees to nm at alpha "
          "2 mm^-2; RSS: peak of the method's process, growth: over its runs; voxel row: the "
          "dense OCT voxel-downsampled to 300 µm (a curved surface in 3-D voxels) against its "
          "own exact run; last row: alpha (x, y, z) = "
          f"({lateral[0]:g}, {lateral[1]:g}, {lateral[2]:g}) m^-2 against its own exact run; "
          f"µm row: alpha {um[0]:g} m^-2, beta {um[1] * 1e6:g} µm, the scenarios' reading of "
          "seed 000 (G = I, the diagonal M-step)")
    print("max |displacement| (x, y, z) of the exact runs [mm]: alpha isotropic "
          f"{_axis_max(ref['T'] - Y)}, lateral-penalised {_axis_max(lateral_ref['T'] - Y)}")
    sweep(Y, ours, refs)
    transfer(Y, dense, X, ours[MAIN_ALPHA_MM]["T"] - Y)
    if not skip_scaling:
        scaling(X)
    print(f"anchors: <= 0.5 s, >= 100x pycpd and <= 1 GiB here; seed 000 CPD 7.9-63.2 s (i5 "
          f"laptop); uptime now: {_uptime()}")


def _comparison(Y, X, repeats: int, skip_pycpd: bool, skip_probreg: bool):
    """(rows printed, exact runs per alpha, ours per alpha): ours and the exact algorithm at
    every alpha of Fig. 8, pycpd, probreg and the diagnostic variants at MAIN_ALPHA_MM. The
    eyesim rows run first: run after the exact runs (a minute on both cores), the main row
    took 3-24 % longer than the same iterations in the last row ("direct tiles only") in five
    runs here, while the two run alternately alone are equal (docs/notes.md#cpd-speed)."""
    ours = {a: run_isolated(OURS, Y, X, a * 1e6, repeats) for a in ALPHAS_MM}
    diagnostic = {name: run_isolated(name, Y, X, MAIN_ALPHA_MM * 1e6, repeats)
                  for name in DIAGNOSTIC}
    refs = {a: run_isolated(EXACT, Y, X, a * 1e6, 1) for a in ALPHAS_MM}
    ref = refs[MAIN_ALPHA_MM]
    rows = {OURS: ours[MAIN_ALPHA_MM], EXACT: ref}
    for name, skip in (("pycpd 2.0 DeformableRegistration", skip_pycpd),
                       ("probreg 0.3 NonRigidCPD", skip_probreg)):
        module = name.split()[0]
        if skip:
            rows[name] = "skipped (--skip-" + module + ")"
        elif not importable(module):
            rows[name] = f"{module} is not installed (pip install {module})"
        else:
            extra = [ref["iterations"]] if module == "probreg" else []
            rows[name] = run_isolated(name, Y, X, MAIN_ALPHA_MM * 1e6, 1, extra)
    rows |= diagnostic
    for name, res in rows.items():
        print(_row(name, res, ref["T"]))
    print(_target(rows[OURS], rows["pycpd 2.0 DeformableRegistration"]))
    _main_figures(rows)
    return rows, refs, ours


def _beside_exact(name: str, Y, X, alpha, repeats: int, extra=()) -> dict:
    """Ours on (Y, X, alpha) beside its own exact run, printed and recorded; the exact run."""
    res = run_isolated(OURS, Y, X, alpha, repeats, extra)
    ref = run_isolated(EXACT, Y, X, alpha, 1, extra)
    print(_row(name, res, ref["T"]))
    _wall(name, res, "its exact run", ref)
    return ref


def _median(res) -> float | None:
    return None if isinstance(res, str) else float(np.median(res["times"]))


def _wall(name: str, res, anchor: str, anchor_res, target: str = "") -> None:
    """A median wall time figure of ``res`` beside ``anchor_res``'s (a run_isolated result;
    a string: not run)."""
    if isinstance(anchor_res, str):
        anchor = f"{anchor} (not run: {anchor_res})"
    FIGURES.append(Figure("cpd", f"{name}: wall (median)", _median(res), "s", anchor,
                          _median(anchor_res), target))


def _main_figures(rows: dict) -> None:
    """The main comparison's figures: eyesim beside the exact algorithm, pycpd and probreg;
    the speed-up over pycpd, peak RSS and agreement; the diagnostic rows beside eyesim."""
    ours, ref = rows[OURS], rows[EXACT]
    _wall(OURS, ours, EXACT, ref, "<= 0.5 s")
    for name in ("pycpd 2.0 DeformableRegistration", "probreg 0.3 NonRigidCPD"):
        _wall(f"{OURS} vs {name.split()[0]}", ours, name, rows[name])
    pycpd = _median(rows["pycpd 2.0 DeformableRegistration"])
    FIGURES.append(Figure("cpd", "speed-up over pycpd (its wall / eyesim's median)",
                          None if pycpd is None else pycpd / _median(ours), "x",
                          target=">= 100x"))
    FIGURES.append(Figure("cpd", f"{OURS}: peak RSS", ours["rss"] / 2 ** 20, "MiB", EXACT,
                          ref["rss"] / 2 ** 20, "<= 1024 MiB"))
    FIGURES.append(Figure("cpd", f"{OURS}: max |difference| from exact", float(
        np.abs(ours["T"] - ref["T"]).max() * 1e6), "µm"))
    for name in DIAGNOSTIC:
        _wall(name, rows[name], OURS, ours)


def machine() -> str:
    """What the fast path's speed depends on, measured here: CPU and AVX-512, the compiled
    E-step kernel, the SIMD target numpy dispatches float32 exp to, the BLAS thread controls,
    E-step threads, load."""
    from numpy.lib.introspect import opt_func_info

    from octreg import _cpd_blas, _cpd_estep
    try:
        with open("/proc/cpuinfo") as f:
            lines = f.read().splitlines()
    except OSError:                                  # not Linux
        lines = []
    model = next((x.split(":", 1)[1].strip() for x in lines if x.startswith("model name")), "?")
    flags = next((x.split(":", 1)[1].split() for x in lines if x.startswith("flags")), [])
    simd = opt_func_info("^exp$", "float32")["exp"]["ff"]["current"]
    kernel = "compiled (octreg/_cpd_native.c)" if _cpd_estep.native() else \
        "numpy's passes (no compiled kernel: setup.py found no C compiler, or EYESIM_CPD_NATIVE=0)"
    controls = ", ".join(f"{Path(p).name}: {name}" for p, name, _ in _cpd_blas.blas_controls())
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    threads = min(_cpd_blas._THREADS, cores or 1)
    return (f"CPU: {model}, {os.cpu_count()} cores, AVX-512 {'yes' if 'avx512f' in flags else 'no'}"
            f"; E-step kernel: {kernel}; numpy {np.__version__} float32 exp -> {simd}\n"
            f"BLAS held to one thread via: {controls or 'nothing found (threads not held)'}; "
            f"E-step threads: {threads}; uptime: {_uptime()}")


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load average: " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def _target(ours, pycpd) -> str:
    """Median of eyesim's runs beside the targets and pycpd's run in this benchmark."""
    median = float(np.median(ours["times"]))
    line = f"eyesim median {median:.3f} s (target <= 0.5 s)"
    if isinstance(pycpd, str):
        return line + "; pycpd not run"
    t = pycpd["times"][0]
    return line + f"; pycpd {t:.1f} s: {t / median:.0f}x (target >= 100x)"


def scaling(X) -> None:
    """Past the dense kernel's crossover: 45^2 = 2 025 nodes (dense pivoted Cholesky) and
    90^2 = 8 100 (the low-rank kernel) over the same 10 x 10 mm, 5 iterations each, a wide
    (2 mm) and a narrow (0.5 mm, rank beyond K) kernel; linear growth would be 4x."""
    eye = model_eye()
    print(f"\nscaling past the {octreg_cpd._DENSE_KERNEL_POINTS}-node dense kernel (low rank "
          f"K = {octreg_cpd._LOW_RANK} above), 5 iterations against {len(X)} iiOCT points:")
    print(f"{'beta mm':>8s} {'nodes':>6s} {'kernel':>8s} {'rank':>5s} {'residual':>9s} "
          f"{'wall s':>7s} {'x 2025':>7s} {'load':>5s}")
    for beta in (BETA, 0.5e-3):
        first = None
        for n in (45, 90):
            Y = _oct(eye, _grid(4.95e-3, n, n))
            res = run_isolated("eyesim cpd_nonrigid", Y, X, MAIN_ALPHA_MM * 1e6, 1, (beta, 5))
            if isinstance(res, str):
                print(f"{beta * 1e3:8.1f} {len(Y):6d} not run: {res}")
                continue
            t, info = res["times"][0], res["info"]
            first = first or t
            path = "dense" if len(Y) <= octreg_cpd._DENSE_KERNEL_POINTS else "low rank"
            print(f"{beta * 1e3:8.1f} {len(Y):6d} {path:>8s} {info['rank']:5d} "
                  f"{info['residual']:9.1e} {t:7.2f} {t / first:7.2f} {res['load']:5.2f}")
            if n == 90:
                FIGURES.append(Figure("cpd", f"{len(Y)} nodes, beta {beta * 1e3:g} mm, 5 "
                                      "iterations: wall", t, "s", "2 025 nodes", first,
                                      "linear: ratio 4"))
    print("(issue 15, before: 2 000 vs 8 000 nodes 1.9 s vs 194 s; residual: bound of every "
          "entry of G - L L^T)")


def _axis_max(displacement: np.ndarray) -> str:
    return "(" + ", ".join(f"{v * 1e3:.3f}" for v in np.abs(displacement).max(axis=0)) + ")"


def sweep(Y, ours: dict, refs: dict) -> None:
    """Fig. 8's alpha sweep: ours against the exact algorithm at each alpha."""
    print(f"\nalpha sweep (Fig. 8): {'alpha mm^-2':>11s} {'m^-2':>8s} {'iter':>5s} "
          f"{'wall s min/med':>16s} {'exact s':>8s} {'vs exact µm':>11s} {'max |disp| mm':>13s}")
    for a_mm in ALPHAS_MM:
        t, ref = np.array(ours[a_mm]["times"]), refs[a_mm]
        print(f"{'':21s} {a_mm:>11g} {a_mm * 1e6:>8g} {ours[a_mm]['iterations']:>5d} "
              f"{t.min():>7.3f} / {np.median(t):.3f} {ref['times'][0]:>8.1f} "
              f"{np.abs(ours[a_mm]['T'] - ref['T']).max() * 1e6:>11.4f} "
              f"{np.abs(ref['T'] - Y).max() * 1e3:>13.3f}")
        if a_mm != MAIN_ALPHA_MM:                   # that one is the main row's
            _wall(f"{OURS}, alpha {a_mm:g} mm^-2", ours[a_mm], EXACT, ref)


def transfer(Y, dense, X, displacement) -> None:
    """Seed 000's dense transfer: the 4 nearest downsampled points, distance-weighted, of the
    (M, 3) ``displacement`` [m] of the source Y (M, 3) by eyesim's CPD at MAIN_ALPHA_MM."""
    t0 = time.perf_counter()
    moved = octreg_cpd.transfer_displacements(dense, Y, displacement)
    dt = time.perf_counter() - t0
    FIGURES.append(Figure("cpd", f"transfer to the dense OCT cloud ({len(dense)} points, k = 4)",
                          dt, "s"))
    from scipy.spatial import cKDTree
    tree = cKDTree(X)
    d, _ = tree.query(moved)
    print(f"\ntransfer to the dense OCT cloud ({len(dense)} points, k = 4): {dt:.3f} s; "
          f"distance to the nearest iiOCT point median {np.median(d) * 1e6:.1f} µm, "
          f"95 % {np.percentile(d, 95) * 1e6:.1f} µm (before CPD "
          f"{np.median(tree.query(dense)[0]) * 1e6:.1f} µm)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs of eyesim's CPD")
    parser.add_argument("--skip-pycpd", action="store_true", help="pycpd takes ~70 s")
    parser.add_argument("--skip-probreg", action="store_true", help="probreg takes ~20 s")
    parser.add_argument("--skip-scaling", action="store_true", help="the 2 025 / 8 100-node runs")
    parser.add_argument("--quick", action="store_true",
                        help="2 repeats, no pycpd, probreg or scaling runs")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    a = parser.parse_args()
    if a.quick:
        a.repeats = min(a.repeats, 2)
        a.skip_pycpd = a.skip_probreg = a.skip_scaling = True
    main(a.repeats, a.skip_pycpd, a.skip_probreg, a.skip_scaling)
    if a.json is not None:
        write_json(FIGURES, a.json)
