/* Compiled step loop of decel_drag_ros.forecast (optional C extension).
 *
 * The same adaptive Dormand-Prince 5(4) steps as forecast._steps_python, operation for
 * operation, on Eqs. 19-20 with the drag law F_D = f_i (V/V_i)^beta (Eqs. 1, 9):
 *
 *     dV/dt = (W cos(theta) - F_D(V)) / (m + rho v_chute)        (Eq. 20)
 *     dtheta/dt = -g sin(theta) / V                              (Eq. 19)
 *     dh/dt = -V cos(theta),   dx/dt = V sin(theta)
 *
 * forecast.forecast() uses it when it was built and falls back to the Python loop otherwise;
 * both return the accepted steps for the same dense output. SI units throughout.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Dormand & Prince (1980) 5(4) tableau, FSAL */
static const double A21 = 1.0 / 5;
static const double A31 = 3.0 / 40, A32 = 9.0 / 40;
static const double A41 = 44.0 / 45, A42 = -56.0 / 15, A43 = 32.0 / 9;
static const double A51 = 19372.0 / 6561, A52 = -25360.0 / 2187, A53 = 64448.0 / 6561,
                    A54 = -212.0 / 729;
static const double A61 = 9017.0 / 3168, A62 = -355.0 / 33, A63 = 46732.0 / 5247,
                    A64 = 49.0 / 176, A65 = -5103.0 / 18656;
static const double B1 = 35.0 / 384, B3 = 500.0 / 1113, B4 = 125.0 / 192,
                    B5 = -2187.0 / 6784, B6 = 11.0 / 84;
static const double E1 = 71.0 / 57600, E3 = -71.0 / 16695, E4 = 71.0 / 1920,
                    E5 = -17253.0 / 339200, E6 = 22.0 / 525, E7 = -1.0 / 40;

typedef struct {
    double f_i, inv_v_i, beta, w, g, inv_m;
} Problem;

/* Right-hand side; returns 0 if the stage left the domain (V <= 0) or the drag overflowed. */
static int rhs(const Problem *p, double v, double th, double k[4])
{
    if (!(v > 0.0))
        return 0;
    double s = sin(th), c = cos(th);
    double ratio = pow(v * p->inv_v_i, p->beta);
    if (!isfinite(ratio))   /* Python's float ** raises OverflowError here */
        return 0;
    k[0] = (p->w * c - p->f_i * ratio) * p->inv_m;
    k[1] = -p->g * s / v;
    k[2] = -v * c;
    k[3] = v * s;
    return 1;
}

typedef struct {
    double *data;
    Py_ssize_t size, capacity;
} Buffer;

static int append(Buffer *b, const double *values, Py_ssize_t n)
{
    if (b->size + n > b->capacity) {
        Py_ssize_t capacity = b->capacity ? b->capacity : 256;
        while (capacity < b->size + n)
            capacity *= 2;
        double *data = realloc(b->data, (size_t)capacity * sizeof(double));
        if (data == NULL)
            return 0;
        b->data = data;
        b->capacity = capacity;
    }
    memcpy(b->data + b->size, values, (size_t)n * sizeof(double));
    b->size += n;
    return 1;
}

static PyObject *as_bytes(const Buffer *b)
{
    return PyBytes_FromStringAndSize((const char *)b->data, b->size * (Py_ssize_t)sizeof(double));
}

static PyObject *steps(PyObject *self, PyObject *args)
{
    Problem p;
    double v, th, k1[4], end, dt, output_dt, v_scale, th_scale, rtol, v_eq, v_tol, a_tol;
    int settling;
    long max_steps;
    if (!PyArg_ParseTuple(args, "dddddddd(dddd)ddddddpdddl", &p.f_i, &p.inv_v_i, &p.beta, &p.w,
                          &p.g, &p.inv_m, &v, &th, &k1[0], &k1[1], &k1[2], &k1[3], &end, &dt,
                          &output_dt, &v_scale, &th_scale, &rtol, &settling, &v_eq, &v_tol,
                          &a_tol, &max_steps))
        return NULL;
    Buffer t_olds = {0}, dts = {0}, y_olds = {0}, stages = {0};
    double t = 0.0, h = 0.0, x = 0.0;
    long n = 0;
    int ok = 1;
    while (t < end && n < max_steps) {
        n++;
        if (t + dt > end)
            dt = end - t;
        double k2[4], k3[4], k4[4], k5[4], k6[4], k7[4];
        if (!(rhs(&p, v + dt * A21 * k1[0], th + dt * A21 * k1[1], k2)
              && rhs(&p, v + dt * (A31 * k1[0] + A32 * k2[0]),
                     th + dt * (A31 * k1[1] + A32 * k2[1]), k3)
              && rhs(&p, v + dt * (A41 * k1[0] + A42 * k2[0] + A43 * k3[0]),
                     th + dt * (A41 * k1[1] + A42 * k2[1] + A43 * k3[1]), k4)
              && rhs(&p, v + dt * (A51 * k1[0] + A52 * k2[0] + A53 * k3[0] + A54 * k4[0]),
                     th + dt * (A51 * k1[1] + A52 * k2[1] + A53 * k3[1] + A54 * k4[1]), k5)
              && rhs(&p, v + dt * (A61 * k1[0] + A62 * k2[0] + A63 * k3[0] + A64 * k4[0]
                                   + A65 * k5[0]),
                     th + dt * (A61 * k1[1] + A62 * k2[1] + A63 * k3[1] + A64 * k4[1]
                                + A65 * k5[1]), k6))) {
            dt *= 0.25;   /* a trial stage left the domain: smaller step */
            continue;
        }
        double v_new = v + dt * (B1 * k1[0] + B3 * k3[0] + B4 * k4[0] + B5 * k5[0] + B6 * k6[0]);
        double th_new = th + dt * (B1 * k1[1] + B3 * k3[1] + B4 * k4[1] + B5 * k5[1] + B6 * k6[1]);
        if (!rhs(&p, v_new, th_new, k7)) {
            dt *= 0.25;
            continue;
        }
        double err_v = dt * (E1 * k1[0] + E3 * k3[0] + E4 * k4[0] + E5 * k5[0] + E6 * k6[0]
                             + E7 * k7[0]);
        double err_t = dt * (E1 * k1[1] + E3 * k3[1] + E4 * k4[1] + E5 * k5[1] + E6 * k6[1]
                             + E7 * k7[1]);
        double err = fmax(fabs(err_v) / (v_scale + rtol * fabs(v_new)),
                          fabs(err_t) / (th_scale + rtol * fabs(th_new)));
        if (err > 1.0) {
            dt *= fmax(0.2, 0.9 * pow(err, -0.2));
            continue;
        }
        double y[4] = {v, th, h, x};
        ok = append(&t_olds, &t, 1) && append(&dts, &dt, 1) && append(&y_olds, y, 4)
             && append(&stages, k1, 4) && append(&stages, k2, 4) && append(&stages, k3, 4)
             && append(&stages, k4, 4) && append(&stages, k5, 4) && append(&stages, k6, 4)
             && append(&stages, k7, 4);
        if (!ok)
            break;
        h += dt * (B1 * k1[2] + B3 * k3[2] + B4 * k4[2] + B5 * k5[2] + B6 * k6[2]);
        x += dt * (B1 * k1[3] + B3 * k3[3] + B4 * k4[3] + B5 * k5[3] + B6 * k6[3]);
        t += dt;
        v = v_new;
        th = th_new;
        memcpy(k1, k7, sizeof k1);
        if (settling && fabs(v - v_eq) <= v_tol && fabs(k7[0]) <= a_tol) {
            /* settled inside this step: finish at the next output point */
            settling = 0;
            end = fmin(end, output_dt * ceil(t / output_dt - 1e-9));
        }
        dt *= err > 0.0 ? fmin(5.0, 0.9 * pow(err, -0.2)) : 5.0;
    }
    PyObject *result = NULL;
    if (ok)
        result = Py_BuildValue("(dNNNN)", t, as_bytes(&t_olds), as_bytes(&dts), as_bytes(&y_olds),
                               as_bytes(&stages));
    else
        PyErr_NoMemory();
    free(t_olds.data);
    free(dts.data);
    free(y_olds.data);
    free(stages.data);
    return result;
}

static PyMethodDef methods[] = {
    {"steps", steps, METH_VARARGS,
     "steps(f_i, inv_v_i, beta, w, g, inv_m, v0, theta0, k1, end, dt, output_dt, v_scale,\n"
     "      th_scale, rtol, settling, v_eq, v_tol, a_tol, max_steps)\n"
     "-> (t_end, t_olds, dts, y_olds, stages): the accepted steps as float64 bytes."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_dopri",
                                    "Compiled step loop of decel_drag_ros.forecast.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__dopri(void) { return PyModule_Create(&module); }
