/* The time a piece of G-code's XY moves take at their feed rates: the compiled half of
 * engine.prusa.moves_seconds (optional: prusa reads the same lines with regular expressions and
 * numpy where this module was not built, at about a tenth of the speed, which made a 58 MB file
 * without M73 lines read at 5x a line copy).
 *
 *   seconds(data) -> float, or None   data: bytes-like; None where a number does not read
 *
 * The lines read, as prusa._MOVE's: after a newline, "G0 " or "G1 " then either "X<n> Y<n>" and
 * the rest of the line (its last " F<n>" before a comment is the feed) or "F<n>" (a bare feed);
 * <n> is [-]?[0-9.]+ (the sign only before X and Y). A move is timed by the feed it ends with;
 * moves before the first position and feed, and at a feed of 0, are left out.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

/* The run of [0-9.] at s[*i] (after an optional '-' if `sign`) as a number; -1 in *ok if the run
 * is empty, 0 if it does not read as one (no digit, or two points), 1 if it does. */
static double number(const char *s, Py_ssize_t n, Py_ssize_t *i, int sign, int *ok) {
    Py_ssize_t p = *i;
    int negative = 0, points = 0, digits = 0;
    double whole = 0.0, part = 0.0, scale = 1.0;
    if (sign && p < n && s[p] == '-') {
        negative = 1;
        p++;
    }
    Py_ssize_t start = p;
    for (; p < n && ((s[p] >= '0' && s[p] <= '9') || s[p] == '.'); p++) {
        if (s[p] == '.') {
            points++;
        } else {
            digits++;
            if (points) {
                scale *= 0.1;
                part += (s[p] - '0') * scale;
            } else {
                whole = whole * 10.0 + (s[p] - '0');
            }
        }
    }
    *i = p;
    *ok = p == start ? -1 : (digits > 0 && points <= 1);
    return negative ? -(whole + part) : whole + part;
}

static PyObject *py_seconds(PyObject *self, PyObject *args) {
    Py_buffer buf;
    if (!PyArg_ParseTuple(args, "y*", &buf)) return NULL;
    const char *s = buf.buf;
    Py_ssize_t n = buf.len;
    double took = 0.0, x = NAN, y = NAN, feed = NAN;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i + 4 < n && !bad; i++) {
        if (s[i] != '\n' || s[i + 1] != 'G' || (s[i + 2] != '0' && s[i + 2] != '1') || s[i + 3] != ' ') continue;
        Py_ssize_t p = i + 4;
        int ok;
        if (s[p] == 'F') {
            p++;
            double f = number(s, n, &p, 0, &ok);
            if (ok == 0) bad = 1;
            else if (ok > 0) feed = f;
            i = p - 1;
            continue;
        }
        if (s[p] != 'X') continue;
        p++;
        double nx = number(s, n, &p, 1, &ok);
        if (ok < 0 || p + 1 >= n || s[p] != ' ' || s[p + 1] != 'Y') continue;  /* not such a line */
        int x_ok = ok;
        p += 2;
        double ny = number(s, n, &p, 1, &ok);
        if (ok < 0) continue;
        if (!x_ok || !ok) {
            bad = 1;
            break;
        }
        /* the rest of the line: its last " F<n>" before a comment */
        Py_ssize_t end = p;
        while (end < n && s[end] != '\n' && s[end] != '\r') end++;
        Py_ssize_t stop = p;
        while (stop < end && s[stop] != ';') stop++;
        for (Py_ssize_t q = stop - 2; q >= p; q--) {
            if (s[q] != ' ' || s[q + 1] != 'F') continue;
            Py_ssize_t r = q + 2;
            double f = number(s, stop, &r, 0, &ok);
            if (ok < 0) continue;  /* " F" without a number: an earlier one may have one */
            if (ok == 0) bad = 1;
            else feed = f;
            break;
        }
        if (bad) break;
        double each = hypot(nx - x, ny - y) / feed * 60.0;
        if (isfinite(each) && feed > 0) took += each;
        x = nx;
        y = ny;
        i = end - 1;
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&buf);
    if (bad) Py_RETURN_NONE;
    return PyFloat_FromDouble(took);
}

static PyMethodDef methods[] = {
    {"seconds", py_seconds, METH_VARARGS,
     "seconds(data: bytes-like) -> float or None: the XY moves' time at their feed rates, s"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_moves", "The time of G-code's XY moves at their feeds.",
                                    -1, methods};

PyMODINIT_FUNC PyInit__moves(void) { return PyModule_Create(&module); }
