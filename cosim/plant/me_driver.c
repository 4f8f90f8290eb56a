/* The Model Exchange driver: integrates an FMU (FMI 2 or FMI 3) from one communication point
 * to the next, calling the FMU's own functions, and handles its events there.
 *
 * cosim/plant/model_exchange.py builds this file into a shared library on first use, hands
 * it the FMU's function pointers and instance, and calls me_step once per communication step:
 * set the held inputs, integrate to the next communication point (handling every event in
 * between, the inputs held), get the outputs. Nothing in here calls back into Python.
 *
 * Integrator: Dormand & Prince 5(4) (Hairer, Nørsett & Wanner, Solving ODEs I, II.5) with
 * error control per step and its 4th-order continuous extension, on which state events are
 * located. It is a one-step method: the input jump at every communication point (zero-order
 * hold) costs it nothing but one fresh derivative, where a multistep method has to restart.
 *
 * Events, as the FMI standard defines them (FMI 2.0 and 3.0, chapter 3, Model Exchange):
 *   state  an event indicator changes domain (z > 0 against z <= 0) within a step: the time is
 *          located on the continuous extension by the Illinois variant of regula falsi, to
 *          `event_tol` seconds, and the event handled at the bracket's end past the crossing;
 *   time   the time the FMU announced in nextEventTime, reached exactly;
 *   step   fmiCompletedIntegratorStep asks for event mode after an accepted step;
 *   input  an indicator changed domain when the held inputs were set at a communication point
 *          (a discontinuous input is an external event: FMI 2.0, 3.1 Mathematical
 *          Description).
 * Each event: fmiEnterEventMode, the event iteration (fmi2NewDiscreteStates /
 * fmi3UpdateDiscreteStates until no new discrete states are needed), fmiEnterContinuousTimeMode,
 * then the states (if valuesOfContinuousStatesChanged), nominals, next event time and event
 * indicators are read again and the integrator restarts from there. terminateSimulation ends
 * the step with ME_TERMINATED at the time it was asked for.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* me_step's results below zero; zero or more is the number of events in the step */
enum { ME_FMI_ERROR = -1, ME_SOLVER_FAILED = -2, ME_TERMINATED = -3, ME_TOO_MANY_EVENTS = -4 };

/* causes of an event, or-ed */
enum { CAUSE_STATE = 1, CAUSE_TIME = 2, CAUSE_STEP = 4, CAUSE_INPUT = 8 };

/* The FMU's functions in this order (model_exchange.py's FUNCTIONS names them). */
enum {
    F_SET_TIME, F_SET_STATES, F_GET_DERIVATIVES, F_GET_EVENT_INDICATORS, F_GET_STATES,
    F_GET_NOMINALS, F_COMPLETED_STEP, F_ENTER_EVENT_MODE, F_UPDATE_DISCRETE_STATES,
    F_ENTER_CONTINUOUS_TIME_MODE, F_SET_REAL, F_GET_REAL, N_FUNCTIONS
};

typedef struct {
    fmi2SetTimeTYPE *setTime;
    fmi2SetContinuousStatesTYPE *setContinuousStates;
    fmi2GetDerivativesTYPE *getDerivatives;
    fmi2GetEventIndicatorsTYPE *getEventIndicators;
    fmi2GetContinuousStatesTYPE *getContinuousStates;
    fmi2GetNominalsOfContinuousStatesTYPE *getNominals;
    fmi2CompletedIntegratorStepTYPE *completedIntegratorStep;
    fmi2EnterEventModeTYPE *enterEventMode;
    fmi2NewDiscreteStatesTYPE *newDiscreteStates;
    fmi2EnterContinuousTimeModeTYPE *enterContinuousTimeMode;
    fmi2SetRealTYPE *setReal;
    fmi2GetRealTYPE *getReal;
} Fmi2Functions;

typedef struct {
    fmi3SetTimeTYPE *setTime;
    fmi3SetContinuousStatesTYPE *setContinuousStates;
    fmi3GetContinuousStateDerivativesTYPE *getDerivatives;
    fmi3GetEventIndicatorsTYPE *getEventIndicators;
    fmi3GetContinuousStatesTYPE *getContinuousStates;
    fmi3GetNominalsOfContinuousStatesTYPE *getNominals;
    fmi3CompletedIntegratorStepTYPE *completedIntegratorStep;
    fmi3EnterEventModeTYPE *enterEventMode;
    fmi3UpdateDiscreteStatesTYPE *updateDiscreteStates;
    fmi3EnterContinuousTimeModeTYPE *enterContinuousTimeMode;
    fmi3SetFloat64TYPE *setFloat64;
    fmi3GetFloat64TYPE *getFloat64;
} Fmi3Functions;

/* What the caller sets up once (model_exchange.py's Options mirrors it). */
typedef struct {
    int fmi_version; /* 2 or 3 */
    int needs_completed_integrator_step;
    size_t nx, nz, n_in, n_out;
    const unsigned int *in_vrs, *out_vrs; /* fmi2ValueReference and fmi3ValueReference */
    double *in_values, *out_values;       /* the caller's buffers, read and written per step */
    double rtol;                          /* and atol = rtol * nominal, per state */
    double event_tol;                     /* state events located to this [s] */
    size_t max_events;                    /* per communication step: more is chattering */
    double *event_times;                  /* [max_events], the events of the last me_step */
    int *event_causes;                    /* [max_events], CAUSE_* or-ed */
} Options;

/* What the caller reads after a step (model_exchange.py's Report mirrors it). */
typedef struct {
    double time;       /* the driver's time [s] */
    int failed_call;   /* F_* of the call that failed, -1 if none */
    int fmi_status;    /* its status */
    size_t n_events;   /* events recorded in event_times / event_causes by the last me_step */
    size_t steps, rejected, derivatives, root_evaluations; /* since me_initialize */
    char message[256]; /* why the solver failed (ME_SOLVER_FAILED) */
} Report;

typedef struct {
    Options o;
    Report *report;
    void *instance;
    Fmi2Functions f2;
    Fmi3Functions f3;
    double t, h;
    double *x, *x_new, *k[7], *nominal, *error, *dense[5], *z, *z_new, *z_lo, *z_mid;
    double *memory; /* every vector above, in one block */
    int fsal_valid; /* k[0] holds f(t, x) for the inputs now set */
    int next_event_defined;
    double next_event;
} Driver;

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

#define MAX_STEPS_PER_CALL 1000000
#define MAX_EVENT_ITERATIONS 1000
#define MAX_ROOT_ITERATIONS 200

/* A time this close to another is the same time: a few ulps of it. */
static double same_time(double t) { return 1e-13 * fmax(1.0, fabs(t)); }

static int failed(Driver *d, int call, int status) {
    d->report->failed_call = call;
    d->report->fmi_status = status;
    d->report->time = d->t;
    return ME_FMI_ERROR;
}

/* -- the FMU's functions, either version; each returns the FMI status ---------------------- */

static int set_time(Driver *d, double t) {
    return d->o.fmi_version == 2 ? d->f2.setTime(d->instance, t) : d->f3.setTime(d->instance, t);
}

static int set_states(Driver *d, const double x[]) {
    if (d->o.nx == 0) return 0;
    return d->o.fmi_version == 2 ? d->f2.setContinuousStates(d->instance, x, d->o.nx)
                                 : d->f3.setContinuousStates(d->instance, x, d->o.nx);
}

static int get_derivatives(Driver *d, double dx[]) {
    if (d->o.nx == 0) return 0;
    return d->o.fmi_version == 2 ? d->f2.getDerivatives(d->instance, dx, d->o.nx)
                                 : d->f3.getDerivatives(d->instance, dx, d->o.nx);
}

static int get_indicators(Driver *d, double z[]) {
    if (d->o.nz == 0) return 0;
    return d->o.fmi_version == 2 ? d->f2.getEventIndicators(d->instance, z, d->o.nz)
                                 : d->f3.getEventIndicators(d->instance, z, d->o.nz);
}

static int get_states(Driver *d, double x[]) {
    if (d->o.nx == 0) return 0;
    return d->o.fmi_version == 2 ? d->f2.getContinuousStates(d->instance, x, d->o.nx)
                                 : d->f3.getContinuousStates(d->instance, x, d->o.nx);
}

static int get_nominals(Driver *d, double nominal[]) {
    if (d->o.nx == 0) return 0;
    return d->o.fmi_version == 2 ? d->f2.getNominals(d->instance, nominal, d->o.nx)
                                 : d->f3.getNominals(d->instance, nominal, d->o.nx);
}

static int completed_step(Driver *d, int *enter_event_mode, int *terminate) {
    if (d->o.fmi_version == 2) {
        fmi2Boolean enter = fmi2False, stop = fmi2False;
        int status = d->f2.completedIntegratorStep(d->instance, fmi2True, &enter, &stop);
        *enter_event_mode = enter != fmi2False, *terminate = stop != fmi2False;
        return status;
    }
    fmi3Boolean enter = fmi3False, stop = fmi3False;
    int status = d->f3.completedIntegratorStep(d->instance, fmi3True, &enter, &stop);
    *enter_event_mode = enter, *terminate = stop;
    return status;
}

static int enter_event_mode(Driver *d) {
    return d->o.fmi_version == 2 ? d->f2.enterEventMode(d->instance)
                                 : d->f3.enterEventMode(d->instance);
}

static int enter_continuous_time_mode(Driver *d) {
    return d->o.fmi_version == 2 ? d->f2.enterContinuousTimeMode(d->instance)
                                 : d->f3.enterContinuousTimeMode(d->instance);
}

typedef struct {
    int again, terminate, nominals_changed, values_changed, next_defined;
    double next;
} DiscreteUpdate;

static int update_discrete_states(Driver *d, DiscreteUpdate *u) {
    if (d->o.fmi_version == 2) {
        fmi2EventInfo info = {fmi2False, fmi2False, fmi2False, fmi2False, fmi2False, 0.0};
        int status = d->f2.newDiscreteStates(d->instance, &info);
        u->again = info.newDiscreteStatesNeeded != fmi2False;
        u->terminate = info.terminateSimulation != fmi2False;
        u->nominals_changed = info.nominalsOfContinuousStatesChanged != fmi2False;
        u->values_changed = info.valuesOfContinuousStatesChanged != fmi2False;
        u->next_defined = info.nextEventTimeDefined != fmi2False;
        u->next = info.nextEventTime;
        return status;
    }
    fmi3Boolean again = fmi3False, stop = fmi3False, nominals = fmi3False, values = fmi3False,
                defined = fmi3False;
    fmi3Float64 next = 0.0;
    int status = d->f3.updateDiscreteStates(d->instance, &again, &stop, &nominals, &values,
                                            &defined, &next);
    u->again = again, u->terminate = stop, u->nominals_changed = nominals;
    u->values_changed = values, u->next_defined = defined, u->next = next;
    return status;
}

static int set_inputs(Driver *d) {
    if (d->o.n_in == 0) return 0;
    return d->o.fmi_version == 2
               ? d->f2.setReal(d->instance, d->o.in_vrs, d->o.n_in, d->o.in_values)
               : d->f3.setFloat64(d->instance, d->o.in_vrs, d->o.n_in, d->o.in_values,
                                  d->o.n_in);
}

static int get_outputs(Driver *d) {
    if (d->o.n_out == 0) return 0;
    return d->o.fmi_version == 2
               ? d->f2.getReal(d->instance, d->o.out_vrs, d->o.n_out, d->o.out_values)
               : d->f3.getFloat64(d->instance, d->o.out_vrs, d->o.n_out, d->o.out_values,
                                  d->o.n_out);
}

/* -- the integrator ------------------------------------------------------------------------ */

/* f(t, x) into dx: 0, 1 if the FMU discarded the state (the step is retried shorter), or
 * ME_FMI_ERROR. */
static int derivatives(Driver *d, double t, const double x[], double dx[]) {
    int status;
    d->report->derivatives++;
    if ((status = set_time(d, t)) > fmi2Warning)
        return status == fmi2Discard ? 1 : failed(d, F_SET_TIME, status);
    if ((status = set_states(d, x)) > fmi2Warning)
        return status == fmi2Discard ? 1 : failed(d, F_SET_STATES, status);
    if ((status = get_derivatives(d, dx)) > fmi2Warning)
        return status == fmi2Discard ? 1 : failed(d, F_GET_DERIVATIVES, status);
    return 0;
}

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

/* -- events -------------------------------------------------------------------------------- */

static int domain_changed(size_t nz, const double before[], const double after[]) {
    for (size_t i = 0; i < nz; i++)
        if ((before[i] > 0) != (after[i] > 0)) return 1;
    return 0;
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

static int read_after_event(Driver *d, int values_changed, int nominals_changed) {
    int status;
    if (values_changed && (status = get_states(d, d->x)) > fmi2Warning)
        return failed(d, F_GET_STATES, status);
    if (nominals_changed) {
        if ((status = get_nominals(d, d->nominal)) > fmi2Warning)
            return failed(d, F_GET_NOMINALS, status);
        for (size_t i = 0; i < d->o.nx; i++) /* a nominal is > 0 (FMI); be safe with others */
            if (!(d->nominal[i] > 0) || !isfinite(d->nominal[i])) d->nominal[i] = 1.0;
    }
    if ((status = get_indicators(d, d->z)) > fmi2Warning)
        return failed(d, F_GET_EVENT_INDICATORS, status);
    d->fsal_valid = 0;
    return 0;
}

/* The event iteration in event mode, then continuous-time mode; ME_TERMINATED if the FMU asks
 * to stop. */
static int event_iteration(Driver *d) {
    DiscreteUpdate u = {1, 0, 0, 0, 0, 0.0};
    int values_changed = 0, nominals_changed = 0, status;
    for (int n = 0; u.again; n++) {
        if (n == MAX_EVENT_ITERATIONS) {
            strcpy(d->report->message, "the event iteration did not converge (discrete states "
                                       "still changing after 1000 updates)");
            d->report->time = d->t;
            return ME_SOLVER_FAILED;
        }
        if ((status = update_discrete_states(d, &u)) > fmi2Warning)
            return failed(d, F_UPDATE_DISCRETE_STATES, status);
        if (u.terminate) {
            d->report->time = d->t;
            return ME_TERMINATED;
        }
        values_changed |= u.values_changed;
        nominals_changed |= u.nominals_changed;
    }
    d->next_event_defined = u.next_defined;
    d->next_event = u.next;
    if ((status = enter_continuous_time_mode(d)) > fmi2Warning)
        return failed(d, F_ENTER_CONTINUOUS_TIME_MODE, status);
    return read_after_event(d, values_changed, nominals_changed);
}

static int handle_event(Driver *d, int causes) {
    Report *r = d->report;
    if (r->n_events == d->o.max_events) {
        r->time = d->t;
        return ME_TOO_MANY_EVENTS;
    }
    d->o.event_times[r->n_events] = d->t;
    d->o.event_causes[r->n_events] = causes;
    r->n_events++;
    int status;
    if ((status = enter_event_mode(d)) > fmi2Warning) return failed(d, F_ENTER_EVENT_MODE, status);
    return event_iteration(d);
}

/* -- stepping ------------------------------------------------------------------------------ */

/* Integrate from d->t towards t_stop; stops early at a state or step event (whose causes go
 * into *causes, the FMU left at the event). */
static int integrate(Driver *d, double t_stop, int *causes) {
    Report *rep = d->report;
    int r;
    *causes = 0;
    if (t_stop - d->t <= same_time(t_stop)) goto arrived;
    if (!d->fsal_valid) {
        if ((r = derivatives(d, d->t, d->x, d->k[0])) != 0)
            return r < 0 ? r : failed(d, F_GET_DERIVATIVES, fmi2Discard);
        d->fsal_valid = 1;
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
                d->fsal_valid = 0;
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
            if (d->o.needs_completed_integrator_step) {
                int enter = 0, terminate = 0, status;
                if ((status = completed_step(d, &enter, &terminate)) > fmi2Warning)
                    return failed(d, F_COMPLETED_STEP, status);
                if (terminate) {
                    rep->time = d->t;
                    return ME_TERMINATED;
                }
                if (enter) *causes |= CAUSE_STEP;
            }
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
    if (d->t != t_stop) { /* within a few ulps of it: there, without a step */
        int status;
        d->t = t_stop;
        if ((status = set_time(d, t_stop)) > fmi2Warning) return failed(d, F_SET_TIME, status);
        d->fsal_valid = 0;
    }
    return 0;
}

static int time_event_due(const Driver *d, double t) {
    return d->next_event_defined && d->next_event <= t + same_time(t);
}

/* -- the interface ------------------------------------------------------------------------- */

EXPORT Driver *me_create(void *instance, const void *functions, const Options *options,
                         Report *report) {
    Driver *d = calloc(1, sizeof(Driver));
    if (!d) return NULL;
    d->o = *options;
    d->report = report;
    d->instance = instance;
    if (d->o.fmi_version == 2)
        memcpy(&d->f2, functions, sizeof(d->f2));
    else
        memcpy(&d->f3, functions, sizeof(d->f3));
    const size_t nx = d->o.nx ? d->o.nx : 1, nz = d->o.nz ? d->o.nz : 1;
    double *m = d->memory = calloc(16 * nx + 4 * nz, sizeof(double));
    if (!m) {
        free(d);
        return NULL;
    }
    d->x = m, d->x_new = m + nx, d->nominal = m + 2 * nx, d->error = m + 3 * nx;
    for (int s = 0; s < 7; s++) d->k[s] = m + (4 + s) * nx;
    for (int j = 0; j < 5; j++) d->dense[j] = m + (11 + j) * nx;
    m += 16 * nx;
    d->z = m, d->z_new = m + nz, d->z_lo = m + 2 * nz, d->z_mid = m + 3 * nz;
    return d;
}

EXPORT void me_free(Driver *d) {
    if (!d) return;
    free(d->memory);
    free(d);
}

/* After fmiExitInitializationMode (the FMU is in event mode): the event iteration, then
 * continuous-time mode at t0 with the states, nominals and indicators read. */
EXPORT int me_initialize(Driver *d, double t0) {
    Report *r = d->report;
    memset(r, 0, sizeof(*r));
    r->failed_call = -1;
    r->time = d->t = t0;
    d->h = 0;
    d->fsal_valid = 0;
    d->next_event_defined = 0;
    int status = event_iteration(d);
    if (status < 0) return status;
    return read_after_event(d, 1, 1);
}

/* One communication step [t_start, t_end], the inputs in in_values held over it; the outputs
 * at t_end into out_values. Returns the number of events in the step, or an ME_* error. */
EXPORT int me_step(Driver *d, double t_start, double t_end) {
    Report *rep = d->report;
    int r, status;
    rep->n_events = 0;
    rep->failed_call = -1;
    if (fabs(t_start - d->t) > 1e-9 * fmax(1.0, fabs(d->t)) || !(t_end > d->t)) {
        snprintf(rep->message, sizeof(rep->message),
                 "a step from t = %.9g s to %.9g s, but the plant is at t = %.9g s: steps "
                 "must follow each other", t_start, t_end, d->t);
        rep->time = d->t;
        return ME_SOLVER_FAILED;
    }
    if ((status = set_inputs(d)) > fmi2Warning) return failed(d, F_SET_REAL, status);
    d->fsal_valid = 0; /* f changed with the inputs */
    if (d->o.nz) {
        if ((status = get_indicators(d, d->z_new)) > fmi2Warning)
            return failed(d, F_GET_EVENT_INDICATORS, status);
        if (domain_changed(d->o.nz, d->z, d->z_new)) {
            if ((r = handle_event(d, CAUSE_INPUT)) < 0) return r;
        } else {
            memcpy(d->z, d->z_new, d->o.nz * sizeof(double));
        }
    }
    for (;;) {
        /* a time event within a few ulps of t_end is at t_end, handled in this step */
        double t_stop = t_end;
        if (time_event_due(d, t_end) && d->next_event < t_end - same_time(t_end))
            t_stop = fmax(d->next_event, d->t);
        int causes;
        if ((r = integrate(d, t_stop, &causes)) < 0) return r;
        if (time_event_due(d, d->t)) causes |= CAUSE_TIME;
        if (causes) {
            if ((r = handle_event(d, causes)) < 0) return r;
        } else if (d->t == t_end) {
            break;
        }
    }
    if ((status = get_outputs(d)) > fmi2Warning) return failed(d, F_GET_REAL, status);
    rep->time = d->t;
    return (int)rep->n_events;
}
