/* The default integrator: Dormand & Prince 5(4) (Hairer, Nørsett & Wanner, Solving ODEs I,
 * II.5) with error control per step and its 4th-order continuous extension, on which state
 * events are located. It is a one-step method: the input jump at every communication point
 * (zero-order hold) costs it nothing but one fresh derivative, where a multistep method has to
 * restart. A state event's time is bracketed to event_tol seconds by the Illinois variant of
 * regula falsi on the continuous extension; the event is handled at the bracket's end past the
 * crossing. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "me_driver.h"

#define MAX_ROOT_ITERATIONS 200

/* Dormand & Prince (1980): nodes, stages (the last row is b: first same as last), b5 - b4,
 * and the continuous extension's coefficients (Hairer's DOPRI5, CONTD5). */
static const double C[7] = {0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1, 1};
static const double A[7][6] = {
    {0},
    {1.0 / 5},
    {3.0 / 40, 9.0 / 40},
    {44.0 / 45, -56.0 / 15, 32.0 / 9},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656},
    {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84},
};
static const double E[7] = {71.0 / 57600,      0,          -71.0 / 16695, 71.0 / 1920,
                            -17253.0 / 339200, 22.0 / 525, -1.0 / 40};
static const double D[7] = {-12715105075.0 / 11282082432.0, 0,
                            87487479700.0 / 32700410799.0,  -10690763975.0 / 1880347072.0,
                            701980252875.0 / 199316789632.0, -1453857185.0 / 822651844.0,
                            69997945.0 / 29380423.0};

/* The weighted RMS norm of v (per state: atol_i = rtol * nominal_i, plus rtol * |x|). */
static double norm(const Driver *d, const double v[], const double x[], const double y[]) {
    double sum = 0;
    for (size_t i = 0; i < d->o.nx; i++) {
        const double scale = d->o.rtol * (d->nominal[i] + fmax(fabs(x[i]), fabs(y[i])));
        sum += (v[i] / scale) * (v[i] / scale);
    }
    return d->o.nx ? sqrt(sum / (double)d->o.nx) : 0.0;
}

/* An initial step size for dopri5 (Hairer, Nørsett & Wanner II.4, "Starting step size"),
 * from f(t, x) in k[0] and one more evaluation. */
static int initial_step(Driver *d, double span, double *h) {
    const size_t nx = d->o.nx;
    const double d0 = norm(d, d->x, d->x, d->x), d1 = norm(d, d->k[0], d->x, d->x);
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    h0 = fmin(h0, span);
    for (size_t i = 0; i < nx; i++) d->x_new[i] = d->x[i] + h0 * d->k[0][i];
    const int r = derivatives(d, d->t + h0, d->x_new, d->k[1]);
    if (r < 0) return r;
    double d2 = 0;
    if (r == 0) {
        for (size_t i = 0; i < nx; i++) d->k[2][i] = d->k[1][i] - d->k[0][i];
        d2 = norm(d, d->k[2], d->x, d->x) / h0;
    }
    const double dmax = fmax(d1, d2);
    const double h1 = dmax <= 1e-15 ? fmax(1e-6, h0 * 1e-3) : pow(0.01 / dmax, 0.2);
    *h = fmin(100 * h0, h1);
    return 0;
}

/* One Dormand-Prince attempt from (t, x) to t_new = t + h: the stages into k[1..6], the
 * solution into x_new, the error norm into *err (INFINITY if a stage was discarded). */
static int attempt(Driver *d, double h, double t_new, double *err) {
    const size_t nx = d->o.nx;
    for (int s = 1; s < 7; s++) {
        for (size_t i = 0; i < nx; i++) {
            double sum = 0;
            for (int j = 0; j < s; j++) sum += A[s][j] * d->k[j][i];
            d->x_new[i] = d->x[i] + h * sum;
        }
        const int r = derivatives(d, C[s] == 1 ? t_new : d->t + C[s] * h, d->x_new, d->k[s]);
        if (r < 0) return r;
        if (r > 0) {
            *err = INFINITY;
            return 0;
        }
    }
    for (size_t i = 0; i < nx; i++) {
        double sum = 0;
        for (int j = 0; j < 7; j++) sum += E[j] * d->k[j][i];
        d->error[i] = h * sum;
    }
    *err = norm(d, d->error, d->x, d->x_new);
    return 0;
}

/* The continuous extension of the step just taken (t, x) -> (t + h, x_new), prepared. */
static void prepare_dense(Driver *d, double h) {
    for (size_t i = 0; i < d->o.nx; i++) {
        const double dy = d->x_new[i] - d->x[i], bspl = h * d->k[0][i] - dy;
        double sum = 0;
        for (int j = 0; j < 7; j++) sum += D[j] * d->k[j][i];
        d->dense[0][i] = d->x[i];
        d->dense[1][i] = dy;
        d->dense[2][i] = bspl;
        d->dense[3][i] = dy - h * d->k[6][i] - bspl;
        d->dense[4][i] = h * sum;
    }
}

static void dense_at(const Driver *d, double theta, double y[]) {
    const double theta1 = 1 - theta;
    for (size_t i = 0; i < d->o.nx; i++)
        y[i] = d->dense[0][i] +
               theta * (d->dense[1][i] +
                        theta1 * (d->dense[2][i] +
                                  theta * (d->dense[3][i] + theta1 * d->dense[4][i])));
}

/* The indicators at time t on the step's continuous extension (t_old, h). */
static int indicators_at(Driver *d, double t, double t_old, double h, double y[], double z[]) {
    int status;
    d->report->root_evaluations++;
    dense_at(d, (t - t_old) / h, y);
    if ((status = set_time(d, t)) > fmi2Warning) return failed(d, F_SET_TIME, status);
    if ((status = set_states(d, y)) > fmi2Warning) return failed(d, F_SET_STATES, status);
    if ((status = get_indicators(d, z)) > fmi2Warning)
        return failed(d, F_GET_EVENT_INDICATORS, status);
    return 0;
}

/* A domain change of the indicators between (t_old, z) and (t_new, z_new): bracket the first
 * crossing to event_tol on the continuous extension (Illinois: a bracket end kept twice has its
 * weight halved, so that regula falsi does not stall on it). Leaves the FMU, x, t and z at the
 * bracket's end past the crossing. */
static int locate_state_event(Driver *d, double t_old, double t_new, double h) {
    const size_t nz = d->o.nz;
    double lo = t_old, hi = t_new, alpha = 1;
    int kept = 0; /* which end the last iteration kept: -1 lo, +1 hi */
    memcpy(d->z_lo, d->z, nz * sizeof(double));
    const double tol = fmax(d->o.event_tol, 8 * 2.2e-16 * fabs(t_new));
    for (int n = 0; hi - lo > tol; n++) {
        double t_mid;
        if (n < MAX_ROOT_ITERATIONS / 2) {
            double frac = 0; /* the earliest secant root among the changed indicators */
            for (size_t i = 0; i < nz; i++) {
                if ((d->z_lo[i] > 0) == (d->z_new[i] > 0)) continue;
                const double f = fabs(d->z_new[i] / (d->z_new[i] - alpha * d->z_lo[i]));
                if (f > frac) frac = f;
            }
            t_mid = hi - frac * (hi - lo);
        } else {
            t_mid = 0.5 * (lo + hi); /* regula falsi has not converged: bisect */
        }
        t_mid = fmin(fmax(t_mid, lo + 0.5 * tol), hi - 0.5 * tol);
        const int r = indicators_at(d, t_mid, t_old, h, d->x_new, d->z_mid);
        if (r < 0) return r;
        if (domain_changed(nz, d->z_lo, d->z_mid)) {
            hi = t_mid;
            memcpy(d->z_new, d->z_mid, nz * sizeof(double));
            alpha = kept == -1 ? alpha * 0.5 : 1;
            kept = -1;
        } else {
            lo = t_mid;
            memcpy(d->z_lo, d->z_mid, nz * sizeof(double));
            alpha = kept == 1 ? alpha * 2 : 1;
            kept = 1;
        }
        if (n > MAX_ROOT_ITERATIONS) break;
    }
    /* the event at hi, the first time located past the crossing */
    const int r = indicators_at(d, hi, t_old, h, d->x, d->z);
    if (r < 0) return r;
    d->t = hi;
    return 0;
}

/* Integrate from d->t towards t_stop; stops early at a state or step event (whose causes go
 * into *causes, the FMU left at the event). */
int dopri5_integrate(Driver *d, double t_stop, int *causes) {
    Report *rep = d->report;
    int r;
    *causes = 0;
    if (t_stop - d->t <= same_time(t_stop)) goto arrived;
    if (!d->continuing) {
        if ((r = derivatives(d, d->t, d->x, d->k[0])) != 0)
            return r < 0 ? r : failed(d, F_GET_DERIVATIVES, fmi2Discard);
        d->continuing = 1; /* k[0] = f(t, x) */
    }
    if (!(d->h > 0) && (r = initial_step(d, t_stop - d->t, &d->h)) < 0) return r;
    if (!(d->h > 0) || !isfinite(d->h)) d->h = t_stop - d->t; /* f(t, x) was not finite */
    double err = 0; /* of the last attempt: NaN or infinite if its stages were */
    for (long n = 0; t_stop - d->t > same_time(t_stop); n++) {
        /* stretch the last step by up to 1 % rather than leave a sliver before t_stop */
        const int last = d->t + 1.01 * d->h >= t_stop;
        const double h = last ? t_stop - d->t : d->h, t_new = last ? t_stop : d->t + h;
        if ((r = attempt(d, h, t_new, &err)) < 0) return r;
        if (!(err <= 1)) { /* NaN included: a step with non-finite stages is never taken */
            rep->rejected++;
            d->h = h * (isfinite(err) ? fmax(0.2, 0.9 * pow(err, -0.2)) : 0.25);
        } else {
            rep->steps++;
            const double factor = err > 0 ? fmin(5, 0.9 * pow(err, -0.2)) : 5;
            /* a shortened last step says nothing against the step size used before it */
            if (!(last && h < d->h && factor >= 1)) d->h = h * factor;
            const double t_old = d->t;
            int state_event = 0;
            if (d->o.nz) {
                int status;
                /* the FMU is at (t_new, x_new): the last stage was evaluated there */
                if ((status = get_indicators(d, d->z_new)) > fmi2Warning)
                    return failed(d, F_GET_EVENT_INDICATORS, status);
                state_event = domain_changed(d->o.nz, d->z, d->z_new);
            }
            if (state_event) {
                prepare_dense(d, h);
                if ((r = locate_state_event(d, t_old, t_new, h)) < 0) return r;
                d->continuing = 0;
                *causes |= CAUSE_STATE;
            } else {
                d->t = t_new;
                double *swap = d->x;
                d->x = d->x_new, d->x_new = swap;
                swap = d->z;
                d->z = d->z_new, d->z_new = swap;
                swap = d->k[0];
                d->k[0] = d->k[6], d->k[6] = swap; /* first same as last */
            }
            if ((r = integrator_step_completed(d, causes)) < 0) return r;
            if (*causes) return 0;
        }
        if (d->h < 1e-14 * fmax(1, fabs(d->t)) || n >= MAX_STEPS_PER_CALL) {
            if (isnan(err))
                snprintf(rep->message, sizeof(rep->message),
                         "the FMU's derivatives are not finite (NaN) from t = %.9g s on, even "
                         "over a step of %g s", d->t, h);
            else if (isinf(err))
                snprintf(rep->message, sizeof(rep->message),
                         "the FMU discarded every step from t = %.9g s (or its derivatives are "
                         "infinite), down to a step of %g s", d->t, h);
            else
                snprintf(rep->message, sizeof(rep->message),
                         "the integrator cannot meet rtol = %g at t = %.9g s (step size %g s "
                         "after %ld steps): loosen --rtol, or the plant is stiff: run it with "
                         "--interface cs", d->o.rtol, d->t, d->h, n);
            rep->time = d->t;
            return ME_SOLVER_FAILED;
        }
    }
arrived:
    return arrive(d, t_stop);
}
