"""The optional compiled part of octreg: the CPD E-step's fused tile sums
(octreg/_cpd_native.c). Everything else is in pyproject.toml. Without a C compiler the build
goes on without it and octreg takes its numpy path (octreg/_cpd_estep.py). The editable
install (tools/bootstrap.sh) builds it in place: run it again after editing the C file."""

import sys

from setuptools import Extension, setup

# -fopenmp-simd: the kernel's `omp simd` loops (vectorised sums; no OpenMP runtime);
# -fno-trapping-math: its clamps become vector max/min (no FP exception is ever read)
FLAGS = [] if sys.platform == "win32" else ["-O3", "-fopenmp-simd", "-fno-trapping-math"]

setup(ext_modules=[Extension("octreg._cpd_native", ["octreg/_cpd_native.c"],
                             extra_compile_args=FLAGS, optional=True)])
