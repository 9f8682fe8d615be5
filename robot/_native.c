/*
 * robot._native: the per-tick arithmetic of the impedance controller in C.
 *
 * This is a line-by-line port of the pure-Python reference in robot/law.py
 * (impedance_law_python, CartesianState.from_model); tests/test_robot_native.py checks both
 * give the same numbers on random inputs, limits and singular poses included. It exists
 * for speed only: in CPython every small numpy operation costs about a microsecond,
 * and the law needs some thirty of them, which alone would exceed the 50 µs budget of a
 * 1 kHz tick on a slow machine. Here the whole law is about two microseconds, most of it
 * argument parsing.
 *
 * Plain C99 and the CPython API with the buffer protocol: no numpy headers, no other
 * dependency. Any float64 buffer of the right shape is accepted, whatever its strides
 * (Pinocchio hands out column-major matrices).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#define NJ 7
#define PI 3.14159265358979323846

/* Index into P: ImpedanceGains.packed (7 values) then SafetyLimits.packed (19 values). */
enum {
    P_GAINS = 7, P_LIMITS = 19,
    P_KP = 0, P_KV, P_KPR, P_KVR, P_KNULL, P_DNULL, P_LAMBDA,
    P_RATE, P_VMAX, P_FMAX, P_MMAX, P_BRAKE, P_HAS_BOX,
    P_LO, P_HI = P_LO + 3, P_TMAX = P_HI + 3, P_COUNT = P_TMAX + NJ
};
/* Layout of the packed TCP state (CartesianState's buffer). */
enum { EE_X = 0, EE_R = 3, EE_QUAT = 12, EE_TWIST = 16, EE_SIZE = 22 };
typedef char p_count_matches_the_packed_sizes[(P_COUNT == P_GAINS + P_LIMITS) ? 1 : -1];

/* Copy a tuple or list of n numbers into dst. */
static int read_sequence(PyObject *obj, const char *name, Py_ssize_t n, double *dst) {
    if (PySequence_Fast_GET_SIZE(obj) != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd numbers, got %zd", name, n,
                     PySequence_Fast_GET_SIZE(obj));
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(obj);
    for (Py_ssize_t i = 0; i < n; i++) {
        dst[i] = PyFloat_AsDouble(items[i]);
        if (dst[i] == -1.0 && PyErr_Occurred()) {
            PyErr_Format(PyExc_TypeError, "%s: item %zd is not a number", name, i);
            return -1;
        }
    }
    return 0;
}

/* Copy a float64 buffer of shape (rows, cols) (cols == 0: a vector of `rows`) into dst,
 * row-major. Returns 0, or -1 with a Python exception set naming the argument. */
static int read_array(PyObject *obj, const char *name, Py_ssize_t rows, Py_ssize_t cols,
                      double *dst) {
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_RECORDS_RO) != 0) {
        PyErr_Clear();
        if (cols == 0 && (PyTuple_Check(obj) || PyList_Check(obj))) {
            return read_sequence(obj, name, rows, dst);  /* e.g. a decoded message's tuple */
        }
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 array", name);
        return -1;
    }
    int ok = v.itemsize == 8 && v.format != NULL && strcmp(v.format, "d") == 0;
    if (ok && cols == 0) {
        ok = v.ndim == 1 && v.shape[0] == rows;
    } else if (ok) {
        ok = v.ndim == 2 && v.shape[0] == rows && v.shape[1] == cols;
    }
    if (!ok) {
        PyBuffer_Release(&v);
        if (cols == 0) {
            PyErr_Format(PyExc_ValueError, "%s: expected a float64 array of shape (%zd,)",
                         name, rows);
        } else {
            PyErr_Format(PyExc_ValueError, "%s: expected a float64 array of shape (%zd, %zd)",
                         name, rows, cols);
        }
        return -1;
    }
    const char *base = (const char *)v.buf;
    if (cols == 0) {
        for (Py_ssize_t i = 0; i < rows; i++) {
            dst[i] = *(const double *)(base + i * v.strides[0]);
        }
    } else {
        for (Py_ssize_t i = 0; i < rows; i++) {
            for (Py_ssize_t j = 0; j < cols; j++) {
                dst[i * cols + j] = *(const double *)(base + i * v.strides[0] + j * v.strides[1]);
            }
        }
    }
    PyBuffer_Release(&v);
    return 0;
}

/* Write n doubles into a writable float64 vector buffer of shape (n,). */
static int write_vector(PyObject *obj, const char *name, Py_ssize_t n, const double *src) {
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_RECORDS) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a writable float64 array", name);
        return -1;
    }
    if (v.itemsize != 8 || v.format == NULL || strcmp(v.format, "d") != 0 || v.ndim != 1 ||
        v.shape[0] != n) {
        PyBuffer_Release(&v);
        PyErr_Format(PyExc_ValueError, "%s: expected a writable float64 array of shape (%zd,)",
                     name, n);
        return -1;
    }
    char *base = (char *)v.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        *(double *)(base + i * v.strides[0]) = src[i];
    }
    PyBuffer_Release(&v);
    return 0;
}

/* Factor that brings the norm of v down to bound (1 if already within). */
static double scale3(const double *v, double bound) {
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    return n > bound ? bound / n : 1.0;
}

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* Python's max(a, b) and min(a, b): a NaN in `a` propagates, as in law.py (fmax would hide
 * it and turn garbage into a plausible torque). */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* Rotation vector of a row-major rotation matrix, as robot.rotations.log_so3_tuple. */
static void log_so3(const double *R, double *out) {
    double cos_t = clamp((R[0] + R[4] + R[8] - 1.0) * 0.5, -1.0, 1.0);
    double theta = acos(cos_t);
    double vx = R[7] - R[5], vy = R[2] - R[6], vz = R[3] - R[1];
    if (theta < 1e-6) {
        out[0] = 0.5 * vx;
        out[1] = 0.5 * vy;
        out[2] = 0.5 * vz;
        return;
    }
    if (PI - theta < 1e-4) {
        /* R ≈ 2 a aᵀ - I: the axis from the column of the largest diagonal entry. */
        int k = 0;
        if (R[4] > R[0]) k = 1;
        if (R[8] > R[k * 4]) k = 2;
        double a[3] = {R[k], R[3 + k], R[6 + k]};
        a[k] += 1.0;
        double n = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        double ax = a[0] / n, ay = a[1] / n, az = a[2] / n;
        if (ax * vx + ay * vy + az * vz < 0) {
            ax = -ax;
            ay = -ay;
            az = -az;
        }
        out[0] = theta * ax;
        out[1] = theta * ay;
        out[2] = theta * az;
        return;
    }
    double s = theta / (2.0 * sin(theta));
    out[0] = s * vx;
    out[1] = s * vy;
    out[2] = s * vz;
}

/* Solve A x = b (6x6, row-major, overwritten) by Gaussian elimination with partial
 * pivoting. Returns -1 if A is singular. */
static int solve6(double *A, double *b) {
    for (int c = 0; c < 6; c++) {
        int p = c;
        for (int r = c + 1; r < 6; r++) {
            if (fabs(A[r * 6 + c]) > fabs(A[p * 6 + c])) p = r;
        }
        if (A[p * 6 + c] == 0.0) return -1;
        if (p != c) {
            for (int j = 0; j < 6; j++) {
                double t = A[c * 6 + j];
                A[c * 6 + j] = A[p * 6 + j];
                A[p * 6 + j] = t;
            }
            double t = b[c];
            b[c] = b[p];
            b[p] = t;
        }
        for (int r = c + 1; r < 6; r++) {
            double f = A[r * 6 + c] / A[c * 6 + c];
            if (f == 0.0) continue;
            for (int j = c; j < 6; j++) A[r * 6 + j] -= f * A[c * 6 + j];
            b[r] -= f * b[c];
        }
    }
    for (int r = 5; r >= 0; r--) {
        double s = b[r];
        for (int j = r + 1; j < 6; j++) s -= A[r * 6 + j] * b[j];
        b[r] = s / A[r * 6 + r];
    }
    return 0;
}

/* impedance(q, dq, ee, J, bias, xd, vd, Rd | None, wd, q_null, tau_prev | None, dt_s,
 *           gains, limits, out_tau, out_wrench, out_target | None) -> (rate, peak)
 *
 * The law of robot.law.impedance_law. ee is the TCP state packed by observe() (x, R, the
 * quaternion, J q̇), bias is g(q) + c(q, q̇). Writes τ (7,), the limited wrench f (6,) and,
 * if given, the target position actually used (x_d clamped into the workspace box) (3,);
 * returns (max_i |τ_i - τ_prev,i| / dt [N m/s] (0 without tau_prev), max_i |τ_i| [N m]).
 */
static PyObject *impedance(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 17) {
        PyErr_Format(PyExc_TypeError, "impedance() takes 17 arguments (%zd given)", nargs);
        return NULL;
    }
    double q[NJ], dq[NJ], ee[EE_SIZE], J[6 * NJ], bias[NJ];
    double xd[3], vd[3], Rd[9], wd[3], qn[NJ], prev[NJ], P[P_COUNT];
    int has_rd = args[7] != Py_None, has_prev = args[10] != Py_None;
    if (read_array(args[0], "q", NJ, 0, q) || read_array(args[1], "dq", NJ, 0, dq) ||
        read_array(args[2], "ee", EE_SIZE, 0, ee) || read_array(args[3], "J", 6, NJ, J) ||
        read_array(args[4], "bias", NJ, 0, bias) ||
        read_array(args[5], "target_position_m", 3, 0, xd) ||
        read_array(args[6], "target_linear_velocity", 3, 0, vd) ||
        (has_rd && read_array(args[7], "target_rotation", 3, 3, Rd)) ||
        read_array(args[8], "target_angular_velocity", 3, 0, wd) ||
        read_array(args[9], "q_null", NJ, 0, qn) ||
        (has_prev && read_array(args[10], "tau_prev", NJ, 0, prev)) ||
        read_array(args[12], "gains.packed", P_GAINS, 0, P) ||
        read_array(args[13], "limits.packed", P_LIMITS, 0, P + P_GAINS)) {
        return NULL;
    }
    const double *x = ee + EE_X, *R = ee + EE_R, *tw = ee + EE_TWIST;
    double dt = PyFloat_AsDouble(args[11]);
    if (dt == -1.0 && PyErr_Occurred()) return NULL;

    /* Translational wrench, with the speed and force limits (same order as law.py). */
    double t[3] = {xd[0], xd[1], xd[2]};
    if (P[P_HAS_BOX] != 0.0) {
        for (int i = 0; i < 3; i++) t[i] = py_min(py_max(t[i], P[P_LO + i]), P[P_HI + i]);
    }
    double vmax = P[P_VMAX], fmax_n = P[P_FMAX];
    double s = scale3(vd, vmax);
    double d[3] = {vd[0] * s, vd[1] * s, vd[2] * s};
    double f[6];
    for (int i = 0; i < 3; i++) f[i] = P[P_KP] * (t[i] - x[i]);
    s = scale3(f, fmax_n);
    for (int i = 0; i < 3; i++) f[i] = f[i] * s + P[P_KV] * (d[i] - tw[i]);
    double speed = sqrt(tw[0] * tw[0] + tw[1] * tw[1] + tw[2] * tw[2]);
    if (speed > 0.5 * vmax) {
        double u[3] = {tw[0] / speed, tw[1] / speed, tw[2] / speed};
        double along = f[0] * u[0] + f[1] * u[1] + f[2] * u[2];
        if (along > 0.0) {
            double keep = py_min(1.0, py_max(0.0, (0.8 * vmax - speed) / (0.3 * vmax)));
            double cut = (1.0 - keep) * along;
            for (int i = 0; i < 3; i++) f[i] = f[i] - cut * u[i];
        }
        if (speed > 0.8 * vmax) {
            double brake = P[P_BRAKE] * (speed - 0.8 * vmax);
            for (int i = 0; i < 3; i++) f[i] = f[i] - brake * u[i];
        }
    }
    s = scale3(f, fmax_n);
    for (int i = 0; i < 3; i++) f[i] *= s;

    /* Rotational wrench: k_pr log(R_d Rᵀ) + k_vr (ω_d - ω), bounded in norm. */
    double *m = f + 3;
    for (int i = 0; i < 3; i++) m[i] = P[P_KVR] * (wd[i] - tw[3 + i]);
    if (has_rd) {
        double E[9], e[3];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                E[i * 3 + j] = Rd[i * 3] * R[j * 3] + Rd[i * 3 + 1] * R[j * 3 + 1] +
                               Rd[i * 3 + 2] * R[j * 3 + 2];
            }
        }
        log_so3(E, e);
        for (int i = 0; i < 3; i++) m[i] = m[i] + P[P_KPR] * e[i];
    }
    s = scale3(m, P[P_MMAX]);
    for (int i = 0; i < 3; i++) m[i] *= s;

    /* τ = Jᵀ (f - (J Jᵀ + λ² I)⁻¹ J τ_p) + τ_p + g + c, τ_p the posture torque. */
    double raw[NJ];
    if (P[P_KNULL] > 0.0 || P[P_DNULL] > 0.0) {
        double tp[NJ], A[36], y[6];
        for (int k = 0; k < NJ; k++) tp[k] = (qn[k] - q[k]) * P[P_KNULL] - P[P_DNULL] * dq[k];
        double lam2 = P[P_LAMBDA] * P[P_LAMBDA];
        for (int i = 0; i < 6; i++) {
            for (int j = 0; j < 6; j++) {
                double acc = 0.0;
                for (int k = 0; k < NJ; k++) acc += J[i * NJ + k] * J[j * NJ + k];
                A[i * 6 + j] = acc + (i == j ? lam2 : 0.0);
            }
            double acc = 0.0;
            for (int k = 0; k < NJ; k++) acc += J[i * NJ + k] * tp[k];
            y[i] = acc;
        }
        if (solve6(A, y) != 0) {
            PyErr_SetString(PyExc_ArithmeticError,
                            "impedance: J Jᵀ + λ² I is singular (damping_lambda = 0 at a "
                            "singular pose)");
            return NULL;
        }
        for (int k = 0; k < NJ; k++) {
            double acc = 0.0;
            for (int i = 0; i < 6; i++) acc += J[i * NJ + k] * (f[i] - y[i]);
            raw[k] = acc + tp[k];
        }
    } else {
        for (int k = 0; k < NJ; k++) {
            double acc = 0.0;
            for (int i = 0; i < 6; i++) acc += J[i * NJ + k] * f[i];
            raw[k] = acc;
        }
    }

    /* Rate limit around τ_prev, then saturation (saturation always wins). */
    double tau[NJ], rate = 0.0, peak = 0.0, step = P[P_RATE] * dt;
    for (int k = 0; k < NJ; k++) {
        double v = raw[k] + bias[k];
        if (has_prev) v = py_max(py_min(v, prev[k] + step), prev[k] - step);
        v = py_max(py_min(v, P[P_TMAX + k]), -P[P_TMAX + k]);
        tau[k] = v;
        if (has_prev && fabs(v - prev[k]) > rate) rate = fabs(v - prev[k]);
        if (fabs(v) > peak) peak = fabs(v);
    }
    if (write_vector(args[14], "out_tau", NJ, tau) || write_vector(args[15], "out_wrench", 6, f) ||
        (args[16] != Py_None && write_vector(args[16], "out_target", 3, t))) {
        return NULL;
    }
    return Py_BuildValue("(dd)", rate / dt, peak);
}

/* observe(H, J, dq, out) -> speed
 *
 * Packs the TCP state into out (22,) from the pose H (4x4), the Jacobian J (6x7) and q̇:
 * x (3), R row-major (9), the unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method,
 * as robot.rotations.quat_from_matrix), ẋ (3), ω (3) = J q̇. Returns ‖ẋ‖ [m/s].
 */
static PyObject *observe(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "observe() takes 4 arguments (%zd given)", nargs);
        return NULL;
    }
    double o[EE_SIZE], H[16], J[6 * NJ], dq[NJ];
    if (read_array(args[0], "H", 4, 4, H) || read_array(args[1], "J", 6, NJ, J) ||
        read_array(args[2], "dq", NJ, 0, dq)) {
        return NULL;
    }
    double *R = o + EE_R, *qt = o + EE_QUAT, *v = o + EE_TWIST;
    for (int i = 0; i < 3; i++) {
        o[EE_X + i] = H[i * 4 + 3];
        for (int j = 0; j < 3; j++) R[i * 3 + j] = H[i * 4 + j];
    }
    for (int i = 0; i < 6; i++) {
        double acc = 0.0;
        for (int k = 0; k < NJ; k++) acc += J[i * NJ + k] * dq[k];
        v[i] = acc;
    }
    double tr = R[0] + R[4] + R[8], s;
    if (tr > 0) {
        s = 2.0 * sqrt(tr + 1.0);
        qt[0] = 0.25 * s;
        qt[1] = (R[7] - R[5]) / s;
        qt[2] = (R[2] - R[6]) / s;
        qt[3] = (R[3] - R[1]) / s;
    } else if (R[0] > R[4] && R[0] > R[8]) {
        s = 2.0 * sqrt(1.0 + R[0] - R[4] - R[8]);
        qt[0] = (R[7] - R[5]) / s;
        qt[1] = 0.25 * s;
        qt[2] = (R[1] + R[3]) / s;
        qt[3] = (R[2] + R[6]) / s;
    } else if (R[4] > R[8]) {
        s = 2.0 * sqrt(1.0 + R[4] - R[0] - R[8]);
        qt[0] = (R[2] - R[6]) / s;
        qt[1] = (R[1] + R[3]) / s;
        qt[2] = 0.25 * s;
        qt[3] = (R[5] + R[7]) / s;
    } else {
        s = 2.0 * sqrt(1.0 + R[8] - R[0] - R[4]);
        qt[0] = (R[3] - R[1]) / s;
        qt[1] = (R[2] + R[6]) / s;
        qt[2] = (R[5] + R[7]) / s;
        qt[3] = 0.25 * s;
    }
    double n = sqrt(qt[0] * qt[0] + qt[1] * qt[1] + qt[2] * qt[2] + qt[3] * qt[3]);
    if (qt[0] < 0) n = -n;
    for (int i = 0; i < 4; i++) qt[i] /= n;
    if (write_vector(args[3], "out", EE_SIZE, o)) return NULL;
    return PyFloat_FromDouble(sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]));
}

/* target(position_m, linear_velocity | None, quat_wxyz | None, angular_velocity | None,
 *        out) -> has_orientation
 *
 * Validates and packs a CartesianTarget into out (22,): x_d (3), ẋ_d (3), ω_d (3), the
 * normalised quaternion (4) and R_d row-major (9) (robot.rotations.matrix_from_quat).
 * Missing velocities are zero. Raises ValueError naming the problem: a non-finite value,
 * or a quaternion whose norm is not within (0.5, 1.5).
 */
static PyObject *target(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "target() takes 5 arguments (%zd given)", nargs);
        return NULL;
    }
    double o[22] = {0.0};
    double *qt = o + 9, *R = o + 13;
    int has_q = args[2] != Py_None;
    if (read_array(args[0], "position_m", 3, 0, o) ||
        (args[1] != Py_None && read_array(args[1], "linear_velocity", 3, 0, o + 3)) ||
        (args[3] != Py_None && read_array(args[3], "angular_velocity", 3, 0, o + 6)) ||
        (has_q && read_array(args[2], "quat_wxyz", 4, 0, qt))) {
        return NULL;
    }
    static const char *names[] = {"position_m", "linear_velocity", "angular_velocity",
                                  "quat_wxyz"};
    for (int i = 0; i < (has_q ? 13 : 9); i++) {
        if (!isfinite(o[i])) {
            PyErr_Format(PyExc_ValueError, "%s: values must be finite", names[i / 3 < 3 ? i / 3 : 3]);
            return NULL;
        }
    }
    if (has_q) {
        double n = sqrt(qt[0] * qt[0] + qt[1] * qt[1] + qt[2] * qt[2] + qt[3] * qt[3]);
        if (!(n > 0.5 && n < 1.5)) {
            char msg[120];
            snprintf(msg, sizeof msg, "quat_wxyz: quaternion (w, x, y, z) norm %.3f is not ≈ 1",
                     n);
            PyErr_SetString(PyExc_ValueError, msg);
            return NULL;
        }
        for (int i = 0; i < 4; i++) qt[i] /= n;
        double w = qt[0], x = qt[1], y = qt[2], z = qt[3];
        R[0] = 1 - 2 * (y * y + z * z);
        R[1] = 2 * (x * y - z * w);
        R[2] = 2 * (x * z + y * w);
        R[3] = 2 * (x * y + z * w);
        R[4] = 1 - 2 * (x * x + z * z);
        R[5] = 2 * (y * z - x * w);
        R[6] = 2 * (x * z - y * w);
        R[7] = 2 * (y * z + x * w);
        R[8] = 1 - 2 * (x * x + y * y);
    }
    if (write_vector(args[4], "out", 22, o)) return NULL;
    return PyBool_FromLong(has_q);
}

static PyMethodDef methods[] = {
    {"impedance", (PyCFunction)(void (*)(void))impedance, METH_FASTCALL,
     "impedance(q, dq, ee, J, bias, xd, vd, Rd, wd, q_null, tau_prev, dt_s, gains, limits, "
     "out_tau, out_wrench, out_target) -> (rate, peak)\n\n"
     "The law of robot.law.impedance_law (ee packed by observe, bias = g + c)."},
    {"observe", (PyCFunction)(void (*)(void))observe, METH_FASTCALL,
     "observe(H, J, dq, out) -> speed: pack x, R, quaternion and J dq into out (22,)."},
    {"target", (PyCFunction)(void (*)(void))target, METH_FASTCALL,
     "target(position_m, linear_velocity, quat_wxyz, angular_velocity, out) -> bool: "
     "validate and pack a CartesianTarget into out (22,)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "robot._native",
    "The impedance law of robot.law in C (see robot/law.py for the reference).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__native(void) {
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && (PyModule_AddIntConstant(mod, "GAINS_COUNT", P_GAINS) != 0 ||
                        PyModule_AddIntConstant(mod, "LIMITS_COUNT", P_LIMITS) != 0)) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
