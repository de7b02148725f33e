/*
 * A wrapper instance's slave object and its C side, shared by ftcfmu's FMI wrappers
 * (ftcfmu_fmi2.c, ftcfmu_fmi3.c): building the slave (make_instance: constructor kwargs, log queue,
 * the hot path's bound methods, the I/O buffer), dropping it (fmi2Reset/fmi3Reset, free), and
 * freeing the instance's strings.
 *
 * Included once by each wrapper after ftcfmu_io.h, with FTCFMU_SET_REAL and FTCFMU_GET_REAL the
 * slave's Real/Float64 setter and getter names, and Comp defining name, resources, visible,
 * categories, n_categories, strings, n_strings, cls, inst, log_queue, m_set_real, m_get_real,
 * m_do_step, h_obj, m_refresh and the I/O fields of ftcfmu_io.h.
 */
#ifndef FTCFMU_INSTANCE_H
#define FTCFMU_INSTANCE_H

static void clear_strings(Comp *c)
{
    for (size_t i = 0; i < c->n_strings; i++) free(c->strings[i]);
    free(c->strings);
    c->strings = NULL;
    c->n_strings = 0;
}

static void drop_instance(Comp *c)
{
    PyObject **objs[] = {&c->inst, &c->log_queue, &c->m_set_real, &c->m_get_real, &c->m_do_step, &c->h_obj,
                         &c->io_keep, &c->m_refresh};
    for (size_t j = 0; j < sizeof objs / sizeof objs[0]; j++)
        if (*objs[j]) { py.Py_DecRef(*objs[j]); *objs[j] = NULL; }
    detach_io(c);
}

static int make_instance(Comp *c)
{
    PyObject *args = py.PyTuple_New(0), *kw = py.PyDict_New();
    PyObject *v = NULL;
    int rc = -1;
    drop_instance(c);
    if (!args || !kw) goto out;
    if (!(v = py.PyUnicode_FromString(c->name)) || py.PyDict_SetItemString(kw, "instance_name", v)) goto out;
    py.Py_DecRef(v);
    if (!(v = py.PyUnicode_FromString(c->resources)) || py.PyDict_SetItemString(kw, "resources", v)) goto out;
    py.Py_DecRef(v);
    /* pythonfmu's wrappers pass an opaque logger pointer; the Python side does not use it */
    if (!(v = py.PyLong_FromUnsignedLong((unsigned long)(size_t)c)) || py.PyDict_SetItemString(kw, "logger", v)) goto out;
    py.Py_DecRef(v);
    if (!(v = py.PyBool_FromLong(c->visible)) || py.PyDict_SetItemString(kw, "visible", v)) goto out;
    py.Py_DecRef(v);
    v = NULL;
    if (!(c->inst = py.PyObject_Call(c->cls, args, kw))) goto out;
    PyObject *getq = py.PyObject_GetAttrString(c->inst, "_get_log_queue");
    c->log_queue = getq ? py.PyObject_CallObject(getq, NULL) : NULL;
    if (getq) py.Py_DecRef(getq);
    if (!c->log_queue) goto out;
    /* bound methods of the hot path, looked up once */
    if (!(c->m_set_real = py.PyObject_GetAttrString(c->inst, FTCFMU_SET_REAL))) goto out;
    if (!(c->m_get_real = py.PyObject_GetAttrString(c->inst, FTCFMU_GET_REAL))) goto out;
    if (attach_io(c) != 0) goto out;
    /* with the buffer, one Python call per step: the step and the refreshed outputs */
    if (!(c->m_do_step = py.PyObject_GetAttrString(c->inst, c->io_buf ? "_ftcfmu_step" : "do_step"))) goto out;
    if (c->io_buf && !(c->m_refresh = py.PyObject_GetAttrString(c->inst, "_ftcfmu_refresh"))) goto out;
    rc = 0;
out:
    if (v) py.Py_DecRef(v);
    if (args) py.Py_DecRef(args);
    if (kw) py.Py_DecRef(kw);
    return rc;
}

static void free_comp(Comp *c)
{
    for (size_t i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    clear_strings(c);
    free(c->name);
    free(c->resources);
    free(c);
}

#endif
