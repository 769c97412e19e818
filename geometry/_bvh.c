/* Closest points on a triangle mesh for many query points: a bounding volume hierarchy.
 *
 * The compiled half of geometry.sdf (optional: sdf falls back to a KD-tree over surface samples
 * and numpy where this module was not built). Exact, unlike the sample search: every triangle
 * whose box is nearer than the best distance so far is tried, unless its flat disk (see
 * leaf_test) proves it farther. Queries run without the interpreter lock, so sdf's batches use
 * both cores.
 *
 *   build(tris)                                  -> tree   tris: float64 (m, 3, 3), C order
 *   closest(tree, points, q, face, region, dist[, hints])  points (n, 3) float64; out: q (n, 3)
 *                                                           float64, face (n,) int64, region
 *                                                           (n,) int8, dist (n,) float64;
 *                                                           hints (n,) int64: a face near each
 *                                                           point, tried first (-1: none)
 *   to_faces(tree, points, faces, dist)          -> None   the distance of each point to the
 *                                                           nearest of its own candidate faces
 *                                                           (n, c) int64 (-1: none), into dist
 * Region codes as sdf.closest_on_triangles: 0 face; 1, 2, 3 edges AB, BC, CA; 4, 5, 6 corners.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define LEAF 12       /* triangles per leaf, at most 16 (4 bits of a leaf's code); the disk test
                       * makes a leaf's triangles cheap, so fewer, larger leaves (4: 1.14x the time) */
#define BALL 8        /* doubles per triangle in Tree.ball */
#define STACK 128     /* traversal stack: a median split tree of 2^27 triangles is under 27 deep */

/* An inner node holds its two children's boxes (one cache line read gives both distances), in
 * float rounded outward. A child code >= 0 is an inner node; < 0 a leaf: ~(start << 4 | count - 1),
 * its triangles at slots start .. start + count of the leaf-ordered arrays. */
typedef struct {
    float lo[2][3], hi[2][3];
    int32_t child[2];
} Node;

typedef struct {
    int64_t ntri;
    double *tri;      /* (ntri, 9) corners, in leaf order */
    double *ball;     /* (ntri, BALL) per triangle: its centroid, the radius of a ball around that
                       * holding it, a unit normal (or 0) and how far its corners stray from the
                       * plane through the centroid along that normal */
    int32_t *order;   /* the input triangle of each slot */
    int32_t *slot;    /* the slot of each input triangle (order's inverse) */
    Node *nodes;
    int64_t nnodes;
} Tree;

static void tree_free(PyObject *capsule) {
    Tree *t = (Tree *)PyCapsule_GetPointer(capsule, "geometry._bvh.Tree");
    if (!t) return;
    free(t->tri);
    free(t->ball);
    free(t->order);
    free(t->slot);
    free(t->nodes);
    free(t);
}

/* order[lo..hi) rearranged so that the k-th smallest key sits at k, smaller before, larger after */
static void select_kth(int32_t *order, const double *cent, int axis, int64_t lo, int64_t hi, int64_t k) {
    while (hi - lo > 1) {
        double pivot = cent[3 * (int64_t)order[lo + (hi - lo) / 2] + axis];
        int64_t i = lo, j = hi - 1;
        while (i <= j) {
            while (cent[3 * (int64_t)order[i] + axis] < pivot) i++;
            while (cent[3 * (int64_t)order[j] + axis] > pivot) j--;
            if (i <= j) {
                int32_t s = order[i];
                order[i] = order[j];
                order[j] = s;
                i++;
                j--;
            }
        }
        if (k <= j) hi = j + 1;
        else if (k >= i) lo = i;
        else return;
    }
}

static float down(double x) { float f = (float)x; return (double)f > x ? nextafterf(f, -INFINITY) : f; }
static float up(double x) { float f = (float)x; return (double)f < x ? nextafterf(f, INFINITY) : f; }

/* The subtree over slots start .. start + count: its code, and its box in lo, hi. */
static int32_t build_node(Tree *t, const double *tri, const double *cent, int64_t start, int64_t count,
                          double *lo, double *hi) {
    if (count <= LEAF) {
        for (int a = 0; a < 3; a++) {
            lo[a] = INFINITY;
            hi[a] = -INFINITY;
        }
        for (int64_t s = start; s < start + count; s++) {
            const double *tr = tri + 9 * (int64_t)t->order[s];
            for (int v = 0; v < 3; v++)
                for (int a = 0; a < 3; a++) {
                    if (tr[3 * v + a] < lo[a]) lo[a] = tr[3 * v + a];
                    if (tr[3 * v + a] > hi[a]) hi[a] = tr[3 * v + a];
                }
        }
        return ~(int32_t)(start << 4 | (count - 1));
    }
    /* split at the median of the centroids along their longest extent */
    double clo[3] = {INFINITY, INFINITY, INFINITY}, chi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int64_t s = start; s < start + count; s++)
        for (int a = 0; a < 3; a++) {
            double c = cent[3 * (int64_t)t->order[s] + a];
            if (c < clo[a]) clo[a] = c;
            if (c > chi[a]) chi[a] = c;
        }
    int axis = 0;
    for (int a = 1; a < 3; a++)
        if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
    int64_t half = count / 2;
    select_kth(t->order, cent, axis, start, start + count, start + half);
    int32_t id = (int32_t)t->nnodes++;
    double blo[2][3], bhi[2][3];
    int32_t left = build_node(t, tri, cent, start, half, blo[0], bhi[0]);
    int32_t right = build_node(t, tri, cent, start + half, count - half, blo[1], bhi[1]);
    Node *n = &t->nodes[id];  /* (the node array is allocated once) */
    n->child[0] = left;
    n->child[1] = right;
    for (int c = 0; c < 2; c++)
        for (int a = 0; a < 3; a++) {
            n->lo[c][a] = down(blo[c][a]);
            n->hi[c][a] = up(bhi[c][a]);
        }
    for (int a = 0; a < 3; a++) {
        lo[a] = blo[0][a] < blo[1][a] ? blo[0][a] : blo[1][a];
        hi[a] = bhi[0][a] > bhi[1][a] ? bhi[0][a] : bhi[1][a];
    }
    return id;
}

static double box_distance2(const float *lo, const float *hi, const double *p) {
    double d2 = 0.0;
    for (int a = 0; a < 3; a++) {
        double e = 0.0;
        if (p[a] < lo[a]) e = lo[a] - p[a];
        else if (p[a] > hi[a]) e = p[a] - hi[a];
        d2 += e * e;
    }
    return d2;
}

static inline double dot(const double *u, const double *v) { return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]; }

/* closest point on segment a + t (b - a) to p: t in [0, 1] */
static double segment_t(const double *p, const double *a, const double *b) {
    double ab[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, ap[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    double len2 = dot(ab, ab);
    if (!(len2 > 0.0)) return 0.0;
    double t = dot(ap, ab) / len2;
    return t < 0.0 ? 0.0 : t > 1.0 ? 1.0 : t;
}

/* Ericson's closest point on triangle (a, b, c) to p, into q; returns the region code */
static int closest_on_triangle(const double *p, const double *tr, double *q) {
    const double *a = tr, *b = tr + 3, *c = tr + 6;
    double ab[3], ac[3], ap[3], bp[3], cp[3];
    for (int k = 0; k < 3; k++) {
        ab[k] = b[k] - a[k];
        ac[k] = c[k] - a[k];
        ap[k] = p[k] - a[k];
        bp[k] = p[k] - b[k];
        cp[k] = p[k] - c[k];
    }
    double d1 = dot(ab, ap), d2 = dot(ac, ap);
    if (d1 <= 0.0 && d2 <= 0.0) { memcpy(q, a, 3 * sizeof(double)); return 4; }
    double d3 = dot(ab, bp), d4 = dot(ac, bp);
    if (d3 >= 0.0 && d4 <= d3) { memcpy(q, b, 3 * sizeof(double)); return 5; }
    double d5 = dot(ab, cp), d6 = dot(ac, cp);
    if (d6 >= 0.0 && d5 <= d6) { memcpy(q, c, 3 * sizeof(double)); return 6; }
    double vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
        double v = d1 / (d1 - d3);
        for (int k = 0; k < 3; k++) q[k] = a[k] + v * ab[k];
        return 1;
    }
    double vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
        double w = d2 / (d2 - d6);
        for (int k = 0; k < 3; k++) q[k] = a[k] + w * ac[k];
        return 3;
    }
    double va = d3 * d6 - d5 * d4;
    if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
        double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        for (int k = 0; k < 3; k++) q[k] = b[k] + w * (c[k] - b[k]);
        return 2;
    }
    double sum = va + vb + vc;
    if (!(fabs(sum) > 0.0) || !isfinite(sum)) {
        /* a degenerate (flat) triangle: the nearest of its edges */
        const double *ends[3][2] = {{a, b}, {b, c}, {c, a}};
        double best = INFINITY;
        int region = 1;
        for (int e = 0; e < 3; e++) {
            double t = segment_t(p, ends[e][0], ends[e][1]), x[3], d = 0.0;
            for (int k = 0; k < 3; k++) {
                x[k] = ends[e][0][k] + t * (ends[e][1][k] - ends[e][0][k]);
                d += (p[k] - x[k]) * (p[k] - x[k]);
            }
            if (d < best) {
                best = d;
                memcpy(q, x, sizeof(x));
                region = 1 + e;
            }
        }
        return region;
    }
    double v = vb / sum, w = vc / sum;
    for (int k = 0; k < 3; k++) q[k] = a[k] + v * ab[k] + w * ac[k];
    return 0;
}

static double leaf_test(const Tree *t, int32_t code, const double *p, double best, double *q, int64_t *slot,
                        int8_t *region) {
    int32_t bits = ~code, start = bits >> 4, count = (bits & 15) + 1;
    double cq[3], reach = sqrt(best);
    for (int32_t s = start; s < start + count; s++) {
        /* a triangle whose bounding ball lies beyond the best distance can't be nearer */
        const double *b = t->ball + BALL * (int64_t)s;
        double e[3] = {p[0] - b[0], p[1] - b[1], p[2] - b[2]}, far = reach + b[3];
        double e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
        if (e2 > far * far) continue;
        /* nor one whose flat disk (the ball cut to a slab around the triangle's plane) does: far
         * from a surface the ball passes some fifty triangles, the disk only those beneath p */
        double h = fabs(e[0] * b[4] + e[1] * b[5] + e[2] * b[6]), rho2 = e2 - h * h;
        double across = rho2 > b[3] * b[3] ? sqrt(rho2) - b[3] : 0.0, above = h > b[7] ? h - b[7] : 0.0;
        if ((across * across + above * above) * (1.0 - 1e-9) >= best) continue;
        int r = closest_on_triangle(p, t->tri + 9 * (int64_t)s, cq);
        double d2 = (p[0] - cq[0]) * (p[0] - cq[0]) + (p[1] - cq[1]) * (p[1] - cq[1]) + (p[2] - cq[2]) * (p[2] - cq[2]);
        if (d2 < best) {
            best = d2;
            reach = sqrt(best);
            memcpy(q, cq, sizeof(cq));
            *slot = s;
            *region = (int8_t)r;
        }
    }
    return best;
}

/* The closest point to p. `hint` (a slot, or -1) is tried first: the previous point's triangle,
 * which for points in order (lattice rows, a mesh's vertices) bounds the search at once. */
static void query(const Tree *t, const double *p, int64_t hint, double *q, int64_t *slot, int8_t *region,
                  double *dist) {
    double best = INFINITY;
    *slot = -1;
    *region = 0;
    q[0] = q[1] = q[2] = NAN;
    if (hint >= 0) {
        int r = closest_on_triangle(p, t->tri + 9 * hint, q);
        best = (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) + (p[2] - q[2]) * (p[2] - q[2]);
        *slot = hint;
        *region = (int8_t)r;
    }
    if (t->nnodes == 0) {  /* a single leaf */
        if (t->ntri) best = leaf_test(t, ~(int32_t)(t->ntri - 1), p, best, q, slot, region);
        *dist = sqrt(best);
        return;
    }
    int32_t stack[STACK];
    double stack_d2[STACK];  /* each entry's box distance, found when it was pushed */
    int sp = 0;
    stack[sp] = 0;
    stack_d2[sp++] = 0.0;
    while (sp > 0) {
        sp--;
        if (stack_d2[sp] >= best) continue;
        int32_t code = stack[sp];
        if (code < 0) {
            best = leaf_test(t, code, p, best, q, slot, region);
            continue;
        }
        const Node *n = &t->nodes[code];
        double d0 = box_distance2(n->lo[0], n->hi[0], p), d1 = box_distance2(n->lo[1], n->hi[1], p);
        /* the nearer child on top, so it is searched first and prunes the farther one */
        int near = d1 < d0;
        double dn = near ? d1 : d0, df = near ? d0 : d1;
        if (df < best && sp < STACK) { stack[sp] = n->child[!near]; stack_d2[sp++] = df; }
        if (dn < best && sp < STACK) { stack[sp] = n->child[near]; stack_d2[sp++] = dn; }
    }
    *dist = sqrt(best);
}

static PyObject *py_build(PyObject *self, PyObject *args) {
    Py_buffer tris;
    if (!PyArg_ParseTuple(args, "y*", &tris)) return NULL;
    if (tris.len % (9 * sizeof(double)) != 0) {
        PyBuffer_Release(&tris);
        PyErr_SetString(PyExc_ValueError, "tris must be float64 (m, 3, 3)");
        return NULL;
    }
    int64_t m = tris.len / (9 * sizeof(double));
    if (m >= (1 << 27)) {
        PyBuffer_Release(&tris);
        PyErr_SetString(PyExc_ValueError, "too many triangles");
        return NULL;
    }
    Tree *t = calloc(1, sizeof(Tree));
    double *cent = malloc((m ? m : 1) * 3 * sizeof(double)), *input = malloc((m ? m : 1) * 9 * sizeof(double));
    if (t) {
        t->ntri = m;
        t->tri = malloc((m ? m : 1) * 9 * sizeof(double));
        t->ball = malloc((m ? m : 1) * BALL * sizeof(double));
        t->order = malloc((m ? m : 1) * sizeof(int32_t));
        t->slot = malloc((m ? m : 1) * sizeof(int32_t));
        t->nodes = malloc((m ? m : 1) * sizeof(Node));  /* fewer inner nodes than triangles */
    }
    if (!t || !cent || !input || !t->tri || !t->ball || !t->order || !t->slot || !t->nodes) {
        PyBuffer_Release(&tris);
        free(cent);
        free(input);
        if (t) { free(t->tri); free(t->ball); free(t->order); free(t->slot); free(t->nodes); free(t); }
        return PyErr_NoMemory();
    }
    memcpy(input, tris.buf, m * 9 * sizeof(double));
    PyBuffer_Release(&tris);
    Py_BEGIN_ALLOW_THREADS
    for (int64_t i = 0; i < m; i++) {
        t->order[i] = (int32_t)i;
        for (int a = 0; a < 3; a++) cent[3 * i + a] = (input[9 * i + a] + input[9 * i + 3 + a] + input[9 * i + 6 + a]) / 3.0;
    }
    double lo[3], hi[3];
    if (m > LEAF) build_node(t, input, cent, 0, m, lo, hi);
    /* the triangles in leaf order: a leaf's are read from one run of memory */
    for (int64_t s = 0; s < m; s++) {
        double *tr = t->tri + 9 * s, *b = t->ball + BALL * s;
        t->slot[t->order[s]] = (int32_t)s;
        memcpy(tr, input + 9 * (int64_t)t->order[s], 9 * sizeof(double));
        b[3] = 0.0;
        for (int a = 0; a < 3; a++) b[a] = (tr[a] + tr[3 + a] + tr[6 + a]) / 3.0;
        for (int v = 0; v < 3; v++) {
            double r2 = 0.0;
            for (int a = 0; a < 3; a++) r2 += (tr[3 * v + a] - b[a]) * (tr[3 * v + a] - b[a]);
            if (sqrt(r2) > b[3]) b[3] = sqrt(r2);
        }
        b[3] *= 1.0 + 1e-12;  /* (rounding: the ball must hold its corners) */
        double u[3], v[3], n[3];
        for (int a = 0; a < 3; a++) {
            u[a] = tr[3 + a] - tr[a];
            v[a] = tr[6 + a] - tr[a];
        }
        n[0] = u[1] * v[2] - u[2] * v[1];
        n[1] = u[2] * v[0] - u[0] * v[2];
        n[2] = u[0] * v[1] - u[1] * v[0];
        double len = sqrt(dot(n, n));
        /* any unit normal bounds the triangle soundly with its corners' measured stray (a sliver's
         * may be far off its plane); none (0) leaves the ball */
        for (int a = 0; a < 3; a++) b[4 + a] = len > 0.0 && isfinite(len) ? n[a] / len : 0.0;
        b[7] = 0.0;
        for (int k = 0; k < 3; k++) {
            double off = fabs((tr[3 * k] - b[0]) * b[4] + (tr[3 * k + 1] - b[1]) * b[5] + (tr[3 * k + 2] - b[2]) * b[6]);
            if (off > b[7]) b[7] = off;
        }
        b[7] = b[7] * (1.0 + 1e-9) + 1e-12 * b[3];
    }
    Py_END_ALLOW_THREADS
    free(cent);
    free(input);
    PyObject *capsule = PyCapsule_New(t, "geometry._bvh.Tree", tree_free);
    if (!capsule) { free(t->tri); free(t->ball); free(t->order); free(t->slot); free(t->nodes); free(t); }
    return capsule;
}

static PyObject *py_closest(PyObject *self, PyObject *args) {
    PyObject *capsule;
    Py_buffer pts, q, face, region, dist, hints = {0};
    if (!PyArg_ParseTuple(args, "Oy*w*w*w*w*|y*", &capsule, &pts, &q, &face, &region, &dist, &hints)) return NULL;
    PyObject *result = NULL;
    Tree *t = (Tree *)PyCapsule_GetPointer(capsule, "geometry._bvh.Tree");
    if (!t) goto done;
    Py_ssize_t n = pts.len / (3 * sizeof(double));
    if (pts.len != n * 3 * (Py_ssize_t)sizeof(double) || q.len != pts.len || face.len != n * (Py_ssize_t)sizeof(int64_t)
        || region.len != n || dist.len != n * (Py_ssize_t)sizeof(double)
        || (hints.buf && hints.len != n * (Py_ssize_t)sizeof(int64_t))) {
        PyErr_SetString(PyExc_ValueError, "closest: points (n, 3) float64; q (n, 3) float64, face (n,) int64, "
                                          "region (n,) int8, dist (n,) float64, hints (n,) int64");
        goto done;
    }
    const double *p = pts.buf;
    double *qo = q.buf, *d = dist.buf;
    int64_t *f = face.buf;
    int8_t *r = region.buf;
    Py_BEGIN_ALLOW_THREADS
    int64_t hint = -1;
    const int64_t *given = hints.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        /* the caller's hint for this point (its face found before it moved), else the previous
         * point's: the nearer the first bound, the fewer boxes the search opens */
        if (given && given[i] >= 0 && given[i] < t->ntri) hint = t->slot[given[i]];
        query(t, p + 3 * i, hint, qo + 3 * i, f + i, r + i, d + i);
        hint = f[i];
        if (f[i] >= 0) f[i] = t->order[f[i]];  /* the caller's triangle number */
    }
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&pts);
    PyBuffer_Release(&q);
    PyBuffer_Release(&face);
    PyBuffer_Release(&region);
    PyBuffer_Release(&dist);
    if (hints.buf) PyBuffer_Release(&hints);
    return result;
}

static PyObject *py_to_faces(PyObject *self, PyObject *args) {
    PyObject *capsule;
    Py_buffer pts, faces, dist;
    if (!PyArg_ParseTuple(args, "Oy*y*w*", &capsule, &pts, &faces, &dist)) return NULL;
    PyObject *result = NULL;
    Tree *t = (Tree *)PyCapsule_GetPointer(capsule, "geometry._bvh.Tree");
    if (!t) goto done;
    Py_ssize_t n = pts.len / (3 * sizeof(double));
    Py_ssize_t c = n ? faces.len / (n * (Py_ssize_t)sizeof(int64_t)) : 0;
    if (pts.len != n * 3 * (Py_ssize_t)sizeof(double) || dist.len != n * (Py_ssize_t)sizeof(double)
        || faces.len != n * c * (Py_ssize_t)sizeof(int64_t)) {
        PyErr_SetString(PyExc_ValueError, "to_faces: points (n, 3) float64, faces (n, c) int64, dist (n,) float64");
        goto done;
    }
    const double *p = pts.buf;
    const int64_t *f = faces.buf;
    double *d = dist.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        double best = INFINITY, q[3];
        for (Py_ssize_t k = 0; k < c; k++) {
            int64_t face = f[i * c + k];
            if (face < 0 || face >= t->ntri) continue;  /* no candidate (or not one of this tree's) */
            closest_on_triangle(p + 3 * i, t->tri + 9 * (int64_t)t->slot[face], q);
            double e0 = p[3 * i] - q[0], e1 = p[3 * i + 1] - q[1], e2 = p[3 * i + 2] - q[2];
            double d2 = e0 * e0 + e1 * e1 + e2 * e2;
            if (d2 < best) best = d2;
        }
        d[i] = sqrt(best);
    }
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&pts);
    PyBuffer_Release(&faces);
    PyBuffer_Release(&dist);
    return result;
}

static PyMethodDef methods[] = {
    {"build", py_build, METH_VARARGS, "build(tris: float64 (m, 3, 3)) -> tree"},
    {"closest", py_closest, METH_VARARGS,
     "closest(tree, points (n, 3) f8, q (n, 3) f8, face (n,) i8, region (n,) i1, dist (n,) f8[, hints (n,) i8]): "
     "fills the outputs"},
    {"to_faces", py_to_faces, METH_VARARGS,
     "to_faces(tree, points (n, 3) f8, faces (n, c) i8, dist (n,) f8): each point's distance to its nearest face"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_bvh", "Closest points on a triangle mesh (BVH).", -1,
                                    methods};

PyMODINIT_FUNC PyInit__bvh(void) { return PyModule_Create(&module); }
