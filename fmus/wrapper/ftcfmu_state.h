/*
 * The FMU state of ftcfmu's FMI wrappers: a State box around the pythonfmu slave's state
 * object (the box is kept on update), its bytes through the class's _fmu_state_to_bytes
 * and _fmu_state_from_bytes.  One owner for both FMI versions (fmi2FMUstate and
 * fmi3FMUState are both void *).
 *
 * Included once by each wrapper after ftcfmu_slave.h and after it defines
 * - FTCFMU_CALL(c, method, arg, result): call_method with one argument (or NULL) and
 *   the result (or NULL), the wrapper's status;
 * - FTCFMU_SET_STATE_NAME, the name of its set-state call (for the NULL-state message).
 */
#ifndef FTCFMU_STATE_H
#define FTCFMU_STATE_H

typedef struct {
    PyObject *obj; /* the pythonfmu state object */
} State;

/* Put the state object r (a new reference, taken) in *state's box, made on first use. */
static void box_state(void **state, PyObject *r)
{
    State *s = *state;
    if (s) {
        if (s->obj) py.Py_DecRef(s->obj);
    } else {
        s = calloc(1, sizeof *s);
        *state = s;
    }
    s->obj = r;
}

static FTCFMU_STATUS get_state(Comp *c, void **state)
{
    PyObject *r;
    if (FTCFMU_CALL(c, "_get_fmu_state", NULL, &r) != FTCFMU_OK) return FTCFMU_ERROR;
    box_state(state, r);
    return FTCFMU_OK;
}

static FTCFMU_STATUS set_state(Comp *c, void *state)
{
    State *s = state;
    if (!s || !s->obj) {
        log_msg(c, FTCFMU_ERROR, "logStatusError", "%s: " FTCFMU_SET_STATE_NAME " with a NULL state", c->name);
        return FTCFMU_ERROR;
    }
    py.Py_IncRef(s->obj);
    return FTCFMU_CALL(c, "_set_fmu_state", s->obj, NULL);
}

static FTCFMU_STATUS free_state(Comp *c, void **state)
{
    (void)c;
    State *s = state ? *state : NULL;
    if (s) {
        if (s->obj) py.Py_DecRef(s->obj);
        free(s);
        *state = NULL;
    }
    return FTCFMU_OK;
}

/* bytes of the state (new ref) via the class's _fmu_state_to_bytes */
static PyObject *state_bytes(Comp *c, void *state)
{
    State *s = state;
    PyObject *f = py.PyObject_GetAttrString(c->cls, "_fmu_state_to_bytes");
    PyObject *b = f && s && s->obj ? py.PyObject_CallFunctionObjArgs(f, s->obj, NULL) : NULL;
    if (f) py.Py_DecRef(f);
    return b;
}

static FTCFMU_STATUS state_size(Comp *c, void *state, size_t *size)
{
    PyObject *b = state_bytes(c, state);
    char *p;
    Py_ssize_t n;
    if (!b || py.PyBytes_AsStringAndSize(b, &p, &n) != 0) {
        if (b) py.Py_DecRef(b);
        return py_fail(c, "_fmu_state_to_bytes");
    }
    *size = (size_t)n;
    py.Py_DecRef(b);
    return FTCFMU_OK;
}

static FTCFMU_STATUS serialize(Comp *c, void *state, void *out, size_t size)
{
    PyObject *b = state_bytes(c, state);
    char *p;
    Py_ssize_t n;
    if (!b || py.PyBytes_AsStringAndSize(b, &p, &n) != 0) {
        if (b) py.Py_DecRef(b);
        return py_fail(c, "_fmu_state_to_bytes");
    }
    if ((size_t)n > size) {
        py.Py_DecRef(b);
        log_msg(c, FTCFMU_ERROR, "logStatusError", "%s: serialized state needs %zd bytes, buffer has %zu",
                c->name, n, size);
        return FTCFMU_ERROR;
    }
    memcpy(out, p, (size_t)n);
    py.Py_DecRef(b);
    return FTCFMU_OK;
}

static FTCFMU_STATUS deserialize(Comp *c, const void *in, size_t size, void **state)
{
    PyObject *f = py.PyObject_GetAttrString(c->cls, "_fmu_state_from_bytes");
    PyObject *b = py.PyBytes_FromStringAndSize((const char *)in, (Py_ssize_t)size);
    PyObject *r = f && b ? py.PyObject_CallFunctionObjArgs(f, b, NULL) : NULL;
    if (f) py.Py_DecRef(f);
    if (b) py.Py_DecRef(b);
    if (!r) return py_fail(c, "_fmu_state_from_bytes");
    box_state(state, r);
    return FTCFMU_OK;
}

#endif /* FTCFMU_STATE_H */
