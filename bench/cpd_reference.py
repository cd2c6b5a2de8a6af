"""The CPD implementations bench_cpd.py compares, each run in a fresh interpreter
(``run_isolated``: its own peak RSS and import state): eyesim's ``cpd_nonrigid`` and two
diagnostic variants of it, the exact dense float64 algorithm (pycpd's equations written out,
an independent reference), pycpd and probreg.

    .venv/bin/python bench/cpd_reference.py --worker JOB.pkl OUT.pkl    # run_isolated's child
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from octreg import cpd as octreg_cpd  # noqa: E402

BETA, TOLERANCE = 2e-3, 1e-9          # [m], [m^2]
OURS, EXACT = "eyesim cpd_nonrigid", "exact dense float64"


def dense_reference(Y, X, alpha, beta=BETA, max_iterations=100, tolerance=TOLERANCE, w=0.0):
    """The exact algorithm: pycpd's DeformableRegistration equations in float64, the M x N
    probabilities formed in chunks of targets (bounded memory), distances by one product
    about the target's mean (CPD is translation invariant); alpha a scalar or one per axis."""
    origin = X.mean(axis=0)
    Y, X = Y - origin, X - origin
    M, N = len(Y), len(X)
    G = np.exp(-np.sum((Y[:, None] - Y[None]) ** 2, axis=2) / (2 * beta ** 2))
    sigma2 = (np.sum((X.mean(0) - Y.mean(0)) ** 2) + np.var(X, 0).sum() + np.var(Y, 0).sum()) / 3
    T, xx, diff, it = Y.copy(), np.sum(X * X, axis=1), np.inf, 0
    while it < max_iterations and diff > tolerance:
        c = (2 * np.pi * sigma2) ** 1.5 * w / (1 - w) * M / N
        p1, px, pt1, tt = np.zeros(M), np.zeros((M, 3)), np.zeros(N), np.sum(T * T, axis=1)
        for a in range(0, N, 4096):
            d2 = np.maximum(tt[:, None] + xx[None, a:a + 4096] - 2 * T @ X[a:a + 4096].T, 0)
            P = np.exp(-d2 / (2 * sigma2))
            den = P.sum(axis=0)
            den[den == 0] = np.finfo(float).eps
            P /= den + c
            p1 += P.sum(axis=1)
            px += P @ X[a:a + 4096]
            pt1[a:a + 4096] = P.sum(axis=0)
        B = px - p1[:, None] * Y
        if np.ndim(alpha) == 0:
            W = np.linalg.solve(p1[:, None] * G + alpha * sigma2 * np.eye(M), B)
        else:                                        # the columns of W decouple
            W = np.column_stack([np.linalg.solve(p1[:, None] * G + a * sigma2 * np.eye(M),
                                                 B[:, d]) for d, a in enumerate(alpha)])
        T = Y + G @ W
        new = (pt1 @ xx - 2 * np.sum(T * px) + p1 @ np.sum(T * T, axis=1)) / (p1.sum() * 3)
        new = tolerance / 10 if new <= 0 else new
        diff, sigma2, it = abs(new - sigma2), new, it + 1
    return T + origin, it


def _pycpd(Y, X, alpha):
    import pycpd
    reg = pycpd.DeformableRegistration(X=X, Y=Y, alpha=alpha, beta=BETA, tolerance=TOLERANCE)
    T, _ = reg.register()
    return T, reg.iteration


def _probreg(Y, X, alpha, iterations):
    from probreg import cpd
    # probreg's beta is the kernel variance (G = exp(-d^2 / (2 beta))); lmd is alpha
    res = cpd.registration_cpd(Y, X, tf_type_name="nonrigid", w=0.0, maxiter=iterations,
                               tol=0.0, beta=BETA ** 2, lmd=alpha)
    return res.transformation.transform(Y), iterations


def _ours(Y, X, alpha, beta=BETA, max_iterations=100):
    r = octreg_cpd.cpd_nonrigid(Y, X, alpha, beta, tolerance=TOLERANCE,
                                max_iterations=max_iterations)
    return r.transformed, r.iterations, dict(rank=r.kernel_rank, residual=r.kernel_residual)


def _ours_one_thread(Y, X, alpha, beta=BETA):
    from octreg import _cpd_blas
    _cpd_blas._THREADS = 1
    return _ours(Y, X, alpha, beta)


def _ours_numpy(Y, X, alpha, beta=BETA):
    """eyesim with the E-step's direct tiles through numpy's passes instead of the compiled
    kernel (octreg/_cpd_native.c): the code before it, and what a machine without a C
    compiler runs."""
    os.environ["EYESIM_CPD_NATIVE"] = "0"
    return _ours(Y, X, alpha, beta)


def _ours_direct(Y, X, alpha, beta=BETA):
    """eyesim without the interpolated E-step (every iteration on the direct tiles)."""
    from octreg import _cpd_chebyshev
    _cpd_chebyshev.plan = lambda *args: None
    return _ours(Y, X, alpha, beta)


DIAGNOSTIC = ("eyesim, 1 E-step thread", "eyesim, numpy E-step", "eyesim, direct tiles only")
METHODS = {"eyesim cpd_nonrigid": _ours, "exact dense float64": dense_reference,
           "pycpd 2.0 DeformableRegistration": _pycpd, "probreg 0.3 NonRigidCPD": _probreg,
           "eyesim, 1 E-step thread": _ours_one_thread, "eyesim, numpy E-step": _ours_numpy,
           "eyesim, direct tiles only": _ours_direct}


def worker(job: dict) -> dict:
    """Run one method in this process: ``repeats`` timed runs and one run under tracemalloc
    (the same run when repeats == 1); peak RSS of the process and its growth over the runs."""
    fn = METHODS[job["method"]]
    args = [job["Y"], job["X"], job["alpha"]] + job.get("extra", [])
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    times = []
    for _ in range(job["repeats"] if job["repeats"] > 1 else 0):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    tracemalloc.start()
    t0 = time.perf_counter()
    T, iterations, *info = fn(*args)
    times = times or [time.perf_counter() - t0]
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return dict(T=T, iterations=iterations, times=times, traced=peak, info=(info or [{}])[0],
                rss=rss * 1024, rss_growth=(rss - rss0) * 1024, load=os.getloadavg()[0])


def run_isolated(method: str, Y, X, alpha, repeats: int, extra=()) -> dict | str:
    """``worker`` in a fresh interpreter (own peak RSS); returns its result or the error."""
    with tempfile.TemporaryDirectory() as tmp:
        job, out = Path(tmp) / "job.pkl", Path(tmp) / "out.pkl"
        job.write_bytes(pickle.dumps(dict(method=method, Y=Y, X=X, alpha=alpha,
                                          repeats=repeats, extra=list(extra))))
        proc = subprocess.run([sys.executable, __file__, "--worker", str(job), str(out)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            return proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"
        return pickle.loads(out.read_bytes())


def importable(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--worker":
        Path(sys.argv[3]).write_bytes(pickle.dumps(worker(pickle.loads(
            Path(sys.argv[2]).read_bytes()))))
