/* The distance engine's two per-evaluation loops in C (rt_core/controller/distance/fast.py has
 * their contract and the numpy equivalents): the BBL radius, and per pair the least element pair,
 * its witness points, normal and gradient row. Plain C on buffers: no library headers. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define CORE_CONTACT_EPS 1e-9

typedef struct {
    Py_buffer b;
    int ok;
} Buf;

static int get(PyObject *o, Buf *x, int writable, int ndim, const char *what) {
    x->ok = 0;
    if (PyObject_GetBuffer(o, &x->b, PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    x->ok = 1;
    if (x->b.ndim != ndim || x->b.itemsize != 8) {
        PyErr_Format(PyExc_ValueError, "%s: expected %d-d buffer of 8-byte items", what, ndim);
        return -1;
    }
    return 0;
}

static void rel(Buf *x) {
    if (x->ok) PyBuffer_Release(&x->b);
    x->ok = 0;
}

#define AT1(x, i) (*(double *)((char *)(x).b.buf + (i) * (x).b.strides[0]))
#define AT2(x, i, j) (*(double *)((char *)(x).b.buf + (i) * (x).b.strides[0] + (j) * (x).b.strides[1]))
#define IAT1(x, i) (*(long long *)((char *)(x).b.buf + (i) * (x).b.strides[0]))

/* bbl(oMi (nj, 12), seg_joint (S,) int64, verts (S*K, 3), vrad (S*K,), K, bbl_joint, bbl_local
 * (4, 4), h, out_H (4, 4), out_ends (2, 3)) -> radius */
static PyObject *bbl(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "bbl takes 10 arguments");
        return NULL;
    }
    Buf oMi = {0}, sj = {0}, verts = {0}, vrad = {0}, loc = {0}, outH = {0}, ends = {0};
    PyObject *ret = NULL;
    long K = PyLong_AsLong(args[4]);
    long bj = PyLong_AsLong(args[5]);
    double h = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred()) return NULL;
    if (get(args[0], &oMi, 0, 2, "oMi") || get(args[1], &sj, 0, 1, "seg_joint") ||
        get(args[2], &verts, 0, 2, "verts") || get(args[3], &vrad, 0, 1, "vrad") ||
        get(args[6], &loc, 0, 2, "bbl_local") || get(args[8], &outH, 1, 2, "out_H") ||
        get(args[9], &ends, 1, 2, "out_ends"))
        goto done;
    {
        Py_ssize_t S = sj.b.shape[0];
        double A[3][4], H[3][4];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) A[i][j] = AT2(oMi, bj, 3 * j + i);
            A[i][3] = AT2(oMi, bj, 9 + i);
        }
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 4; j++) {
                double s = 0.0;
                for (int k = 0; k < 3; k++) s += A[i][k] * AT2(loc, k, j);
                H[i][j] = s + A[i][3] * AT2(loc, 3, j);
            }
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 4; j++) AT2(outH, i, j) = H[i][j];
        for (int j = 0; j < 4; j++) AT2(outH, 3, j) = (j == 3) ? 1.0 : 0.0;
        double c[3] = {H[0][3], H[1][3], H[2][3]}, z[3] = {H[0][2], H[1][2], H[2][2]};
        for (int i = 0; i < 3; i++) {
            AT2(ends, 0, i) = c[i] - h * z[i];
            AT2(ends, 1, i) = c[i] + h * z[i];
        }
        double rmax = -INFINITY;
        for (Py_ssize_t s = 0; s < S; s++) {
            long long j = IAT1(sj, s);
            double R[3][3], t[3];
            for (int a = 0; a < 3; a++) {
                for (int b = 0; b < 3; b++) R[a][b] = AT2(oMi, j, 3 * b + a);
                t[a] = AT2(oMi, j, 9 + a);
            }
            for (long k = 0; k < K; k++) {
                Py_ssize_t v = s * K + k;
                double p[3] = {AT2(verts, v, 0), AT2(verts, v, 1), AT2(verts, v, 2)}, w[3];
                for (int a = 0; a < 3; a++)
                    w[a] = R[a][0] * p[0] + R[a][1] * p[1] + R[a][2] * p[2] + t[a] - c[a];
                double sd = z[0] * w[0] + z[1] * w[1] + z[2] * w[2];
                if (sd > h) sd = h;
                if (sd < -h) sd = -h;
                double e0 = w[0] - z[0] * sd, e1 = w[1] - z[1] * sd, e2 = w[2] - z[2] * sd;
                double r = sqrt(e0 * e0 + e1 * e1 + e2 * e2) + AT1(vrad, v);
                if (r > rmax) rmax = r;
            }
        }
        ret = PyFloat_FromDouble(rmax);
    }
done:
    rel(&oMi), rel(&sj), rel(&verts), rel(&vrad), rel(&loc), rel(&outH), rel(&ends);
    return ret;
}

/* pairs(blocks (tuple of (n_b, 10) views: d | n | p1 | p2), radii (T,), r1 (T,), r2 (T,),
 * starts (P + 1,) int64, thr (P,) or None, J (6, nv), mdiff (P, nv), out (P, 12 + nv),
 * rows (P,) int64) -> number of detailed rows, or -1 if a core contact or a non-finite normal
 * needs the numpy path. out row: d | p1 | p2 | n | r1 | r2 | grad; rows not detailed are NaN
 * after d. */
static PyObject *pairs(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "pairs takes 10 arguments");
        return NULL;
    }
    PyObject *blocks = args[0];
    if (!PyTuple_Check(blocks)) {
        PyErr_SetString(PyExc_TypeError, "blocks must be a tuple");
        return NULL;
    }
    Py_ssize_t nb = PyTuple_GET_SIZE(blocks);
    Buf bl_stack[16];
    Py_ssize_t bstart_stack[17];
    Buf *bl = bl_stack;
    Py_ssize_t *bstart = bstart_stack;
    if (nb > 16) {
        bl = PyMem_Malloc(nb * sizeof(Buf));
        bstart = PyMem_Malloc((nb + 1) * sizeof(Py_ssize_t));
        if (!bl || !bstart) {
            PyMem_Free(bl), PyMem_Free(bstart);
            return PyErr_NoMemory();
        }
    }
    Buf radii = {0}, r1 = {0}, r2 = {0}, starts = {0}, thr = {0}, J = {0}, md = {0}, out = {0},
        rows = {0};
    PyObject *ret = NULL;
    int have_thr = args[5] != Py_None;
    Py_ssize_t got = 0;
    bstart[0] = 0;
    for (; got < nb; got++) {
        if (get(PyTuple_GET_ITEM(blocks, got), &bl[got], 0, 2, "block")) goto done;
        bstart[got + 1] = bstart[got] + bl[got].b.shape[0];
    }
    if (get(args[1], &radii, 0, 1, "radii") || get(args[2], &r1, 0, 1, "r1") ||
        get(args[3], &r2, 0, 1, "r2") || get(args[4], &starts, 0, 1, "starts") ||
        (have_thr && get(args[5], &thr, 0, 1, "thr")) || get(args[6], &J, 0, 2, "J") ||
        get(args[7], &md, 0, 2, "mdiff") || get(args[8], &out, 1, 2, "out") ||
        get(args[9], &rows, 1, 1, "rows"))
        goto done;
    {
        Py_ssize_t P = starts.b.shape[0] - 1, nv = J.b.shape[1], T = bstart[nb];
        if (radii.b.shape[0] != T || out.b.shape[0] != P || out.b.shape[1] != 12 + nv ||
            md.b.shape[0] != P || md.b.shape[1] != nv || rows.b.shape[0] < P ||
            J.b.shape[0] != 6 || IAT1(starts, P) != T) {
            PyErr_SetString(PyExc_ValueError, "pairs: inconsistent shapes");
            goto done;
        }
        long nrows = 0;
        Py_ssize_t b = 0;
        for (Py_ssize_t p = 0; p < P; p++) {
            Py_ssize_t t0 = (Py_ssize_t)IAT1(starts, p), t1 = (Py_ssize_t)IAT1(starts, p + 1);
            double dmin = INFINITY;
            Py_ssize_t best = -1, bb = 0;
            for (Py_ssize_t t = t0; t < t1; t++) {
                while (t >= bstart[b + 1]) b++;
                double d = AT2(bl[b], t - bstart[b], 0);
                if (!(d + AT1(radii, t) > CORE_CONTACT_EPS)) { /* intersecting cores, NaN */
                    ret = PyLong_FromLong(-1);
                    goto done;
                }
                if (d < dmin || best < 0) {
                    dmin = d, best = t, bb = b;
                }
            }
            double *o = (double *)((char *)out.b.buf + p * out.b.strides[0]);
            o[0] = dmin;
            if (have_thr && !(dmin < AT1(thr, p))) {
                for (Py_ssize_t k = 1; k < 12 + nv; k++) o[k] = NAN;
                continue;
            }
            Py_ssize_t k = best - bstart[bb];
            double n[3], q[3], x[3];
            for (int a = 0; a < 3; a++) {
                n[a] = AT2(bl[bb], k, 1 + a);
                q[a] = AT2(bl[bb], k, 4 + a);
            }
            if (!(isfinite(n[0]) && isfinite(n[1]) && isfinite(n[2]))) {
                ret = PyLong_FromLong(-1);
                goto done;
            }
            x[0] = q[1] * n[2] - q[2] * n[1]; /* p1 x n */
            x[1] = q[2] * n[0] - q[0] * n[2];
            x[2] = q[0] * n[1] - q[1] * n[0];
            for (int a = 0; a < 3; a++) {
                o[1 + a] = q[a];
                o[4 + a] = q[a] + dmin * n[a];
                o[7 + a] = n[a];
            }
            o[10] = AT1(r1, best);
            o[11] = AT1(r2, best);
            for (Py_ssize_t v = 0; v < nv; v++) {
                double m = AT2(md, p, v);
                if (m == 0.0) {
                    o[12 + v] = 0.0;
                    continue;
                }
                double g = n[0] * AT2(J, 0, v) + n[1] * AT2(J, 1, v) + n[2] * AT2(J, 2, v) +
                           x[0] * AT2(J, 3, v) + x[1] * AT2(J, 4, v) + x[2] * AT2(J, 5, v);
                o[12 + v] = g * m;
            }
            IAT1(rows, nrows) = p;
            nrows++;
        }
        ret = PyLong_FromLong(nrows);
    }
done:
    for (Py_ssize_t i = 0; i < got; i++) rel(&bl[i]);
    rel(&radii), rel(&r1), rel(&r2), rel(&starts), rel(&thr), rel(&J), rel(&md), rel(&out),
        rel(&rows);
    if (bl != bl_stack) PyMem_Free(bl), PyMem_Free(bstart);
    return ret;
}

static PyMethodDef methods[] = {
    {"bbl", (PyCFunction)(void (*)(void))bbl, METH_FASTCALL, "BBL radius (see fast.py)"},
    {"pairs", (PyCFunction)(void (*)(void))pairs, METH_FASTCALL, "pair minima and details"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fast", NULL, -1, methods};

PyMODINIT_FUNC PyInit__fast(void) { return PyModule_Create(&module); }
