/* The direct tiles' sums of the CPD E-step (octreg/_cpd_estep.py, _batch_sums), fused.
 *
 * For each of the B tiles of a batch, n target points with basis rows b_i = [1, u, |u|^2]
 * (n, 5) and the shift A (5, 5) with [1, x, |x|^2] = A b, against its m candidate centroids
 * (columns of the exponent coefficients g (5, M + 1) about the origin):
 *     h_j = log2(e) A^T g_j (float32),  K_ij = 2^max(b_i . h_j, -100),
 *     q_i = 1 / (sum_j K_ij + c),  S_aj = sum_i q_i b_ia K_ij,  acc[:, j] += A S_j (float64)
 * the float32 arithmetic of numpy's passes (_coefficients, basis @ coef, exp,
 * (basis^T q) @ K, _accumulate), in one pass over the kernel: four rows at a time, so that
 * each coefficient and each sum is loaded once per four rows (numpy's passes stream the
 * (n, m) kernel through memory three times), and 2^x inline (``exp2_kernel``: a degree-5
 * polynomial on the rounding remainder, relative error <= 3e-7 against float64, tested through
 * ``exp2``), which the compiler vectorises with the loop. The exponents lie in [-100, ~0], so
 * the range checks and special values that make a library expf general (and a call per
 * vector) are not needed: inside this kernel Cephes' expf took 0.52 ns per entry and this one
 * about 0.4 (docs/notes.md#cpd-speed). No -ffast-math: the loops' sums are vectorised by
 * `omp simd` reductions (-fopenmp-simd), so no other floating-point rule changes. A tile
 * whose least row sum falls below ``tiny`` (a point far from every centroid) is flagged and
 * left out of acc, for the caller's float64 rows.
 *
 * Hand-written because no dependency fuses a matrix product with exp and a reduction (numpy,
 * scipy and open3d evaluate them as separate passes). Built as an optional extension
 * (setup.py): when it is absent octreg takes the numpy path, which gives the same sums within
 * float32 rounding.
 *
 * Python: batch_sums(basis, shift, g, cols, widths, c, tiny, acc, bad, B, n, M1, W) -> None:
 * C-contiguous basis (B, n, 5) float32, shift (B, 5, 5) float64, g (5, M1) float64, cols
 * (B, W) intp or None (tile columns 0..m-1), widths (B,) intp (m of each tile, <= W), acc
 * (5, M1) float64 added to, bad (B,) uint8 written. Rows whose basis starts with 0 are
 * padding. The GIL is released while it runs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define FLOOR2 (-100.0f)             /* log2 of the kernel floor 2^-100 (_cpd_estep) */
#define LOG2E 1.4426950408889634     /* exponents are taken in log2 units: exp(e) = 2^(e log2 e) */
#define ROWS 4                       /* kernel rows evaluated together */
#define ROUND 12582912.0f            /* 1.5 2^23: v + ROUND - ROUND rounds v, |v| < 2^22 */
#define ROUND_BITS 0x4B400000        /* the bits of ROUND */

/* the helpers are compiled into each clone of their callers (AVX2 and baseline x86-64) */
#if defined(__GNUC__)
#define INLINE inline __attribute__((always_inline))
#else
#define INLINE inline
#endif
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define CLONES
#endif

/* 2^x for x in [FLOOR2, 126]: x = n + r with n = round(x) (the magic-number rounding, whose
 * sum t also holds n in its low mantissa bits), |r| <= 1/2; 2^r by a degree-5 polynomial
 * fitted for the least largest relative error on [-1/2, 1/2] (Lawson's iteration on 4000
 * Chebyshev nodes: 7.5e-8 in exact arithmetic, 2.3e-7 in float32), times 2^n built in the
 * exponent bits (n >= -100: a normal float). */
static INLINE float exp2_kernel(float x)
{
    x = x > FLOOR2 ? x : FLOOR2;          /* the forms of maxps and minps: vectorised as such */
    x = x < 126.0f ? x : 126.0f;
    const float t = x + ROUND;
    const float r = x - (t - ROUND);
    const float p = ((((1.327647245e-03f * r + 9.675540961e-03f) * r + 5.550713092e-02f) * r
                      + 2.402212024e-01f) * r + 6.931469440e-01f) * r + 1.000000119e+00f;
    int32_t bits;
    memcpy(&bits, &t, sizeof bits);
    bits = (bits - ROUND_BITS + 127) << 23;  /* bits(t) - bits(ROUND) = n */
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

/* Four kernel rows of the basis rows bb = [1, u, |u|^2] against the first m columns of the
 * coefficients g (5, stride): K into k (4, m), their sums into sum (4,). Row 4 of g holds
 * one value h4 for every column (f rho^2: ``batch_tile``), so b . g_j = g0_j + u . g1:3_j
 * + |u|^2 h4, the last term once per row. */
static INLINE void kernel_rows(const float bb[ROWS][5], const float *restrict g, Py_ssize_t m,
                               Py_ssize_t stride, float *restrict k, float sum[ROWS])
{
    float a0 = 0.0f, a1 = 0.0f, a2 = 0.0f, a3 = 0.0f;
    float *restrict k0 = k, *restrict k1 = k + m, *restrict k2 = k + 2 * m,
          *restrict k3 = k + 3 * m;
    const float h4 = g[4 * stride];
    const float c0 = bb[0][4] * h4, c1 = bb[1][4] * h4, c2 = bb[2][4] * h4, c3 = bb[3][4] * h4;
#pragma omp simd reduction(+ : a0, a1, a2, a3)
    for (Py_ssize_t j = 0; j < m; j++) {
        const float g0 = g[j], g1 = g[stride + j], g2 = g[2 * stride + j],
                    g3 = g[3 * stride + j];
        float e0 = g0 + bb[0][1] * g1 + bb[0][2] * g2 + bb[0][3] * g3 + c0;
        float e1 = g0 + bb[1][1] * g1 + bb[1][2] * g2 + bb[1][3] * g3 + c1;
        float e2 = g0 + bb[2][1] * g1 + bb[2][2] * g2 + bb[2][3] * g3 + c2;
        float e3 = g0 + bb[3][1] * g1 + bb[3][2] * g2 + bb[3][3] * g3 + c3;
        e0 = exp2_kernel(e0), e1 = exp2_kernel(e1), e2 = exp2_kernel(e2), e3 = exp2_kernel(e3);
        k0[j] = e0, k1[j] = e1, k2[j] = e2, k3[j] = e3;
        a0 += e0, a1 += e1, a2 += e2, a3 += e3;
    }
    sum[0] = a0, sum[1] = a1, sum[2] = a2, sum[3] = a3;
}

/* S[:, :m] += sum_r w[r][a] k[r] for the four rows k (4, m) weighted by w (4, 5); S is
 * (5, stride). */
static INLINE void accumulate(const float w[ROWS][5], const float *restrict k, Py_ssize_t m,
                              Py_ssize_t stride, float *restrict S)
{
    const float *restrict k0 = k, *restrict k1 = k + m, *restrict k2 = k + 2 * m,
                *restrict k3 = k + 3 * m;
    for (int a = 0; a < 5; a++) {
        float *restrict s = S + a * stride;
        const float w0 = w[0][a], w1 = w[1][a], w2 = w[2][a], w3 = w[3][a];
#pragma omp simd
        for (Py_ssize_t j = 0; j < m; j++)
            s[j] += w0 * k0[j] + w1 * k1[j] + w2 * k2[j] + w3 * k3[j];
    }
}

/* One tile's kernel sums on its basis: basis b (n, 5), coefficients g (5, m), outlier term c;
 * S (5, m) written, k is (4, m) scratch. Returns the least kernel row sum of its points. */
static INLINE float tile(const float *restrict b, const float *restrict g, Py_ssize_t n,
                         Py_ssize_t m, float c, float *restrict S, float *restrict k)
{
    float least = INFINITY;
    memset(S, 0, sizeof(float) * 5 * (size_t)m);
    for (Py_ssize_t i0 = 0; i0 < n; i0 += ROWS) {
        float bb[ROWS][5], w[ROWS][5], sum[ROWS];
        for (int r = 0; r < ROWS; r++)
            for (int a = 0; a < 5; a++)
                bb[r][a] = i0 + r < n ? b[5 * (i0 + r) + a] : 0.0f;
        kernel_rows(bb, g, m, m, k, sum);
        for (int r = 0; r < ROWS; r++) {
            const int point = bb[r][0] != 0.0f;          /* b0 = 1 on a point, 0 on padding */
            const float q = point ? 1.0f / (sum[r] + c) : 0.0f;
            if (point && sum[r] < least)
                least = sum[r];
            for (int a = 0; a < 5; a++)
                w[r][a] = q * bb[r][a];
        }
        accumulate(w, k, m, m, S);
    }
    return least;
}

/* The arguments of batch_sums: B tiles of n points against m <= W columns each, of the
 * M1 = M + 1 columns of g and acc. */
typedef struct {
    const float *basis;        /* (B, n, 5) */
    const double *shift;       /* (B, 5, 5) A: [1, x, |x|^2] = A b */
    const double *g;           /* (5, M1) exponent coefficients about the origin */
    const Py_ssize_t *cols;    /* (B, W) centroid columns, or NULL: column j is j */
    const Py_ssize_t *widths;  /* (B,) m of each tile */
    double *acc;               /* (5, M1) sums about the origin, added to */
    unsigned char *bad;        /* (B,) 1 where a row sum fell below tiny (acc left alone) */
    Py_ssize_t B, n, M1, W;
    float c, tiny;
} Batch;

/* Tile t of the batch: its coefficients A^T g_col on its basis (float32), its kernel sums
 * S, and A S added to acc at its columns unless a row sum underflowed. coef, S: (5, W) and
 * k: (4, W) scratch. Column 4 of A is (0, 0, 0, 0, rho^2) and row 4 of g is f for every
 * centroid, so row 4 of the coefficients is f rho^2 throughout (``kernel_rows``). */
CLONES static void batch_tile(const Batch *in, Py_ssize_t t, float *restrict coef,
                              float *restrict S, float *restrict k)
{
    const double *A = in->shift + 25 * t;
    const Py_ssize_t m = in->widths[t], *cols = in->cols ? in->cols + t * in->W : NULL;
    for (Py_ssize_t j = 0; j < m; j++) {
        const Py_ssize_t col = cols ? cols[j] : j;
        for (int a = 0; a < 5; a++) {
            double v = 0.0;
            for (int b = 0; b < 5; b++)
                v += A[5 * b + a] * in->g[b * in->M1 + col];
            coef[a * m + j] = (float)(v * LOG2E);
        }
    }
    const float least = tile(in->basis + t * in->n * 5, coef, in->n, m, in->c, S, k);
    in->bad[t] = least < in->tiny;
    if (in->bad[t])
        return;
    for (Py_ssize_t j = 0; j < m; j++) {
        const Py_ssize_t col = cols ? cols[j] : j;
        for (int a = 0; a < 5; a++) {
            double v = 0.0;
            for (int b = 0; b < 5; b++)
                v += A[5 * a + b] * (double)S[b * m + j];
            in->acc[a * in->M1 + col] += v;
        }
    }
}

/* A buffer of items values of size bytes each. */
static int sized(Py_buffer *view, const char *name, Py_ssize_t items, Py_ssize_t size)
{
    if (view->len != items * size) {
        PyErr_Format(PyExc_ValueError, "batch_sums: expected %s as %zd items of %zd bytes "
                     "(%zd bytes), got %zd bytes", name, items, size, items * size, view->len);
        return 0;
    }
    return 1;
}

CLONES static void exp2_all(const float *restrict x, float *restrict y, Py_ssize_t count)
{
#pragma omp simd
    for (Py_ssize_t i = 0; i < count; i++)
        y[i] = exp2_kernel(x[i]);
}

/* exp2(x, y) -> None: y = the kernel's 2^x of x, float32 buffers of one length, x clamped to
 * [-100, 126] (for the tests). */
static PyObject *exp2_buffer(PyObject *self, PyObject *args)
{
    Py_buffer x, y;
    if (!PyArg_ParseTuple(args, "y*w*", &x, &y))
        return NULL;
    PyObject *result = NULL;
    if (x.len != y.len || x.len % 4) {
        PyErr_Format(PyExc_ValueError, "exp2: expected two float32 buffers of one length, got "
                     "%zd and %zd bytes", x.len, y.len);
    } else {
        exp2_all((const float *)x.buf, (float *)y.buf, x.len / 4);
        result = Py_None;
        Py_INCREF(result);
    }
    PyBuffer_Release(&x);
    PyBuffer_Release(&y);
    return result;
}

/* batch_sums(basis, shift, g, cols, widths, c, tiny, acc, bad, B, n, M1, W) -> None
 * (module comment); cols may be None. */
static PyObject *batch_sums(PyObject *self, PyObject *args)
{
    Py_buffer basis, shift, g, cols = {0}, widths, acc, bad;
    PyObject *cols_obj;
    Batch in;
    if (!PyArg_ParseTuple(args, "y*y*y*Oy*ffw*w*nnnn", &basis, &shift, &g, &cols_obj, &widths,
                          &in.c, &in.tiny, &acc, &bad, &in.B, &in.n, &in.M1, &in.W))
        return NULL;
    PyObject *result = NULL;
    float *scratch = NULL;
    const int has_cols = cols_obj != Py_None;
    if (has_cols && PyObject_GetBuffer(cols_obj, &cols, PyBUF_SIMPLE) < 0)
        goto done;
    if (in.B < 0 || in.n < 0 || in.W < 1 || in.M1 < 2 || (!has_cols && in.W > in.M1 - 1)) {
        PyErr_Format(PyExc_ValueError, "batch_sums: expected B, n >= 0, M1 >= 2 and "
                     "1 <= W (<= M1 - 1 without cols), got B = %zd, n = %zd, M1 = %zd, W = %zd",
                     in.B, in.n, in.M1, in.W);
        goto done;
    }
    if (!(sized(&basis, "basis (B, n, 5) float32", in.B * in.n * 5, 4)
          && sized(&shift, "shift (B, 5, 5) float64", in.B * 25, 8)
          && sized(&g, "g (5, M1) float64", 5 * in.M1, 8)
          && (!has_cols || sized(&cols, "cols (B, W) intp", in.B * in.W, sizeof(Py_ssize_t)))
          && sized(&widths, "widths (B,) intp", in.B, sizeof(Py_ssize_t))
          && sized(&acc, "acc (5, M1) float64", 5 * in.M1, 8)
          && sized(&bad, "bad (B,) uint8", in.B, 1)))
        goto done;
    in.basis = basis.buf, in.shift = shift.buf, in.g = g.buf, in.widths = widths.buf;
    in.cols = has_cols ? cols.buf : NULL, in.acc = acc.buf, in.bad = bad.buf;
    for (Py_ssize_t t = 0; t < in.B; t++) {
        int ok = in.widths[t] >= 0 && in.widths[t] <= in.W;
        for (Py_ssize_t j = 0; ok && has_cols && j < in.widths[t]; j++)
            ok = in.cols[t * in.W + j] >= 0 && in.cols[t * in.W + j] < in.M1;
        if (!ok) {
            PyErr_Format(PyExc_ValueError, "batch_sums: expected tile %zd's width in [0, W = "
                         "%zd] and its columns in [0, M1 = %zd)", t, in.W, in.M1);
            goto done;
        }
    }
    scratch = malloc(sizeof(float) * (5 + 5 + ROWS) * (size_t)in.W);
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t t = 0; t < in.B; t++)
        batch_tile(&in, t, scratch, scratch + 5 * in.W, scratch + 10 * in.W);
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    free(scratch);
    PyBuffer_Release(&basis);
    PyBuffer_Release(&shift);
    PyBuffer_Release(&g);
    if (has_cols && cols.obj != NULL)
        PyBuffer_Release(&cols);
    PyBuffer_Release(&widths);
    PyBuffer_Release(&acc);
    PyBuffer_Release(&bad);
    return result;
}

static PyMethodDef methods[] = {
    {"exp2", exp2_buffer, METH_VARARGS,
     "exp2(x, y): y = 2^x of float32 buffers by the kernel's exp2 (x clamped to [-100, 126])"},
    {"batch_sums", batch_sums, METH_VARARGS,
     "batch_sums(basis, shift, g, cols, widths, c, tiny, acc, bad, B, n, M1, W): a batch of "
     "tiles' E-step sums added to acc (module comment of octreg/_cpd_native.c)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_cpd_native",
                                    "The CPD E-step's fused tile sums (octreg/_cpd_native.c).",
                                    -1, methods};

PyMODINIT_FUNC PyInit__cpd_native(void) { return PyModule_Create(&module); }
