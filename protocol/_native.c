/*
 * protocol._native: the per-message checks and statistics of the 1 kHz state stream in C.
 *
 * Each function is a port of a pure-Python reference that stays in the package and is
 * used when this extension is not built (or TELEMAP_NATIVE=0):
 *
 *   check_state(state)   EEState.__post_init__ (protocol/messages.py, _post_init_python):
 *                        accepts a state whose every field already has its exact type and
 *                        a valid value; anything else goes to the Python slow path
 *                        (state._from_arrays() or state._normalise()), which converts
 *                        array-likes or raises ProtocolError with the reason. So this
 *                        function only ever accepts a subset of what Python accepts, and
 *                        every refusal and its message come from the Python code.
 *   decode_state(data)   protocol.decode's fast path for the layout protocol.encode writes
 *                        for an EEState; None for anything else, which msgspec's general
 *                        decoder then accepts or refuses with the reason.
 *   record_state(ctx, now, stamp, echo_stamp, echo_age)
 *                        DirectionStats.record_state (protocol/stats.py,
 *                        _record_state_python): count, age and RTT histograms, arrival
 *                        rate, on the array.array buffers that DirectionStats owns.
 *   receive_state(ctx, data, now)
 *                        Link._on_state's accepting path (protocol/link.py,
 *                        _on_state_python): decode_state, sender and sequence checks and
 *                        record_state in one call; None, with nothing changed, for every
 *                        case the Python callback must count.
 *
 * Why: every message of the state stream runs them, on a Zenoh callback thread or in the
 * control loop, and at 1 kHz each call finds the CPU caches cold, where the Python
 * versions cost some 20 us per message more than these against a bare Zenoh delivery of
 * ~125 us (the latency target is 20 %). tests/test_protocol_native.py checks that each
 * gives the results of its reference.
 *
 * Plain C99 and the CPython API, no other dependency.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

/* Bound by bind(): the Chart type, the NO_CHART value and the quaternion tolerance. */
static PyObject *chart_type = NULL;
static PyObject *state_type = NULL; /* EEState, once bind_state() has run */
static PyObject *chart_descr = NULL; /* EEState's member descriptor of "chart" */
static PyObject *no_chart = NULL;
static double accept_tolerance = -1.0; /* < 0: not bound yet, nothing is accepted here */
static long schema_version = -1;

enum { F_SITE, F_SEQ, F_STAMP, F_POS, F_QUAT, F_LIN, F_ANG, F_ECHO_STAMP, F_ECHO_AGE,
       F_GRIP_CLOSED, F_GRIP_WIDTH, F_CHART, F_ENGAGED, F_HOLDING, F_CLUTCHED, F_SIM,
       F_ENERGY, F_V, F_COUNT };
static const char *const field_names[F_COUNT] = {
    "site", "seq", "stamp_ns", "position_m", "orientation_wxyz", "linear_velocity_m_s",
    "angular_velocity_rad_s", "echo_stamp_ns", "echo_age_ns", "gripper_closed",
    "gripper_width_m", "chart", "engaged", "holding", "clutched", "sim_time_s",
    "passivity_energy_j", "v"};
static PyObject *field_keys[F_COUNT];
static PyObject *str_local, *str_remote, *str_state, *str_from_arrays, *str_normalise;

/* Values of the fields, read once per call. */
typedef struct { PyObject *f[F_COUNT]; int owned; } Fields;

/* Offsets of the fields' slots in an EEState (from its member descriptors, set by
 * bind_state), or -1: read them through getattr. A msgspec Struct keeps its fields in
 * slots, so reading the slot is what getattr does, minus the lookup. */
static Py_ssize_t field_offsets[F_COUNT] = {-1};

static int read_fields(PyObject *state, Fields *out) {
    if (field_offsets[0] >= 0 && (PyObject *)Py_TYPE(state) == state_type) {
        for (int k = 0; k < F_COUNT; k++) {
            out->f[k] = *(PyObject **)((char *)state + field_offsets[k]);
            if (out->f[k] == NULL) goto by_name; /* unset slot: let getattr raise */
        }
        out->owned = 0; /* borrowed: no Python code runs while they are used */
        return 0;
    }
by_name:
    for (int k = 0; k < F_COUNT; k++) {
        PyObject *v = PyObject_GetAttr(state, field_keys[k]);
        if (v == NULL) {
            for (int j = 0; j < k; j++) Py_DECREF(out->f[j]);
            return -1;
        }
        out->f[k] = v;
    }
    out->owned = 1;
    return 0;
}

static void release_fields(Fields *fs) {
    if (!fs->owned) return;
    for (int k = 0; k < F_COUNT; k++) Py_DECREF(fs->f[k]);
}

/* An exact float tuple of n finite values, copied into dst. */
static int float_tuple(PyObject *t, Py_ssize_t n, double *dst) {
    if (!PyTuple_CheckExact(t) || PyTuple_GET_SIZE(t) != n) return 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *x = PyTuple_GET_ITEM(t, i);
        if (!PyFloat_CheckExact(x)) return 0;
        dst[i] = PyFloat_AS_DOUBLE(x);
        if (!isfinite(dst[i])) return 0;
    }
    return 1;
}

static int finite_float(PyObject *x, double minimum) {
    if (!PyFloat_CheckExact(x)) return 0;
    double v = PyFloat_AS_DOUBLE(x);
    return isfinite(v) && v >= minimum;
}

/* An exact int in [minimum, 2**63 - 1]. */
static int int_in_range(PyObject *x, long long minimum) {
    if (!PyLong_CheckExact(x)) return 0;
    int overflow = 0;
    long long v = PyLong_AsLongLongAndOverflow(x, &overflow);
    if (overflow != 0) return 0;
    if (v == -1 && PyErr_Occurred()) {
        PyErr_Clear();
        return 0;
    }
    return v >= minimum;
}

static int exact_bool(PyObject *x) { return x == Py_True || x == Py_False; }

/* 1: a Chart of four valid ints; 2: a plain tuple of four valid ints (to convert). */
static int valid_chart(PyObject *ch) {
    if (ch == no_chart) return 1;
    int plain = PyTuple_CheckExact(ch);
    if ((!plain && (PyObject *)Py_TYPE(ch) != chart_type) || PyTuple_GET_SIZE(ch) != 4) return 0;
    for (Py_ssize_t i = 0; i < 4; i++) {
        if (!int_in_range(PyTuple_GET_ITEM(ch, i), -1)) return 0;
    }
    return plain ? 2 : 1;
}

/* tuple.__new__(Chart, items), as the NamedTuple's __new__ does, without its Python frame. */
static PyObject *make_chart(PyObject *items) {
    PyObject *args = PyTuple_Pack(1, items);
    if (args == NULL) return NULL;
    PyObject *chart = PyTuple_Type.tp_new((PyTypeObject *)chart_type, args, NULL);
    Py_DECREF(args);
    return chart;
}

/* 1 when every field has its exact type and a valid value (the fast path accepts), 2 when
 * so but for a chart given as a plain tuple (to be made a Chart), else 0.
 * The quaternion is accepted only well inside the tolerance (by a margin far above
 * rounding), so a norm that Python's math.hypot would judge differently never passes
 * here: the slow path decides it. */
static int all_valid(const Fields *fs) {
    PyObject *const *f = fs->f;
    double v[4];
    PyObject *site = f[F_SITE];
    if (!PyUnicode_CheckExact(site) || (PyUnicode_Compare(site, str_local) != 0 &&
                                        PyUnicode_Compare(site, str_remote) != 0)) {
        PyErr_Clear();
        return 0;
    }
    if (!float_tuple(f[F_POS], 3, v) || !float_tuple(f[F_LIN], 3, v) ||
        !float_tuple(f[F_ANG], 3, v) || !float_tuple(f[F_QUAT], 4, v)) {
        return 0;
    }
    double norm = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
    if (!(fabs(norm - 1.0) <= accept_tolerance)) return 0;
    if (!int_in_range(f[F_SEQ], 0) || !int_in_range(f[F_STAMP], 0) ||
        !int_in_range(f[F_ECHO_STAMP], 0) || !int_in_range(f[F_ECHO_AGE], 0)) {
        return 0;
    }
    if (!exact_bool(f[F_GRIP_CLOSED]) || !exact_bool(f[F_ENGAGED]) ||
        !exact_bool(f[F_HOLDING]) || !exact_bool(f[F_CLUTCHED])) {
        return 0;
    }
    if (!finite_float(f[F_GRIP_WIDTH], 0.0) || !finite_float(f[F_SIM], 0.0) ||
        !finite_float(f[F_ENERGY], -INFINITY)) {
        return 0;
    }
    int chart = valid_chart(f[F_CHART]);
    if (!chart) return 0;
    PyObject *ver = f[F_V];
    if (!PyLong_CheckExact(ver)) return 0;
    int overflow = 0;
    long long vv = PyLong_AsLongLongAndOverflow(ver, &overflow);
    if (overflow != 0 || vv != schema_version) {
        PyErr_Clear();
        return 0;
    }
    return chart;
}

static PyObject *check_state(PyObject *module, PyObject *state) {
    (void)module;
    if (accept_tolerance < 0.0) {
        PyErr_SetString(PyExc_RuntimeError, "protocol._native.check_state: bind() not called");
        return NULL;
    }
    Fields fs;
    if (read_fields(state, &fs) != 0) return NULL;
    int ok = all_valid(&fs);
    int vectors_are_tuples = PyTuple_CheckExact(fs.f[F_POS]) && PyTuple_CheckExact(fs.f[F_LIN]) &&
                             PyTuple_CheckExact(fs.f[F_QUAT]) && PyTuple_CheckExact(fs.f[F_ANG]);
    PyObject *plain_chart = fs.f[F_CHART];
    Py_INCREF(plain_chart);
    release_fields(&fs);
    if (ok == 2 && chart_descr != NULL) {
        /* a plain (n1, n2, c, d), checked: store it as a Chart, as the reference does
         * (through the slot's descriptor: what msgspec.structs.force_setattr does) */
        PyObject *chart = make_chart(plain_chart);
        Py_DECREF(plain_chart);
        if (chart == NULL) return NULL;
        int rc = Py_TYPE(chart_descr)->tp_descr_set(chart_descr, state, chart);
        Py_DECREF(chart);
        if (rc != 0) return NULL;
        Py_RETURN_NONE;
    }
    Py_DECREF(plain_chart);
    if (ok == 1) Py_RETURN_NONE;
    /* The Python slow path converts what it may and raises with the reason. */
    return PyObject_CallMethodNoArgs(state, vectors_are_tuples ? str_normalise : str_from_arrays);
}

static PyObject *bind(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError,
                        "bind(chart_type, no_chart, quaternion_tolerance, schema_version)");
        return NULL;
    }
    if (!PyType_Check(args[0]) || !PyObject_TypeCheck(args[1], (PyTypeObject *)args[0])) {
        PyErr_SetString(PyExc_TypeError, "bind: no_chart must be an instance of chart_type");
        return NULL;
    }
    double tol = PyFloat_AsDouble(args[2]);
    if (tol == -1.0 && PyErr_Occurred()) return NULL;
    long version = PyLong_AsLong(args[3]);
    if (version == -1 && PyErr_Occurred()) return NULL;
    if (!(tol > 0.0 && tol < 0.5)) {
        PyErr_SetString(PyExc_ValueError, "bind: quaternion_tolerance must be in (0, 0.5)");
        return NULL;
    }
    Py_INCREF(args[0]);
    Py_INCREF(args[1]);
    Py_XSETREF(chart_type, args[0]);
    Py_XSETREF(no_chart, args[1]);
    /* Margin: the C norm and math.hypot differ by a few ulps at most. */
    accept_tolerance = tol - 1e-12;
    schema_version = version;
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------- state decoding */

/* decode_state(data) -> EEState | None: the fast path of protocol.decode for the one
 * layout this package's encoder writes for an EEState (msgspec's: a map of the "type"
 * tag then every field in declaration order, floats as float64, ints in their shortest
 * form). It parses that layout, checks every value as the typed decoder's constraints
 * would, and builds the state through its constructor (which runs check_state again).
 * It returns None for anything else -- another key order, a missing or extra field,
 * another float or array encoding, an invalid value, trailing bytes -- and protocol.decode
 * then runs msgspec's general decoder, which accepts any valid layout and gives every
 * refusal its reason. So this path accepts a subset of what msgspec accepts, builds the
 * same message, and never raises. */

static PyObject *state_kwnames = NULL;          /* the field names, in order */
static PyObject *key_bytes[F_COUNT + 1];        /* msgpack fixstr of "type" + each field */
static const char TYPE_TAG[] = "\xa8" "ee_state";
static PyObject *last_chart = NULL;       /* the newest decoded Chart, and its values */
static long long last_chart_values[4];

typedef struct {
    const unsigned char *p, *end;
} Reader;

static int take(Reader *r, Py_ssize_t n) { return r->end - r->p >= n; }

static uint64_t be64(const unsigned char *p) {
    uint64_t v = 0;
    for (int i = 0; i < 8; i++) v = (v << 8) | p[i];
    return v;
}

/* The raw key (fixstr header + name) at the reader, exactly `key` (bytes object). */
static int expect_key(Reader *r, PyObject *key) {
    Py_ssize_t n = PyBytes_GET_SIZE(key);
    if (!take(r, n) || memcmp(r->p, PyBytes_AS_STRING(key), (size_t)n) != 0) return 0;
    r->p += n;
    return 1;
}

/* A msgpack integer into *out; 0 unless it fits an int64. */
static int read_int(Reader *r, long long *out) {
    if (!take(r, 1)) return 0;
    unsigned char c = *r->p++;
    if (c <= 0x7f) { *out = c; return 1; }
    if (c >= 0xe0) { *out = (signed char)c; return 1; }
    int n;
    int is_signed;
    switch (c) {
        case 0xcc: n = 1; is_signed = 0; break;
        case 0xcd: n = 2; is_signed = 0; break;
        case 0xce: n = 4; is_signed = 0; break;
        case 0xcf: n = 8; is_signed = 0; break;
        case 0xd0: n = 1; is_signed = 1; break;
        case 0xd1: n = 2; is_signed = 1; break;
        case 0xd2: n = 4; is_signed = 1; break;
        case 0xd3: n = 8; is_signed = 1; break;
        default: return 0;
    }
    if (!take(r, n)) return 0;
    uint64_t u = 0;
    for (int i = 0; i < n; i++) u = (u << 8) | r->p[i];
    r->p += n;
    if (is_signed) {
        int shift = 64 - 8 * n;
        /* sign-extend the n-byte two's complement value */
        *out = (long long)(u << shift) >> shift;
        return 1;
    }
    if (u > (uint64_t)INT64_MAX) return 0;
    *out = (long long)u;
    return 1;
}

static int read_double(Reader *r, double *out) {
    if (!take(r, 9) || r->p[0] != 0xcb) return 0;
    uint64_t u = be64(r->p + 1);
    memcpy(out, &u, sizeof *out);
    r->p += 9;
    return isfinite(*out);
}

/* A fixarray of n finite float64 as a new tuple of floats (NULL: not this layout or
 * out of memory; *err is set on an error). */
static PyObject *read_vector(Reader *r, int n, double *values, int *err) {
    if (!take(r, 1) || r->p[0] != (unsigned char)(0x90 | n)) return NULL;
    r->p++;
    for (int i = 0; i < n; i++) {
        if (!read_double(r, &values[i])) return NULL;
    }
    PyObject *t = PyTuple_New(n);
    if (t == NULL) { *err = 1; return NULL; }
    for (int i = 0; i < n; i++) {
        PyObject *x = PyFloat_FromDouble(values[i]);
        if (x == NULL) { Py_DECREF(t); *err = 1; return NULL; }
        PyTuple_SET_ITEM(t, i, x);
    }
    return t;
}

static PyObject *new_float(double v, int *err) {
    PyObject *x = PyFloat_FromDouble(v);
    if (x == NULL) *err = 1;
    return x;
}

static PyObject *new_int(long long v, int *err) {
    PyObject *x = PyLong_FromLongLong(v);
    if (x == NULL) *err = 1;
    return x;
}

/* What receive_state needs of a parsed state besides the object (site: borrowed). */
typedef struct {
    PyObject *site;
    long long seq, stamp, echo_stamp, echo_age;
} Parsed;

/* The state in `data` (new reference), or NULL: *err == 0 when the payload is not the
 * canonical valid layout, *err == 1 with an exception set on a real error. */
static PyObject *parse_state(PyObject *data, Parsed *out, int *err_out) {
    if (state_type == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "protocol._native: bind_state() not called");
        *err_out = 1;
        return NULL;
    }
    Py_buffer view;
    if (PyObject_GetBuffer(data, &view, PyBUF_SIMPLE) != 0) {
        *err_out = 1;
        return NULL;
    }
    Reader r = {(const unsigned char *)view.buf, (const unsigned char *)view.buf + view.len};
    PyObject *vals[F_COUNT] = {NULL};
    PyObject *result = NULL;
    int err = 0;
    double v[4];
    long long iv;

    /* map16 of 1 + F_COUNT entries, then the tag */
    if (!take(&r, 3) || r.p[0] != 0xde || r.p[1] != 0 || r.p[2] != 1 + F_COUNT) goto done;
    r.p += 3;
    if (!expect_key(&r, key_bytes[0]) || !take(&r, 9) || memcmp(r.p, TYPE_TAG, 9) != 0) goto done;
    r.p += 9;

    for (int k = 0; k < F_COUNT; k++) {
        if (!expect_key(&r, key_bytes[k + 1])) goto done;
        PyObject *x = NULL;
        switch (k) {
            case F_SITE:
                if (take(&r, 6) && memcmp(r.p, "\xa5" "local", 6) == 0) {
                    r.p += 6;
                    x = str_local;
                } else if (take(&r, 7) && memcmp(r.p, "\xa6" "remote", 7) == 0) {
                    r.p += 7;
                    x = str_remote;
                } else {
                    goto done;
                }
                out->site = x;
                Py_INCREF(x);
                break;
            case F_SEQ: case F_STAMP: case F_ECHO_STAMP: case F_ECHO_AGE:
                if (!read_int(&r, &iv) || iv < 0) goto done;
                x = new_int(iv, &err);
                if (k == F_SEQ) out->seq = iv;
                else if (k == F_STAMP) out->stamp = iv;
                else if (k == F_ECHO_STAMP) out->echo_stamp = iv;
                else out->echo_age = iv;
                break;
            case F_POS: case F_LIN: case F_ANG:
                x = read_vector(&r, 3, v, &err);
                break;
            case F_QUAT:
                x = read_vector(&r, 4, v, &err);
                if (x != NULL) {
                    double norm = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
                    if (!(fabs(norm - 1.0) <= accept_tolerance)) { Py_DECREF(x); x = NULL; }
                }
                break;
            case F_GRIP_CLOSED: case F_ENGAGED: case F_HOLDING: case F_CLUTCHED:
                if (!take(&r, 1) || (r.p[0] != 0xc2 && r.p[0] != 0xc3)) goto done;
                x = r.p[0] == 0xc3 ? Py_True : Py_False;
                r.p++;
                Py_INCREF(x);
                break;
            case F_GRIP_WIDTH: case F_SIM:
                if (!read_double(&r, &v[0]) || !(v[0] >= 0.0)) goto done;
                x = new_float(v[0], &err);
                break;
            case F_ENERGY:
                if (!read_double(&r, &v[0])) goto done;
                x = new_float(v[0], &err);
                break;
            case F_CHART: {
                long long c[4];
                if (!take(&r, 1) || r.p[0] != 0x94) goto done;
                r.p++;
                for (int i = 0; i < 4; i++) {
                    if (!read_int(&r, &c[i]) || c[i] < -1) goto done;
                }
                if (c[0] == -1 && c[1] == -1 && c[2] == -1 && c[3] == -1) {
                    x = no_chart;
                    Py_INCREF(x);
                    break;
                }
                if (last_chart != NULL && memcmp(c, last_chart_values, sizeof c) == 0) {
                    x = last_chart; /* charts change rarely: reuse the immutable value */
                    Py_INCREF(x);
                    break;
                }
                PyObject *items = PyTuple_New(4);
                if (items == NULL) { err = 1; goto done; }
                for (int i = 0; i < 4; i++) {
                    PyObject *ci = PyLong_FromLongLong(c[i]);
                    if (ci == NULL) { Py_DECREF(items); err = 1; goto done; }
                    PyTuple_SET_ITEM(items, i, ci);
                }
                x = make_chart(items);
                Py_DECREF(items);
                if (x != NULL) {
                    Py_INCREF(x);
                    Py_XSETREF(last_chart, x);
                    memcpy(last_chart_values, c, sizeof c);
                }
                if (x == NULL) err = 1;
                break;
            }
            case F_V:
                if (!read_int(&r, &iv) || iv != schema_version) goto done;
                x = new_int(iv, &err);
                break;
        }
        if (x == NULL) goto done;
        vals[k] = x;
    }
    if (r.p != r.end) goto done;  /* trailing bytes: msgspec refuses them with the reason */
    result = PyObject_Vectorcall(state_type, vals, 0, state_kwnames);
    if (result == NULL) {
        /* Cannot happen for values checked above; if it does, msgspec decides. */
        PyErr_Clear();
    }

done:
    for (int k = 0; k < F_COUNT; k++) Py_XDECREF(vals[k]);
    PyBuffer_Release(&view);
    if (err) {
        Py_XDECREF(result);
        if (!PyErr_Occurred()) PyErr_NoMemory();
        *err_out = 1;
        return NULL;
    }
    *err_out = 0;
    return result;
}

static PyObject *decode_state(PyObject *module, PyObject *data) {
    (void)module;
    Parsed parsed;
    int err = 0;
    PyObject *msg = parse_state(data, &parsed, &err);
    if (msg == NULL && !err) Py_RETURN_NONE;
    return msg;
}

static PyObject *bind_state(PyObject *module, PyObject *state_cls) {
    (void)module;
    if (chart_type == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "bind_state: call bind() first");
        return NULL;
    }
    if (!PyType_Check(state_cls)) {
        PyErr_SetString(PyExc_TypeError, "bind_state: expected the EEState class");
        return NULL;
    }
    /* The layout above is written for exactly these fields in this order. */
    PyObject *fields = PyObject_GetAttrString(state_cls, "__struct_fields__");
    if (fields == NULL) return NULL;
    int same = PyTuple_Check(fields) && PyTuple_GET_SIZE(fields) == F_COUNT;
    for (int k = 0; same && k < F_COUNT; k++) {
        same = PyUnicode_Check(PyTuple_GET_ITEM(fields, k)) &&
               PyUnicode_CompareWithASCIIString(PyTuple_GET_ITEM(fields, k), field_names[k]) == 0;
    }
    Py_DECREF(fields);
    if (!same) {
        PyErr_SetString(PyExc_ValueError,
                        "bind_state: EEState's fields differ from protocol/_native.c's list; "
                        "update both together");
        return NULL;
    }
    PyObject *names = PyTuple_New(F_COUNT);
    if (names == NULL) return NULL;
    for (int k = 0; k < F_COUNT; k++) {
        Py_INCREF(field_keys[k]);
        PyTuple_SET_ITEM(names, k, field_keys[k]);
    }
    for (int k = 0; k <= F_COUNT; k++) {
        const char *name = k == 0 ? "type" : field_names[k - 1];
        size_t n = strlen(name);
        char buf[40];
        buf[0] = (char)(0xa0 | n);
        memcpy(buf + 1, name, n);
        Py_XSETREF(key_bytes[k], PyBytes_FromStringAndSize(buf, (Py_ssize_t)n + 1));
        if (key_bytes[k] == NULL) {
            Py_DECREF(names);
            return NULL;
        }
    }
    /* Slot offsets from the member descriptors, if every field has one (else getattr). */
    Py_ssize_t offsets[F_COUNT];
    for (int k = 0; k < F_COUNT; k++) {
        PyObject *d = PyObject_GetAttr(state_cls, field_keys[k]);
        if (d == NULL) {
            Py_DECREF(names);
            return NULL;
        }
        offsets[k] = -1;
        if (Py_IS_TYPE(d, &PyMemberDescr_Type)) {
            PyMemberDef *m = ((PyMemberDescrObject *)d)->d_member;
            if (m->type == T_OBJECT_EX) offsets[k] = m->offset;
            if (k == F_CHART && Py_TYPE(d)->tp_descr_set != NULL) {
                Py_INCREF(d);
                Py_XSETREF(chart_descr, d);
            }
        }
        Py_DECREF(d);
    }
    int all_slots = 1;
    for (int k = 0; k < F_COUNT; k++) all_slots = all_slots && offsets[k] > 0;
    for (int k = 0; k < F_COUNT; k++) field_offsets[k] = all_slots ? offsets[k] : -1;
    Py_INCREF(state_cls);
    Py_XSETREF(state_type, state_cls);
    Py_XSETREF(state_kwnames, names);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------- statistics */

/* Histogram state, as protocol.stats.Histogram lays it out. */
enum { H_COUNT, H_MIN, H_MAX, H_LAST, H_HAS_LAST, H_SIZE };
enum { A_HAS, A_FIRST, A_LAST, A_SIZE };

typedef struct {
    Py_buffer bins, ints, total;
    long long resolution;
} Hist;

static int get_buffer(PyObject *obj, Py_buffer *view, const char *fmt, Py_ssize_t min_len) {
    if (PyObject_GetBuffer(obj, view, PyBUF_WRITABLE | PyBUF_FORMAT) != 0) return -1;
    if (view->format == NULL || strcmp(view->format, fmt) != 0 ||
        view->len < min_len * view->itemsize || view->itemsize != 8) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_TypeError, "record_state: expected an array('%s') of at least %zd",
                     fmt, min_len);
        return -1;
    }
    return 0;
}

static int get_hist(PyObject *ctx, Py_ssize_t at, Hist *h) {
    if (get_buffer(PyTuple_GET_ITEM(ctx, at), &h->bins, "q", 1) != 0) return -1;
    if (get_buffer(PyTuple_GET_ITEM(ctx, at + 1), &h->ints, "q", H_SIZE) != 0) {
        PyBuffer_Release(&h->bins);
        return -1;
    }
    if (get_buffer(PyTuple_GET_ITEM(ctx, at + 2), &h->total, "d", 1) != 0) {
        PyBuffer_Release(&h->bins);
        PyBuffer_Release(&h->ints);
        return -1;
    }
    h->resolution = PyLong_AsLongLong(PyTuple_GET_ITEM(ctx, at + 3));
    if (h->resolution <= 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "resolution must be > 0");
        PyBuffer_Release(&h->bins);
        PyBuffer_Release(&h->ints);
        PyBuffer_Release(&h->total);
        return -1;
    }
    return 0;
}

static void release_hist(Hist *h) {
    PyBuffer_Release(&h->bins);
    PyBuffer_Release(&h->ints);
    PyBuffer_Release(&h->total);
}

/* Histogram.add(value_ns) of protocol/stats.py. */
static void hist_add(Hist *h, long long value) {
    long long *bins = (long long *)h->bins.buf;
    long long *s = (long long *)h->ints.buf;
    double *total = (double *)h->total.buf;
    Py_ssize_t n_bins = h->bins.len / 8;
    long long v = value > 0 ? value : 0;
    long long i = v / h->resolution;
    bins[i < n_bins ? i : n_bins - 1] += 1;
    s[H_COUNT] += 1;
    total[0] += (double)v;
    s[H_LAST] = value;
    s[H_HAS_LAST] = 1;
    if (v < s[H_MIN]) s[H_MIN] = v;
    if (v > s[H_MAX]) s[H_MAX] = v;
}

static int as_int64(PyObject *x, long long *out) {
    *out = PyLong_AsLongLong(x);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

/* DirectionStats.record_state on the buffers of ctx = (received, age_bins, age_ints,
 * age_total, age_resolution, rtt_bins, rtt_ints, rtt_total, rtt_resolution, arrival_ints,
 * arrival_mean); times in [0, 2**63 - 1]. 0, or -1 with an exception (nothing written). */
static int record_into(PyObject *ctx, long long now, long long stamp, long long echo_stamp,
                       long long echo_age) {
    if (!PyTuple_CheckExact(ctx) || PyTuple_GET_SIZE(ctx) != 11) {
        PyErr_SetString(PyExc_TypeError, "record_state: ctx must be the 11-tuple of buffers");
        return -1;
    }
    PyObject *received = PyTuple_GET_ITEM(ctx, 0);
    if (!PyDict_Check(received)) {
        PyErr_SetString(PyExc_TypeError, "record_state: ctx[0] must be a Counter");
        return -1;
    }
    Hist age, rtt;
    Py_buffer arrival, mean;
    if (get_hist(ctx, 1, &age) != 0) return -1;
    if (get_hist(ctx, 5, &rtt) != 0) {
        release_hist(&age);
        return -1;
    }
    if (get_buffer(PyTuple_GET_ITEM(ctx, 9), &arrival, "q", A_SIZE) != 0) goto fail_hists;
    if (get_buffer(PyTuple_GET_ITEM(ctx, 10), &mean, "d", 1) != 0) {
        PyBuffer_Release(&arrival);
        goto fail_hists;
    }

    /* received["state"] += 1 (a Counter is a dict whose missing keys count 0) */
    PyObject *old = PyDict_GetItemWithError(received, str_state);
    PyObject *count = NULL;
    if (old == NULL && !PyErr_Occurred()) {
        count = PyLong_FromLong(1);
    } else if (old != NULL) {
        PyObject *one = PyLong_FromLong(1);
        count = one == NULL ? NULL : PyNumber_Add(old, one);
        Py_XDECREF(one);
    }
    if (count == NULL || PyDict_SetItem(received, str_state, count) != 0) {
        Py_XDECREF(count);
        PyBuffer_Release(&arrival);
        PyBuffer_Release(&mean);
        goto fail_hists;
    }
    Py_DECREF(count);

    /* Both operands are in [0, 2**63 - 1]: the differences cannot overflow. */
    hist_add(&age, now - stamp);
    if (echo_stamp != 0 && echo_stamp <= now && echo_age <= now - echo_stamp) {
        hist_add(&rtt, now - echo_stamp - echo_age);
    }
    long long *a = (long long *)arrival.buf;
    double *m = (double *)mean.buf;
    if (a[A_HAS]) {
        double dt = (double)(now - a[A_LAST]);
        m[0] = isnan(m[0]) ? dt : m[0] + 0.02 * (dt - m[0]);
    } else {
        a[A_FIRST] = now;
        a[A_HAS] = 1;
    }
    a[A_LAST] = now;

    PyBuffer_Release(&arrival);
    PyBuffer_Release(&mean);
    release_hist(&age);
    release_hist(&rtt);
    return 0;

fail_hists:
    release_hist(&age);
    release_hist(&rtt);
    return -1;
}

static PyObject *record_state(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError,
                        "record_state(ctx, now_ns, stamp_ns, echo_stamp_ns, echo_age_ns)");
        return NULL;
    }
    long long now, stamp, echo_stamp, echo_age;
    if (as_int64(args[1], &now) || as_int64(args[2], &stamp) || as_int64(args[3], &echo_stamp) ||
        as_int64(args[4], &echo_age)) {
        return NULL;
    }
    if (now < 0 || stamp < 0 || echo_stamp < 0 || echo_age < 0) {
        PyErr_SetString(PyExc_ValueError, "record_state: times must be >= 0");
        return NULL;
    }
    if (record_into(args[0], now, stamp, echo_stamp, echo_age) != 0) return NULL;
    Py_RETURN_NONE;
}

/* receive_state(ctx, data, now_ns) -> EEState | None: Link._on_state's accepting path in
 * one call. ctx = (peer_site, last_seq, stats_ctx): the peer's site name, an array('q')
 * holding the newest accepted state seq, and the record_state ctx of the incoming
 * direction. Returns the state when the payload is the canonical layout of a valid state
 * from peer_site with a seq above last_seq, after storing the seq and recording the
 * statistics; None otherwise, having changed nothing: Link then takes its Python path,
 * which decodes again and counts the drop with its reason. */
static PyObject *receive_state(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 3 || !PyTuple_CheckExact(args[0]) || PyTuple_GET_SIZE(args[0]) != 3) {
        PyErr_SetString(PyExc_TypeError,
                        "receive_state((peer_site, last_seq, stats_ctx), data, now_ns)");
        return NULL;
    }
    long long now;
    if (as_int64(args[2], &now) != 0) return NULL;
    if (now < 0) {
        PyErr_SetString(PyExc_ValueError, "receive_state: now_ns must be >= 0");
        return NULL;
    }
    PyObject *ctx = args[0];
    PyObject *peer = PyTuple_GET_ITEM(ctx, 0);
    Parsed parsed;
    int err = 0;
    PyObject *msg = parse_state(args[1], &parsed, &err);
    if (msg == NULL) {
        if (err) return NULL;
        Py_RETURN_NONE;
    }
    if (parsed.site != peer && PyUnicode_Compare(parsed.site, peer) != 0) {
        Py_DECREF(msg);
        if (PyErr_Occurred()) return NULL;
        Py_RETURN_NONE;
    }
    Py_buffer last;
    if (get_buffer(PyTuple_GET_ITEM(ctx, 1), &last, "q", 1) != 0) {
        Py_DECREF(msg);
        return NULL;
    }
    long long *last_seq = (long long *)last.buf;
    if (parsed.seq <= last_seq[0]) {
        PyBuffer_Release(&last);
        Py_DECREF(msg);
        Py_RETURN_NONE;
    }
    if (record_into(PyTuple_GET_ITEM(ctx, 2), now, parsed.stamp, parsed.echo_stamp,
                    parsed.echo_age) != 0) {
        PyBuffer_Release(&last);
        Py_DECREF(msg);
        return NULL;
    }
    last_seq[0] = parsed.seq;
    PyBuffer_Release(&last);
    return msg;
}

static PyMethodDef methods[] = {
    {"bind", (PyCFunction)(void (*)(void))bind, METH_FASTCALL,
     "bind(chart_type, no_chart, quaternion_tolerance, schema_version): set up check_state."},
    {"check_state", (PyCFunction)check_state, METH_O,
     "check_state(state): EEState.__post_init__ (see protocol/messages.py)."},
    {"bind_state", (PyCFunction)bind_state, METH_O,
     "bind_state(EEState): set up decode_state (after bind())."},
    {"decode_state", (PyCFunction)decode_state, METH_O,
     "decode_state(data) -> EEState | None: the canonical EEState layout, else None."},
    {"receive_state", (PyCFunction)(void (*)(void))receive_state, METH_FASTCALL,
     "receive_state((peer_site, last_seq, stats_ctx), data, now_ns) -> EEState | None: "
     "Link._on_state's accepting path (see protocol/link.py)."},
    {"record_state", (PyCFunction)(void (*)(void))record_state, METH_FASTCALL,
     "record_state(ctx, now_ns, stamp_ns, echo_stamp_ns, echo_age_ns): "
     "DirectionStats.record_state (see protocol/stats.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "protocol._native",
    "The per-message checks and statistics of protocol in C (see protocol/_native.c).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__native(void) {
    for (int k = 0; k < F_COUNT; k++) {
        field_keys[k] = PyUnicode_InternFromString(field_names[k]);
        if (field_keys[k] == NULL) return NULL;
    }
    str_local = PyUnicode_InternFromString("local");
    str_remote = PyUnicode_InternFromString("remote");
    str_state = PyUnicode_InternFromString("state");
    str_from_arrays = PyUnicode_InternFromString("_from_arrays");
    str_normalise = PyUnicode_InternFromString("_normalise");
    if (str_local == NULL || str_remote == NULL || str_state == NULL ||
        str_from_arrays == NULL || str_normalise == NULL) {
        return NULL;
    }
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && (PyModule_AddIntConstant(mod, "HIST_INTS", H_SIZE) != 0 ||
                        PyModule_AddIntConstant(mod, "ARRIVAL_INTS", A_SIZE) != 0)) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
