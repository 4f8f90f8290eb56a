#include <math.h>
#include <string.h>

#include "cosimulation.h"

/* Dormand & Prince (1980) coefficients; b equals the last row of a (FSAL), e = b5 - b4. */
static const double c[7] = {0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1, 1};
static const double a[7][6] = {
    {0},
    {1.0 / 5},
    {3.0 / 40, 9.0 / 40},
    {44.0 / 45, -56.0 / 15, 32.0 / 9},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656},
    {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84},
};
static const double e[7] = {71.0 / 57600,   0,           -71.0 / 16695, 71.0 / 1920,
                            -17253.0 / 339200, 22.0 / 525, -1.0 / 40};

#define MAX_STEPS 1000000

/* The derivatives at state x and time t, or Error if the model rejects that state. */
static Status derivatives(ModelInstance *instance, double t, const double x[], double dx[]) {
    instance->time = t;
    setContinuousStates(instance, x);
    Status status = calculateValues(instance);
    if (status > Warning) return status;
    getDerivatives(instance, dx);
    return OK;
}

/* One Dormand-Prince attempt from (t, x) over h; returns the scaled error norm, or INFINITY
 * if a stage reached a state the model rejects (the step is then retried shorter). */
static double attempt(ModelInstance *instance, double t, const double x[], double h,
                      double k[7][N_STATES], double xNew[], const double nominals[]) {
    for (int s = 1; s < 7; s++) {
        for (int i = 0; i < N_STATES; i++) {
            double sum = 0;
            for (int j = 0; j < s; j++) sum += a[s][j] * k[j][i];
            xNew[i] = x[i] + h * sum;
        }
        if (derivatives(instance, t + c[s] * h, xNew, k[s]) > Warning) return INFINITY;
    }
    const ModelData *m = &instance->data;
    double norm = 0;
    for (int i = 0; i < N_STATES; i++) {
        double err = 0;
        for (int j = 0; j < 7; j++) err += e[j] * k[j][i];
        const double scale = m->atol * nominals[i] + m->rtol * fmax(fabs(x[i]), fabs(xNew[i]));
        norm += (h * err / scale) * (h * err / scale);
    }
    return sqrt(norm / N_STATES);
}

Status doStep(ModelInstance *instance, double H) {
    const double tEnd = instance->time + H;
    double t = instance->time, x[N_STATES], xNew[N_STATES], k[7][N_STATES], nominals[N_STATES];
    getContinuousStates(instance, x);
    getNominals(instance, nominals);
    if (derivatives(instance, t, x, k[0]) > Warning) {
        logError(instance, "%s", instance->problem);
        return finish(instance, Error);
    }
    double h = instance->stepSize > 0 ? instance->stepSize : H;
    char stageProblem[sizeof(instance->problem)] = "";

    for (int n = 0; t < tEnd; n++) {
        /* Stretch the last step by up to 1 % rather than leave a sliver before tEnd. */
        const bool last = t + 1.01 * h >= tEnd;
        const double hs = last ? tEnd - t : h;
        const double err = attempt(instance, t, x, hs, k, xNew, nominals);
        if (!isfinite(err)) memcpy(stageProblem, instance->problem, sizeof(stageProblem));
        if (err <= 1) {
            const double factor = err > 0 ? fmin(5, 0.9 * pow(err, -0.2)) : 5;
            /* a shortened last step says nothing against the step size used before it */
            if (!(last && hs < h && factor >= 1)) h = hs * factor;
            t = last ? tEnd : t + hs;
            memcpy(x, xNew, sizeof(x));
            memcpy(k[0], k[6], sizeof(k[0])); /* first same as last */
            stageProblem[0] = '\0';
        } else {
            h = hs * (isfinite(err) ? fmax(0.2, 0.9 * pow(err, -0.2)) : 0.25);
        }
        if (h < 1e-14 * fmax(1, fabs(t)) || n >= MAX_STEPS) {
            if (stageProblem[0]) {
                logError(instance, "%s", stageProblem);
            } else {
                logError(instance, "t = %.9g s: the solver cannot meet rtol = %g, atol = %g "
                         "(step size %g s)", t, instance->data.rtol, instance->data.atol, h);
            }
            return finish(instance, Error);
        }
    }
    instance->stepSize = h;
    /* leave the model's values consistent with the state at the communication point */
    if (derivatives(instance, tEnd, x, k[0]) > Warning) {
        logError(instance, "%s", instance->problem);
        return finish(instance, Error);
    }
    instance->time = tEnd;
    instance->isDirty = false;
    return OK;
}
