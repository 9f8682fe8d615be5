/*
 * telemap.robot._native: the impedance law of telemap.robot.law in C, and nothing else.
 *
 * A line-by-line port of the pure-Python reference impedance_law_python (robot/law.py);
 * tests/test_robot_native.py checks both give the same numbers on random inputs, limits
 * and singular poses included. It exists for speed only: in CPython every small numpy
 * operation costs about a microsecond and the law needs some thirty of them, which alone
 * would exceed the 50 µs budget of a 1 kHz tick on a slow machine. Only
 * telemap.robot.law.impedance_law and the controller call it.
 *
 * Plain C99 and the CPython API with the buffer protocol: no numpy headers. Any float64
 * buffer of the right shape is accepted, whatever its strides (Pinocchio hands out
 * column-major matrices). Bad arguments raise telemap.robot.errors.RobotError naming them;
 * nothing is written to `out` unless the whole law succeeded.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define NJ 7

/* The law's parameters, one structure built once per gains/limits pair by
 * telemap.robot.gains.LawParameters (.packed; the struct layout LAW_PARAMETERS there: 26
 * float64, native byte order, 208 bytes). Field by field: */
typedef struct {
    /* ImpedanceGains (GAINS_LAYOUT) */
    double kp;               /* translational stiffness k_p [N/m] */
    double kv;               /* translational damping k_v [N s/m] */
    double kpr;              /* rotational stiffness k_pr [N m/rad] */
    double kvr;              /* rotational damping k_vr [N m s/rad] */
    double k_null;           /* null-space posture stiffness [N m/rad] */
    double d_null;           /* null-space posture damping [N m s/rad] */
    double damping_lambda;   /* λ of the damped pseudo-inverse J Jᵀ + λ² I [-] */
    /* SafetyLimits (LIMITS_LAYOUT) */
    double torque_rate_max;  /* bound on |τ_k - τ_{k-1}| / dt [N m/s] */
    double ee_speed_max;     /* TCP speed limit v_max [m/s] */
    double force_max;        /* bound on ‖f[:3]‖ [N] */
    double moment_max;       /* bound on ‖f[3:]‖ [N m] */
    double brake_gain;       /* braking force per m/s above 0.8 v_max [N s/m] */
    double has_box;          /* 1.0: clamp x_d into [workspace_min, workspace_max]; 0.0: no box */
    double workspace_min[3]; /* lower corner of the box [m] (zeros without a box) */
    double workspace_max[3]; /* upper corner of the box [m] (zeros without a box) */
    double torque_max[NJ];   /* per-joint saturation |τ_i| <= τ_max,i [N m] */
} law_params;

/* Layout of the packed TCP state `ee` (CartesianState's buffer, robot/types.py). */
enum { EE_X = 0, EE_R = 3, EE_QUAT = 12, EE_TWIST = 16, EE_SIZE = 22 };
/* Layout of `out`: τ (7), the limited wrench f (6), the target position used (3). */
enum { OUT_TAU = 0, OUT_WRENCH = NJ, OUT_TARGET = NJ + 6, OUT_SIZE = NJ + 9 };

static PyObject *RobotError; /* telemap.robot.errors.RobotError, looked up at import */

/* Copy a float64 buffer of shape (rows, cols) (cols == 0: a vector of `rows`) into dst,
 * row-major. Returns 0, or -1 with RobotError set naming the argument. */
static int read_array(PyObject *obj, const char *name, Py_ssize_t rows, Py_ssize_t cols,
                      double *dst) {
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_RECORDS_RO) != 0) {
        PyErr_Clear();
        PyErr_Format(RobotError, "impedance: %s must be a float64 array, got %.100s", name,
                     Py_TYPE(obj)->tp_name);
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
            PyErr_Format(RobotError, "impedance: %s must be a float64 array of shape (%zd,)",
                         name, rows);
        } else {
            PyErr_Format(RobotError,
                         "impedance: %s must be a float64 array of shape (%zd, %zd)", name,
                         rows, cols);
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

/* Copy the law's parameters (a bytes-like object of exactly sizeof(law_params)). */
static int read_params(PyObject *obj, law_params *dst) {
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_SIMPLE) != 0) {
        PyErr_Clear();
        PyErr_Format(RobotError,
                     "impedance: params must be the bytes of telemap.robot.gains."
                     "LawParameters.packed, got %.100s", Py_TYPE(obj)->tp_name);
        return -1;
    }
    if (v.len != (Py_ssize_t)sizeof(law_params)) {
        PyErr_Format(RobotError,
                     "impedance: params must be %zd bytes (LawParameters.packed), got %zd",
                     (Py_ssize_t)sizeof(law_params), v.len);
        PyBuffer_Release(&v);
        return -1;
    }
    memcpy(dst, v.buf, sizeof(law_params));
    PyBuffer_Release(&v);
    return 0;
}

/* Factor that brings the norm of v down to bound (1 if already within). */
static double scale3(const double *v, double bound) {
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    return n > bound ? bound / n : 1.0;
}

/* Python's max(a, b) and min(a, b): a NaN in `a` propagates, as in law.py (fmax would hide
 * it and turn garbage into a plausible torque). */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* Rotation vector log(R)ᵛ of a row-major rotation matrix, ‖·‖ in [0, π], through the unit
 * quaternion (Shepperd's method picks its best-conditioned component): θ = 2 atan2(‖v‖, |w|),
 * axis = sign(w) v / ‖v‖. Accurate near 0 and near π, as pinocchio.log3 (the reference
 * law's log; they agree to rounding except at θ = π exactly, where either sign is right). */
static void log_so3(const double *R, double *out) {
    double tr = R[0] + R[4] + R[8], w, x, y, z, s;
    if (tr > 0) {
        s = 2.0 * sqrt(tr + 1.0);
        w = 0.25 * s;
        x = (R[7] - R[5]) / s;
        y = (R[2] - R[6]) / s;
        z = (R[3] - R[1]) / s;
    } else if (R[0] > R[4] && R[0] > R[8]) {
        s = 2.0 * sqrt(1.0 + R[0] - R[4] - R[8]);
        w = (R[7] - R[5]) / s;
        x = 0.25 * s;
        y = (R[1] + R[3]) / s;
        z = (R[2] + R[6]) / s;
    } else if (R[4] > R[8]) {
        s = 2.0 * sqrt(1.0 + R[4] - R[0] - R[8]);
        w = (R[2] - R[6]) / s;
        x = (R[1] + R[3]) / s;
        y = 0.25 * s;
        z = (R[5] + R[7]) / s;
    } else {
        s = 2.0 * sqrt(1.0 + R[8] - R[0] - R[4]);
        w = (R[3] - R[1]) / s;
        x = (R[2] + R[6]) / s;
        y = (R[5] + R[7]) / s;
        z = 0.25 * s;
    }
    if (w < 0) {
        w = -w;
        x = -x;
        y = -y;
        z = -z;
    }
    double n = sqrt(x * x + y * y + z * z);
    if (!(n > 0.0)) { /* the identity (or NaN: propagate it) */
        out[0] = out[1] = out[2] = n == 0.0 ? 0.0 : n;
        return;
    }
    double k = 2.0 * atan2(n, w) / n;
    out[0] = k * x;
    out[1] = k * y;
    out[2] = k * z;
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

/* Write n doubles into a writable float64 vector buffer of shape (n,). */
static int write_vector(PyObject *obj, const char *name, Py_ssize_t n, const double *src) {
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_RECORDS) != 0) {
        PyErr_Clear();
        PyErr_Format(RobotError, "impedance: %s must be a writable float64 array", name);
        return -1;
    }
    if (v.itemsize != 8 || v.format == NULL || strcmp(v.format, "d") != 0 || v.ndim != 1 ||
        v.shape[0] != n) {
        PyBuffer_Release(&v);
        PyErr_Format(RobotError,
                     "impedance: %s must be a writable float64 array of shape (%zd,)", name, n);
        return -1;
    }
    char *base = (char *)v.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        *(double *)(base + i * v.strides[0]) = src[i];
    }
    PyBuffer_Release(&v);
    return 0;
}

#define N_ARGS 14

/* impedance(params, q, dq, ee, J, bias, xd, vd, Rd | None, wd, q_null, tau_prev | None,
 *           dt_s, out) -> (rate, peak)
 *
 * The law of telemap.robot.law.impedance_law:
 *   params    LawParameters(gains, limits).packed: the law_params structure above;
 *   q, dq     joint positions [rad] and velocities [rad/s] (7,);
 *   ee        the packed TCP state (22,): x (3), R row-major (9), quaternion (4, not read),
 *             the twist J q̇ = [ẋ; ω] (6);
 *   J         the world-aligned TCP Jacobian (6, 7);
 *   bias      g(q) + c(q, q̇) [N m] (7,);
 *   xd, vd    target position [m] and velocity [m/s] (3,);
 *   Rd        target orientation (3, 3), or None for a free orientation (no k_pr term);
 *   wd        target angular velocity [rad/s] (3,);
 *   q_null    posture of the null-space task [rad] (7,);
 *   tau_prev  the previous command [N m] (7,), or None for no rate limit;
 *   dt_s      control period [s];
 *   out       (16,) receives τ [N m] (7), the limited wrench f [N, N m] (6) and the target
 *             position used, x_d clamped into the box [m] (3).
 * Returns (max_i |τ_i - τ_prev,i| / dt [N m/s] (0 without tau_prev), max_i |τ_i| [N m]).
 */
static PyObject *impedance(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != N_ARGS) {
        PyErr_Format(RobotError, "impedance() takes %d arguments (%zd given)", N_ARGS, nargs);
        return NULL;
    }
    law_params P;
    double q[NJ], dq[NJ], ee[EE_SIZE], J[6 * NJ], bias[NJ];
    double xd[3], vd[3], Rd[9], wd[3], qn[NJ], prev[NJ];
    int has_rd = args[8] != Py_None, has_prev = args[11] != Py_None;
    if (read_params(args[0], &P) || read_array(args[1], "q", NJ, 0, q) ||
        read_array(args[2], "dq", NJ, 0, dq) || read_array(args[3], "ee", EE_SIZE, 0, ee) ||
        read_array(args[4], "J", 6, NJ, J) || read_array(args[5], "bias", NJ, 0, bias) ||
        read_array(args[6], "target_position_m", 3, 0, xd) ||
        read_array(args[7], "target_linear_velocity", 3, 0, vd) ||
        (has_rd && read_array(args[8], "target_rotation", 3, 3, Rd)) ||
        read_array(args[9], "target_angular_velocity", 3, 0, wd) ||
        read_array(args[10], "q_null", NJ, 0, qn) ||
        (has_prev && read_array(args[11], "tau_prev", NJ, 0, prev))) {
        return NULL;
    }
    double dt = PyFloat_AsDouble(args[12]);
    if (dt == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        PyErr_Format(RobotError, "impedance: dt_s must be a number, got %.100s",
                     Py_TYPE(args[12])->tp_name);
        return NULL;
    }
    if (!(dt > 0.0 && isfinite(dt))) {
        PyErr_Format(RobotError, "impedance: dt_s must be finite and > 0 s, got %R", args[12]);
        return NULL;
    }
    const double *x = ee + EE_X, *R = ee + EE_R, *tw = ee + EE_TWIST;
    double o[OUT_SIZE]; /* everything is computed here and written to `out` at the end */
    double *tau = o + OUT_TAU, *f = o + OUT_WRENCH, *t = o + OUT_TARGET;

    /* Translational wrench, with the speed and force limits (same order as law.py). */
    for (int i = 0; i < 3; i++) t[i] = xd[i];
    if (P.has_box != 0.0) {
        for (int i = 0; i < 3; i++) {
            t[i] = py_min(py_max(t[i], P.workspace_min[i]), P.workspace_max[i]);
        }
    }
    double vmax = P.ee_speed_max, fmax_n = P.force_max;
    double s = scale3(vd, vmax);
    double d[3] = {vd[0] * s, vd[1] * s, vd[2] * s};
    for (int i = 0; i < 3; i++) f[i] = P.kp * (t[i] - x[i]);
    s = scale3(f, fmax_n);
    for (int i = 0; i < 3; i++) f[i] = f[i] * s + P.kv * (d[i] - tw[i]);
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
            double brake = P.brake_gain * (speed - 0.8 * vmax);
            for (int i = 0; i < 3; i++) f[i] = f[i] - brake * u[i];
        }
    }
    s = scale3(f, fmax_n);
    for (int i = 0; i < 3; i++) f[i] *= s;

    /* Rotational wrench: k_pr log(R_d Rᵀ) + k_vr (ω_d - ω), bounded in norm. */
    double *m = f + 3;
    for (int i = 0; i < 3; i++) m[i] = P.kvr * (wd[i] - tw[3 + i]);
    if (has_rd) {
        double E[9], e[3];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) {
                E[i * 3 + j] = Rd[i * 3] * R[j * 3] + Rd[i * 3 + 1] * R[j * 3 + 1] +
                               Rd[i * 3 + 2] * R[j * 3 + 2];
            }
        }
        log_so3(E, e);
        for (int i = 0; i < 3; i++) m[i] = m[i] + P.kpr * e[i];
    }
    s = scale3(m, P.moment_max);
    for (int i = 0; i < 3; i++) m[i] *= s;

    /* τ = Jᵀ (f - (J Jᵀ + λ² I)⁻¹ J τ_p) + τ_p + g + c, τ_p the posture torque. */
    double raw[NJ];
    if (P.k_null > 0.0 || P.d_null > 0.0) {
        double tp[NJ], A[36], y[6];
        for (int k = 0; k < NJ; k++) tp[k] = (qn[k] - q[k]) * P.k_null - P.d_null * dq[k];
        double lam2 = P.damping_lambda * P.damping_lambda;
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
            PyErr_SetString(RobotError,
                            "impedance: J Jᵀ + λ² I is singular (damping_lambda = 0 at a "
                            "singular pose): give ImpedanceGains a damping_lambda > 0");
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
    double rate = 0.0, peak = 0.0, step = P.torque_rate_max * dt;
    for (int k = 0; k < NJ; k++) {
        double v = raw[k] + bias[k];
        if (has_prev) v = py_max(py_min(v, prev[k] + step), prev[k] - step);
        v = py_max(py_min(v, P.torque_max[k]), -P.torque_max[k]);
        tau[k] = v;
        if (has_prev && fabs(v - prev[k]) > rate) rate = fabs(v - prev[k]);
        if (fabs(v) > peak) peak = fabs(v);
    }
    if (write_vector(args[13], "out", OUT_SIZE, o)) return NULL;
    return Py_BuildValue("(dd)", rate / dt, peak);
}

static PyMethodDef methods[] = {
    {"impedance", (PyCFunction)(void (*)(void))impedance, METH_FASTCALL,
     "impedance(params, q, dq, ee, J, bias, xd, vd, Rd, wd, q_null, tau_prev, dt_s, out) "
     "-> (rate, peak)\n\n"
     "The law of telemap.robot.law.impedance_law; out (16,) receives tau, f and the target "
     "used. Call it through telemap.robot.law."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "telemap.robot._native",
    "The impedance law of telemap.robot.law in C (robot/law.py has the reference).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__native(void) {
    PyObject *errors = PyImport_ImportModule("telemap.robot.errors");
    if (errors == NULL) return NULL;
    RobotError = PyObject_GetAttrString(errors, "RobotError");
    Py_DECREF(errors);
    if (RobotError == NULL) return NULL;
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL &&
        (PyModule_AddIntConstant(mod, "PARAMS_SIZE", (long)sizeof(law_params)) != 0 ||
         PyModule_AddIntConstant(mod, "OUT_SIZE", OUT_SIZE) != 0 ||
         PyModule_AddIntConstant(mod, "EE_SIZE", EE_SIZE) != 0)) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
