/*
 * The slave's I/O buffer, shared by ftcfmu's FMI wrappers (ftcfmu_fmi2.c, ftcfmu_fmi3.c): the hot
 * path described in ftcfmu_fmi2.c's header.  Attaching the buffer of an FtcSlave
 * (FtcSlave._ftcfmu_io), the stale flag after any call other than the hot path, and Real/Float64
 * inputs and outputs copied to and from the buffer in C.
 *
 * Included once by each wrapper after ftcfmu_slave.h and after it defines Comp with the fields
 * inst, name, io_buf, io_size, io_flags, io_index, io_kind, io_n, io_keep, m_refresh (value
 * references are 32-bit unsigned in both FMI versions).
 */
#ifndef FTCFMU_IO_H
#define FTCFMU_IO_H
enum { IO_NONE, IO_INPUT, IO_OUTPUT, IO_FEEDTHROUGH }; /* = FtcSlave._IO_* */
enum { FRESH, STALE_INPUTS, STALE_ALL };                /* = slave._flags[0] */

/* Take the slave's I/O buffer if it offers one (FtcSlave._ftcfmu_io); GIL held.
 * 0 (with or without a buffer) or -1 (exception pending). */
static int attach_io(Comp *c)
{
    PyObject *f = py.PyObject_GetAttrString(c->inst, "_ftcfmu_io");
    if (!f) { py.PyErr_Clear(); return 0; } /* not an FtcSlave: the Python protocol only */
    PyObject *r = py.PyObject_CallObject(f, NULL);
    py.Py_DecRef(f);
    if (!r) return -1;
    if (r == py.None) { py.Py_DecRef(r); return 0; }
    PyObject *it[5] = {NULL};
    int rc = -1;
    if (py.PySequence_Size(r) != 5) {
        py.PyErr_Clear();
        log_msg(c, FTCFMU_ERROR, "logStatusError", "%s: _ftcfmu_io must return 5 items", c->name);
        goto out;
    }
    for (Py_ssize_t i = 0; i < 5; i++)
        if (!(it[i] = py.PySequence_GetItem(r, i))) goto out;
    char *table;
    Py_ssize_t len;
    double *buf = py.PyLong_AsVoidPtr(it[0]);
    long size = py.PyLong_AsLong(it[1]);
    int *flags = py.PyLong_AsVoidPtr(it[2]);
    if (py.PyErr_Occurred() || py.PyBytes_AsStringAndSize(it[3], &table, &len) != 0) goto out;
    size_t rows = (size_t)len / (3 * sizeof(int32_t)), n = 0;
    const int32_t *t = (const int32_t *)table;
    for (size_t i = 0; i < rows; i++)
        if (t[3 * i] >= 0 && (size_t)t[3 * i] + 1 > n) n = (size_t)t[3 * i] + 1;
    c->io_index = malloc((n ? n : 1) * sizeof *c->io_index);
    c->io_kind = calloc(n ? n : 1, 1);
    for (size_t i = 0; i < n; i++) c->io_index[i] = -1;
    for (size_t i = 0; i < rows; i++) {
        int32_t vr = t[3 * i], idx = t[3 * i + 1], kind = t[3 * i + 2];
        if (vr < 0 || idx < 0 || idx >= size || kind <= IO_NONE || kind > IO_FEEDTHROUGH) continue;
        c->io_index[vr] = idx;
        c->io_kind[vr] = (unsigned char)kind;
    }
    c->io_n = n;
    c->io_buf = buf;
    c->io_size = (size_t)size;
    c->io_flags = flags;
    c->io_keep = it[4];
    it[4] = NULL;
    rc = 0;
out:
    for (int i = 0; i < 5; i++)
        if (it[i]) py.Py_DecRef(it[i]);
    py.Py_DecRef(r);
    return rc;
}

/* Forget the I/O buffer (the keep-alive reference is dropped with the instance's other objects). */
static void detach_io(Comp *c)
{
    free(c->io_index);
    free(c->io_kind);
    c->io_index = NULL;
    c->io_kind = NULL;
    c->io_buf = NULL;
    c->io_flags = NULL;
    c->io_n = c->io_size = 0;
}

/* Every output stale: after any call into the slave other than the hot path, and after a failed
 * step (also when the slave's _ftcfmu_step could not mark it itself, e.g. a KeyboardInterrupt). */
static void mark_stale(Comp *c)
{
    if (c->io_flags) *c->io_flags = STALE_ALL;
}

/* The I/O buffer's kind of vr (IO_NONE: not in it). */
static inline int io_kind(const Comp *c, unsigned int vr)
{
    return vr < c->io_n ? c->io_kind[vr] : IO_NONE;
}

/* A setter of Real/Float64 inputs only: straight into the buffer, no Python, no GIL. 1 if done. */
static int fast_set(Comp *c, const unsigned int vr[], size_t n, const double v[])
{
    if (!c->io_buf) return 0;
    for (size_t i = 0; i < n; i++)
        if (io_kind(c, vr[i]) != IO_INPUT) return 0;
    for (size_t i = 0; i < n; i++) c->io_buf[c->io_index[vr[i]]] = v[i];
    if (*c->io_flags == FRESH) *c->io_flags = STALE_INPUTS;
    return 1;
}

/* A getter of buffered inputs/outputs: from the buffer, with one Python call to refresh
 * the outputs first only if the read includes a stale one. -1 if not for the buffer. */
static int fast_get(Comp *c, const unsigned int vr[], size_t n, double v[])
{
    int refresh = 0;
    if (!c->io_buf) return -1;
    for (size_t i = 0; i < n; i++) {
        int k = io_kind(c, vr[i]);
        if (k == IO_NONE) return -1;
        refresh |= (k == IO_FEEDTHROUGH && *c->io_flags != FRESH) || (k == IO_OUTPUT && *c->io_flags == STALE_ALL);
    }
    if (refresh) {
        PyGILState_STATE g = py.PyGILState_Ensure();
        PyObject *r = py.PyObject_CallObject(c->m_refresh, NULL);
        FTCFMU_STATUS st = r ? FTCFMU_OK : py_fail(c, "refresh_outputs");
        if (r) {
            py.Py_DecRef(r);
            drain_log(c);
        }
        py.PyGILState_Release(g);
        if (st != FTCFMU_OK) return st;
    }
    for (size_t i = 0; i < n; i++) v[i] = c->io_buf[c->io_index[vr[i]]];
    return FTCFMU_OK;
}

#endif /* FTCFMU_IO_H */
