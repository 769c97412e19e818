/* Straight lines through a lattice of free and blocked nodes: which of them stay in free space.
 *
 * The compiled half of geometry.erase's straight-stick test (optional: erase falls back to numpy
 * where this module was not built). Each line is sampled where numpy samples it (the same steps,
 * the same rounding to the nearest node), so both say the same; here a line stops at its first
 * blocked sample (numpy samples every line whole, in arrays of lines x steps x 3 doubles), and
 * without the interpreter lock.
 *
 *   open_lines(free, shape, lo, h, entries, targets, steps, out) -> None
 *     free: uint8 (nx, ny, nz), C order, nonzero where free; shape (nx, ny, nz); lo (3,) the first
 *     node, mm; h the spacing, mm; entries (e, 3) and targets (t, 3) float64, mm; steps: samples
 *     per line, both ends included; out: uint8 (t, e), 1 where the line from entry j to target i
 *     has every sample's nearest node (clipped into the lattice) free.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

static Py_ssize_t node(double x, double lo, double h, Py_ssize_t n) {
    double i = nearbyint((x - lo) / h); /* half to even, as numpy's rint */
    if (!(i > 0.0)) return 0;           /* (NaN too) */
    if (i > (double)(n - 1)) return n - 1;
    return (Py_ssize_t)i;
}

static PyObject *open_lines(PyObject *self, PyObject *args) {
    Py_buffer freeb, entb, tarb, outb;
    Py_ssize_t nx, ny, nz, steps;
    double lo[3], h;
    if (!PyArg_ParseTuple(args, "y*(nnn)(ddd)dy*y*nw*", &freeb, &nx, &ny, &nz, &lo[0], &lo[1], &lo[2], &h, &entb,
                          &tarb, &steps, &outb))
        return NULL;
    Py_ssize_t ne = entb.len / (Py_ssize_t)(3 * sizeof(double)), nt = tarb.len / (Py_ssize_t)(3 * sizeof(double));
    const char *err = NULL;
    if (nx <= 0 || ny <= 0 || nz <= 0 || freeb.len != nx * ny * nz) err = "free does not match its shape";
    else if (entb.len % (Py_ssize_t)(3 * sizeof(double)) || tarb.len % (Py_ssize_t)(3 * sizeof(double)))
        err = "entries and targets must be (k, 3) float64";
    else if (outb.len != nt * ne) err = "out must be (targets, entries) uint8";
    else if (steps < 2) err = "a line needs two samples at least";
    else if (!(h > 0.0)) err = "the spacing must be positive";
    if (err) {
        PyBuffer_Release(&freeb);
        PyBuffer_Release(&entb);
        PyBuffer_Release(&tarb);
        PyBuffer_Release(&outb);
        PyErr_SetString(PyExc_ValueError, err);
        return NULL;
    }
    const uint8_t *free_ = (const uint8_t *)freeb.buf;
    const double *ent = (const double *)entb.buf, *tar = (const double *)tarb.buf;
    uint8_t *out = (uint8_t *)outb.buf;
    Py_BEGIN_ALLOW_THREADS
    /* numpy's linspace(0, 1, steps): i * (1 / (steps - 1)), the last exactly 1 */
    double step = 1.0 / (double)(steps - 1);
    for (Py_ssize_t i = 0; i < nt; i++) {
        const double *b = tar + 3 * i;
        for (Py_ssize_t j = 0; j < ne; j++) {
            const double *a = ent + 3 * j;
            double seg[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
            uint8_t open = 1;
            for (Py_ssize_t k = 0; k < steps && open; k++) {
                double t = k == steps - 1 ? 1.0 : (double)k * step;
                /* (a + seg * t, as numpy adds the product: no fused multiply-add, see setup.py) */
                Py_ssize_t x = node(a[0] + seg[0] * t, lo[0], h, nx), y = node(a[1] + seg[1] * t, lo[1], h, ny),
                           z = node(a[2] + seg[2] * t, lo[2], h, nz);
                open = free_[(x * ny + y) * nz + z] != 0;
            }
            out[i * ne + j] = open;
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&freeb);
    PyBuffer_Release(&entb);
    PyBuffer_Release(&tarb);
    PyBuffer_Release(&outb);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"open_lines", open_lines, METH_VARARGS, "Which straight lines keep to a lattice's free nodes."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lattice",
                                    "Straight lines through a lattice of free nodes.", -1, methods};

PyMODINIT_FUNC PyInit__lattice(void) { return PyModule_Create(&module); }
