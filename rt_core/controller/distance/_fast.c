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

static long cull_cores(const double *p, const double *q, double R, Buf *cores, Buf *counts,
                       Buf *radii, Buf *owner, Buf *out);

/* bbl(oMi (nj, 12), seg_joint (S,) int64, verts (S*K, 3), vrad (S*K,), K, bbl_joint, bbl_local
 * (4, 4), h, out_H (4, 4), out_ends (2, 3)[, extra, cores, counts, radii, owner, out]) -> radius,
 * or with the six cull arguments (radius, the number of obstacles within radius + extra:
 * ``cull``'s test in the same call) */
static PyObject *bbl(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 10 && nargs != 16) {
        PyErr_SetString(PyExc_TypeError, "bbl takes 10 or 16 arguments");
        return NULL;
    }
    Buf cores = {0}, counts = {0}, radii = {0}, owner = {0}, cout = {0};
    double extra = 0.0;
    if (nargs == 16) {
        extra = PyFloat_AsDouble(args[10]);
        if (PyErr_Occurred()) return NULL;
        if (get(args[11], &cores, 0, 2, "cores") || get(args[12], &counts, 0, 1, "counts") ||
            get(args[13], &radii, 0, 1, "radii") || get(args[14], &owner, 0, 1, "owner") ||
            get(args[15], &cout, 1, 1, "out")) {
            rel(&cores), rel(&counts), rel(&radii), rel(&owner), rel(&cout);
            return NULL;
        }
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
        if (nargs == 16) {
            double p[3], q[3];
            for (int i = 0; i < 3; i++) p[i] = AT2(ends, 0, i), q[i] = AT2(ends, 1, i);
            long n = cull_cores(p, q, rmax + extra, &cores, &counts, &radii, &owner, &cout);
            ret = Py_BuildValue("(dl)", rmax, n);
        } else {
            ret = PyFloat_FromDouble(rmax);
        }
    }
done:
    rel(&oMi), rel(&sj), rel(&verts), rel(&vrad), rel(&loc), rel(&outH), rel(&ends);
    rel(&cores), rel(&counts), rel(&radii), rel(&owner), rel(&cout);
    return ret;
}

/* pairs(blocks (tuple of (n_b, 10) views: d | n | p1 | p2), radii (T, 3): r1 + r2 | r1 | r2,
 * starts (P + 1,) int64, thr (P,) or None, J (6, nv), mdiff (P, nv), out (P, 12 + nv),
 * rows (P,) int64) -> number of detailed rows, or -1 if a core contact or a non-finite normal
 * needs the numpy path. out row: d | p1 | p2 | n | r1 | r2 | grad; rows not detailed are NaN
 * after d. */
static PyObject *pairs(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "pairs takes 8 arguments");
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
    Buf radii = {0}, starts = {0}, thr = {0}, J = {0}, md = {0}, out = {0}, rows = {0};
    PyObject *ret = NULL;
    int have_thr = args[3] != Py_None;
    Py_ssize_t got = 0;
    bstart[0] = 0;
    for (; got < nb; got++) {
        if (get(PyTuple_GET_ITEM(blocks, got), &bl[got], 0, 2, "block")) goto done;
        bstart[got + 1] = bstart[got] + bl[got].b.shape[0];
    }
    if (get(args[1], &radii, 0, 2, "radii") || get(args[2], &starts, 0, 1, "starts") ||
        (have_thr && get(args[3], &thr, 0, 1, "thr")) || get(args[4], &J, 0, 2, "J") ||
        get(args[5], &md, 0, 2, "mdiff") || get(args[6], &out, 1, 2, "out") ||
        get(args[7], &rows, 1, 1, "rows"))
        goto done;
    {
        Py_ssize_t P = starts.b.shape[0] - 1, nv = J.b.shape[1], T = bstart[nb];
        if (radii.b.shape[0] != T || radii.b.shape[1] != 3 || out.b.shape[0] != P || out.b.shape[1] != 12 + nv ||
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
                if (!(d + AT2(radii, t, 0) > CORE_CONTACT_EPS)) { /* intersecting cores, NaN */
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
            o[10] = AT2(radii, best, 1);
            o[11] = AT2(radii, best, 2);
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
    rel(&radii), rel(&starts), rel(&thr), rel(&J), rel(&md), rel(&out), rel(&rows);
    if (bl != bl_stack) PyMem_Free(bl), PyMem_Free(bstart);
    return ret;
}


/* --- exact distances of the BBL axis segment to SSV cores (the broadphase's direct test) --- */

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static void sub3(const double *a, const double *b, double *o) {
    o[0] = a[0] - b[0], o[1] = a[1] - b[1], o[2] = a[2] - b[2];
}
static double clamp01(double x) { return x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x); }

/* squared distance of point p to segment ab */
static double d2_point_segment(const double *p, const double *a, const double *b) {
    double ab[3], ap[3], c[3];
    sub3(b, a, ab), sub3(p, a, ap);
    double L = dot3(ab, ab), t = L > 0.0 ? clamp01(dot3(ap, ab) / L) : 0.0;
    for (int i = 0; i < 3; i++) c[i] = ap[i] - t * ab[i];
    return dot3(c, c);
}

/* squared distance of segments p1q1 and p2q2 (Ericson, Real-Time Collision Detection 5.1.9) */
static double d2_segment_segment(const double *p1, const double *q1, const double *p2,
                                 const double *q2) {
    double d1[3], d2[3], r[3];
    sub3(q1, p1, d1), sub3(q2, p2, d2), sub3(p1, p2, r);
    double a = dot3(d1, d1), e = dot3(d2, d2), f = dot3(d2, r), s, t;
    const double eps = 1e-300;
    if (a <= eps && e <= eps) return dot3(r, r);
    if (a <= eps) {
        s = 0.0, t = clamp01(f / e);
    } else {
        double c = dot3(d1, r);
        if (e <= eps) {
            t = 0.0, s = clamp01(-c / a);
        } else {
            double b = dot3(d1, d2), den = a * e - b * b;
            s = den > 0.0 ? clamp01((b * f - c * e) / den) : 0.0;
            t = (b * s + f) / e;
            if (t < 0.0) t = 0.0, s = clamp01(-c / a);
            else if (t > 1.0) t = 1.0, s = clamp01((b - c) / a);
        }
    }
    double w[3];
    for (int i = 0; i < 3; i++) w[i] = (p1[i] + d1[i] * s) - (p2[i] + d2[i] * t);
    return dot3(w, w);
}

/* squared distance of point p to triangle abc (Ericson 5.1.5) */
static double d2_point_triangle(const double *p, const double *a, const double *b,
                                const double *c) {
    double ab[3], ac[3], ap[3], bp[3], cp[3], q[3];
    sub3(b, a, ab), sub3(c, a, ac), sub3(p, a, ap);
    double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0.0 && d2 <= 0.0) return dot3(ap, ap);
    sub3(p, b, bp);
    double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0.0 && d4 <= d3) return dot3(bp, bp);
    double vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) return d2_point_segment(p, a, b);
    sub3(p, c, cp);
    double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0.0 && d5 <= d6) return dot3(cp, cp);
    double vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) return d2_point_segment(p, a, c);
    double va = d3 * d6 - d5 * d4;
    if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) return d2_point_segment(p, b, c);
    double den = va + vb + vc;
    if (!(den > 0.0)) { /* degenerate triangle: its edges */
        double x = d2_point_segment(p, a, b), y = d2_point_segment(p, b, c),
               z = d2_point_segment(p, a, c);
        return x < y ? (x < z ? x : z) : (y < z ? y : z);
    }
    double v = vb / den, w = vc / den;
    for (int i = 0; i < 3; i++) q[i] = a[i] + ab[i] * v + ac[i] * w - p[i];
    return dot3(q, q);
}

/* does segment pq cross triangle abc (its interior or boundary)? */
static int segment_crosses_triangle(const double *p, const double *q, const double *a,
                                    const double *b, const double *c) {
    double ab[3], ac[3], n[3], ap[3], qp[3];
    sub3(b, a, ab), sub3(c, a, ac);
    n[0] = ab[1] * ac[2] - ab[2] * ac[1];
    n[1] = ab[2] * ac[0] - ab[0] * ac[2];
    n[2] = ab[0] * ac[1] - ab[1] * ac[0];
    sub3(p, a, ap), sub3(q, a, qp);
    double sp = dot3(n, ap), sq = dot3(n, qp);
    if ((sp > 0.0 && sq > 0.0) || (sp < 0.0 && sq < 0.0) || sp == sq) return 0;
    double t = sp / (sp - sq), x[3];
    for (int i = 0; i < 3; i++) x[i] = p[i] + t * (q[i] - p[i]);
    return d2_point_triangle(x, a, b, c) <= 0.0;
}

/* distance of segment pq to a core of k = 1, 2, 3 points v (k x 3) */
static double segment_core_distance(const double *p, const double *q, const double *v, int k) {
    if (k == 1) return sqrt(d2_point_segment(v, p, q));
    if (k == 2) return sqrt(d2_segment_segment(p, q, v, v + 3));
    const double *a = v, *b = v + 3, *c = v + 6;
    if (segment_crosses_triangle(p, q, a, b, c)) return 0.0;
    double m = d2_point_triangle(p, a, b, c), x;
    if ((x = d2_point_triangle(q, a, b, c)) < m) m = x;
    if ((x = d2_segment_segment(p, q, a, b)) < m) m = x;
    if ((x = d2_segment_segment(p, q, b, c)) < m) m = x;
    if ((x = d2_segment_segment(p, q, c, a)) < m) m = x;
    return sqrt(m);
}

static long cull_cores(const double *p, const double *q, double R, Buf *cores, Buf *counts,
                       Buf *radii, Buf *owner, Buf *out) {
    double v[9];
    Py_ssize_t N = cores->b.shape[0];
    long n = 0;
    long long last = -1;
    for (Py_ssize_t k = 0; k < N; k++) {
        long long o = IAT1(*owner, k);
        if (o == last) continue; /* this obstacle is in already */
        int cnt = (int)IAT1(*counts, k);
        for (int i = 0; i < 3 * cnt; i++) v[i] = AT2(*cores, k, i);
        if (segment_core_distance(p, q, v, cnt) - AT1(*radii, k) < R) {
            IAT1(*out, n) = o;
            n++;
            last = o;
        }
    }
    return n;
}

/* cull(ends (2, 3), radius, cores (N, 9), counts (N,) int64, radii (N,), owner (N,) int64,
 * out (n_obstacles,) int64) -> the number of obstacles with a core closer to the axis segment
 * than radius + its radius; their indices (owner's values, ascending as given) into out. Shapes
 * of one obstacle are consecutive. */
static PyObject *cull(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "cull takes 7 arguments");
        return NULL;
    }
    Buf ends = {0}, cores = {0}, counts = {0}, radii = {0}, owner = {0}, out = {0};
    PyObject *ret = NULL;
    double R = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred()) return NULL;
    if (get(args[0], &ends, 0, 2, "ends") || get(args[2], &cores, 0, 2, "cores") ||
        get(args[3], &counts, 0, 1, "counts") || get(args[4], &radii, 0, 1, "radii") ||
        get(args[5], &owner, 0, 1, "owner") || get(args[6], &out, 1, 1, "out"))
        goto done;
    {
        double p[3], q[3];
        for (int i = 0; i < 3; i++) p[i] = AT2(ends, 0, i), q[i] = AT2(ends, 1, i);
        ret = PyLong_FromLong(cull_cores(p, q, R, &cores, &counts, &radii, &owner, &out));
    }
done:
    rel(&ends), rel(&cores), rel(&counts), rel(&radii), rel(&owner), rel(&out);
    return ret;
}

static PyMethodDef methods[] = {
    {"bbl", (PyCFunction)(void (*)(void))bbl, METH_FASTCALL, "BBL radius (see fast.py)"},
    {"pairs", (PyCFunction)(void (*)(void))pairs, METH_FASTCALL, "pair minima and details"},
    {"cull", (PyCFunction)(void (*)(void))cull, METH_FASTCALL, "BBL vs obstacle cores"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fast", NULL, -1, methods};

PyMODINIT_FUNC PyInit__fast(void) { return PyModule_Create(&module); }
