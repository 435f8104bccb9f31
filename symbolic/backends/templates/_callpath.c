/* The fast call path of the generated models: a CPython extension with one type, Kernel, that calls one
 * generated C function (int f(const double *a1, ..., const double *p, double *out)) through the vectorcall
 * protocol. It takes exact float64 C-contiguous numpy arrays of the right size (or a float for a size-1
 * argument) and returns a fresh array or float; anything else, and every failed status, goes to the Python
 * fallback of generated/_support.py, which converts, checks and reports. A Kernel holds no mutable state,
 * so one is safe to share between threads. Batches release the GIL and split their rows across threads.
 *
 * Built on first use by generated/_support.py with the interpreter's and numpy's headers; without them the
 * models run through ctypes instead. */

#define PY_SSIZE_T_CLEAN
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <Python.h>
#include <numpy/arrayobject.h>
#include <pthread.h>
#include <stddef.h>
#include <stdint.h>

#define MAX_ARGS 6
#define MAX_THREADS 64

typedef int (*fn0)(const double *, double *);
typedef int (*fn1)(const double *, const double *, double *);
typedef int (*fn2)(const double *, const double *, const double *, double *);
typedef int (*fn3)(const double *, const double *, const double *, const double *, double *);
typedef int (*fn4)(const double *, const double *, const double *, const double *, const double *, double *);
typedef int (*fn5)(const double *, const double *, const double *, const double *, const double *,
                   const double *, double *);
typedef int (*fn6)(const double *, const double *, const double *, const double *, const double *,
                   const double *, const double *, double *);
typedef int (*bfn1)(long, const double *, const double *, double *, int *);
typedef int (*bfn2)(long, const double *, const double *, const double *, double *, int *);
typedef int (*bfn3)(long, const double *, const double *, const double *, const double *, double *, int *);
typedef int (*bfn4)(long, const double *, const double *, const double *, const double *, const double *,
                    double *, int *);
typedef int (*bfn5)(long, const double *, const double *, const double *, const double *, const double *,
                    const double *, double *, int *);
typedef int (*bfn6)(long, const double *, const double *, const double *, const double *, const double *,
                    const double *, const double *, double *, int *);

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    void *fn, *bfn;
    int nargs;                  /* array arguments before p */
    npy_intp sizes[MAX_ARGS];   /* their sizes */
    npy_intp np;                /* parameter vector size */
    int out_ndim;               /* 0: a float */
    npy_intp out_shape[2], out_size;
    PyObject *nominal;          /* the nominal parameter vector (read-only float64) */
    PyObject *fallback;         /* fallback(*args, p=None): conversions, checks and errors in Python */
} Kernel;

/* Call fn with the argument pointers a[0..nargs-1], then p (at a[nargs]) and out. */
static int call_fn(const Kernel *k, const double **a, double *out)
{
    switch (k->nargs) {
    case 0: return ((fn0)k->fn)(a[0], out);
    case 1: return ((fn1)k->fn)(a[0], a[1], out);
    case 2: return ((fn2)k->fn)(a[0], a[1], a[2], out);
    case 3: return ((fn3)k->fn)(a[0], a[1], a[2], a[3], out);
    case 4: return ((fn4)k->fn)(a[0], a[1], a[2], a[3], a[4], out);
    case 5: return ((fn5)k->fn)(a[0], a[1], a[2], a[3], a[4], a[5], out);
    default: return ((fn6)k->fn)(a[0], a[1], a[2], a[3], a[4], a[5], a[6], out);
    }
}

static int call_bfn(const Kernel *k, long n, const double **a, double *out, int *status)
{
    switch (k->nargs) {
    case 1: return ((bfn1)k->bfn)(n, a[0], a[1], out, status);
    case 2: return ((bfn2)k->bfn)(n, a[0], a[1], a[2], out, status);
    case 3: return ((bfn3)k->bfn)(n, a[0], a[1], a[2], a[3], out, status);
    case 4: return ((bfn4)k->bfn)(n, a[0], a[1], a[2], a[3], a[4], out, status);
    case 5: return ((bfn5)k->bfn)(n, a[0], a[1], a[2], a[3], a[4], a[5], out, status);
    default: return ((bfn6)k->bfn)(n, a[0], a[1], a[2], a[3], a[4], a[5], a[6], out, status);
    }
}

/* The data of o if it is exactly a native float64 C-contiguous 1-D array of n values, else NULL. */
static const double *exact(PyObject *o, npy_intp n)
{
    if (!PyArray_CheckExact(o)) return NULL;
    PyArrayObject *a = (PyArrayObject *)o;
    if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(a) || PyArray_NDIM(a) != 1
        || PyArray_DIM(a, 0) != n || !PyArray_IS_C_CONTIGUOUS(a))
        return NULL;
    return (const double *)PyArray_DATA(a);
}

static PyObject *to_fallback(Kernel *k, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    return PyObject_Vectorcall(k->fallback, args, nargsf, kwnames);
}

/* kernel(a1, ..., ak[, p]): the result, computed in C when every argument is exact. */
static PyObject *kernel_vectorcall(PyObject *self, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    Kernel *k = (Kernel *)self;
    const Py_ssize_t n = PyVectorcall_NARGS(nargsf);
    const double *a[MAX_ARGS + 1];
    double scalars[MAX_ARGS];
    if (kwnames || n < k->nargs || n > k->nargs + 1) return to_fallback(k, args, nargsf, kwnames);
    for (int i = 0; i < k->nargs; ++i) {
        a[i] = exact(args[i], k->sizes[i]);
        if (!a[i]) {
            if (k->sizes[i] == 1 && PyFloat_CheckExact(args[i])) {
                scalars[i] = PyFloat_AS_DOUBLE(args[i]);
                a[i] = &scalars[i];
            } else {
                return to_fallback(k, args, nargsf, kwnames);
            }
        }
    }
    PyObject *p = (n > k->nargs && args[k->nargs] != Py_None) ? args[k->nargs] : k->nominal;
    a[k->nargs] = exact(p, k->np);
    if (!a[k->nargs]) return to_fallback(k, args, nargsf, kwnames);
    if (k->out_ndim == 0) {
        double out;
        if (call_fn(k, a, &out)) return to_fallback(k, args, nargsf, kwnames);  /* the fallback reports */
        return PyFloat_FromDouble(out);
    }
    PyObject *out = PyArray_SimpleNew(k->out_ndim, k->out_shape, NPY_DOUBLE);
    if (!out) return NULL;
    if (call_fn(k, a, (double *)PyArray_DATA((PyArrayObject *)out))) {
        Py_DECREF(out);
        return to_fallback(k, args, nargsf, kwnames);
    }
    return out;
}

/* kernel.status(a1, ..., ak, p): (status, out) for exact arguments; TypeError otherwise. The fallback's
 * entry, which never calls back. */
static PyObject *kernel_status(PyObject *self, PyObject *const *args, Py_ssize_t n)
{
    Kernel *k = (Kernel *)self;
    const double *a[MAX_ARGS + 1];
    if (n != k->nargs + 1) return PyErr_Format(PyExc_TypeError, "status() takes %d arguments", k->nargs + 1);
    for (int i = 0; i <= k->nargs; ++i) {
        a[i] = exact(args[i], i < k->nargs ? k->sizes[i] : k->np);
        if (!a[i]) return PyErr_Format(PyExc_TypeError, "argument %d is not a float64 vector of its size", i);
    }
    PyObject *out = PyArray_ZEROS(1, &k->out_size, NPY_DOUBLE, 0);
    if (!out) return NULL;
    const int st = call_fn(k, a, (double *)PyArray_DATA((PyArrayObject *)out));
    return Py_BuildValue("(iN)", st, out);
}

typedef struct {
    const Kernel *k;
    long start, count;
    const double *a[MAX_ARGS + 1];
    double *out;
    int *status;
    int failed;
} Chunk;

static void *run_chunk(void *arg)
{
    Chunk *c = (Chunk *)arg;
    const double *a[MAX_ARGS + 1];
    for (int i = 0; i < c->k->nargs; ++i) a[i] = c->a[i] + c->start * c->k->sizes[i];
    a[c->k->nargs] = c->a[c->k->nargs];
    c->failed = call_bfn(c->k, c->count, a, c->out + c->start * c->k->out_size, c->status + c->start);
    return NULL;
}

/* kernel.batch(threads, rows1, ..., rowsk, p) -> (out (N, size), status (N,) int32, failed): exact C-contiguous
 * (N, size_i) float64 rows, p a vector. The GIL is released; rows are split into `threads` chunks. */
static PyObject *kernel_batch(PyObject *self, PyObject *const *args, Py_ssize_t n)
{
    Kernel *k = (Kernel *)self;
    if (n != k->nargs + 2) return PyErr_Format(PyExc_TypeError, "batch() takes %d arguments", k->nargs + 2);
    long threads = PyLong_AsLong(args[0]);
    if (threads == -1 && PyErr_Occurred()) return NULL;
    Chunk proto = {.k = k};
    npy_intp rows = -1;
    for (int i = 0; i < k->nargs; ++i) {
        PyObject *o = args[1 + i];
        if (!PyArray_CheckExact(o)) return PyErr_Format(PyExc_TypeError, "rows %d must be an ndarray", i);
        PyArrayObject *r = (PyArrayObject *)o;
        if (PyArray_TYPE(r) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(r) || PyArray_NDIM(r) != 2
            || PyArray_DIM(r, 1) != k->sizes[i] || !PyArray_IS_C_CONTIGUOUS(r)
            || (rows >= 0 && PyArray_DIM(r, 0) != rows))
            return PyErr_Format(PyExc_TypeError, "rows %d must be C-contiguous float64 (N, %zd)", i, k->sizes[i]);
        rows = PyArray_DIM(r, 0);
        proto.a[i] = (const double *)PyArray_DATA(r);
    }
    proto.a[k->nargs] = exact(args[1 + k->nargs], k->np);
    if (!proto.a[k->nargs]) return PyErr_Format(PyExc_TypeError, "p must be a float64 vector of %zd", k->np);
    npy_intp oshape[2] = {rows, k->out_size};
    PyObject *out = PyArray_SimpleNew(2, oshape, NPY_DOUBLE);
    PyObject *status = out ? PyArray_ZEROS(1, &rows, NPY_INT32, 0) : NULL;
    if (!status) {
        Py_XDECREF(out);
        return NULL;
    }
    proto.out = (double *)PyArray_DATA((PyArrayObject *)out);
    proto.status = (int *)PyArray_DATA((PyArrayObject *)status);
    if (threads < 1) threads = 1;
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    if (threads > rows) threads = rows > 0 ? (long)rows : 1;
    Chunk chunks[MAX_THREADS];
    pthread_t ids[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    long failed = 0;
    Py_BEGIN_ALLOW_THREADS
    const long per = (long)rows / threads, extra = (long)rows % threads;
    long start = 0;
    for (long t = 0; t < threads; ++t) {
        chunks[t] = proto;
        chunks[t].start = start;
        chunks[t].count = per + (t < extra);
        start += chunks[t].count;
        if (t > 0) started[t] = pthread_create(&ids[t], NULL, run_chunk, &chunks[t]) == 0;
    }
    run_chunk(&chunks[0]);
    for (long t = 1; t < threads; ++t) {
        if (started[t]) pthread_join(ids[t], NULL);
        else run_chunk(&chunks[t]);  /* no thread could be started: run the chunk here */
    }
    for (long t = 0; t < threads; ++t) failed += chunks[t].failed;
    Py_END_ALLOW_THREADS
    return Py_BuildValue("(NNl)", out, status, failed);
}

static int kernel_init(PyObject *self, PyObject *args, PyObject *kwds)
{
    Kernel *k = (Kernel *)self;
    unsigned long long fn, bfn;
    PyObject *sizes, *shape, *nominal, *fallback;
    static char *names[] = {"fn", "bfn", "sizes", "shape", "nominal", "fallback", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "KKO!O!OO", names, &fn, &bfn, &PyTuple_Type, &sizes, &PyTuple_Type,
                                     &shape, &nominal, &fallback))
        return -1;
    const Py_ssize_t nargs = PyTuple_GET_SIZE(sizes), ndim = PyTuple_GET_SIZE(shape);
    if (!fn || !bfn || nargs < 0 || nargs > MAX_ARGS || ndim > 2 || !PyCallable_Check(fallback)) {
        PyErr_SetString(PyExc_ValueError, "Kernel: bad function pointers, arity (<= 6), shape (<= 2-D) or fallback");
        return -1;
    }
    k->fn = (void *)(uintptr_t)fn;
    k->bfn = (void *)(uintptr_t)bfn;
    k->nargs = (int)nargs;
    for (Py_ssize_t i = 0; i < nargs; ++i) {
        k->sizes[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(sizes, i));
        if (k->sizes[i] < 1) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "Kernel: sizes must be >= 1");
            return -1;
        }
    }
    k->out_ndim = (int)ndim;
    k->out_size = 1;
    for (Py_ssize_t i = 0; i < ndim; ++i) {
        k->out_shape[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(shape, i));
        if (k->out_shape[i] < 1) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "Kernel: shape entries must be >= 1");
            return -1;
        }
        k->out_size *= k->out_shape[i];
    }
    if (!exact(nominal, PyArray_Check(nominal) ? PyArray_SIZE((PyArrayObject *)nominal) : -1)) {
        PyErr_SetString(PyExc_ValueError, "Kernel: nominal must be a float64 C-contiguous vector");
        return -1;
    }
    k->np = PyArray_SIZE((PyArrayObject *)nominal);
    Py_INCREF(nominal);
    Py_XSETREF(k->nominal, nominal);
    Py_INCREF(fallback);
    Py_XSETREF(k->fallback, fallback);
    k->vectorcall = kernel_vectorcall;
    return 0;
}

static int kernel_traverse(PyObject *self, visitproc visit, void *arg)
{
    Py_VISIT(((Kernel *)self)->nominal);
    Py_VISIT(((Kernel *)self)->fallback);
    return 0;
}

static int kernel_clear(PyObject *self)
{
    Py_CLEAR(((Kernel *)self)->nominal);
    Py_CLEAR(((Kernel *)self)->fallback);
    return 0;
}

static void kernel_dealloc(PyObject *self)
{
    PyObject_GC_UnTrack(self);
    kernel_clear(self);
    Py_TYPE(self)->tp_free(self);
}

static PyObject *kernel_call(PyObject *self, PyObject *args, PyObject *kwargs)
{
    return PyVectorcall_Call(self, args, kwargs);
}

static PyMethodDef kernel_methods[] = {
    {"status", (PyCFunction)(void (*)(void))kernel_status, METH_FASTCALL, "status(a1, ..., ak, p) -> (status, out)"},
    {"batch", (PyCFunction)(void (*)(void))kernel_batch, METH_FASTCALL,
     "batch(threads, rows1, ..., rowsk, p) -> (out, status, failed)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "_compliant_callpath.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "Kernel(fn, bfn, sizes, shape, nominal, fallback): one generated C function, called fast.",
    .tp_new = PyType_GenericNew,
    .tp_init = kernel_init,
    .tp_dealloc = kernel_dealloc,
    .tp_traverse = kernel_traverse,
    .tp_clear = kernel_clear,
    .tp_call = kernel_call,
    .tp_vectorcall_offset = offsetof(Kernel, vectorcall),
    .tp_methods = kernel_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_compliant_callpath", NULL, -1, NULL, NULL, NULL, NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__compliant_callpath(void)
{
    import_array();
    if (PyType_Ready(&KernelType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
