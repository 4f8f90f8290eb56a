/* The stiff option: SUNDIALS CVode, BDF with Newton iterations on a dense Jacobian (CVode's
 * difference quotients), from the SUNDIALS 7 libraries FMPy ships, and its root finding for
 * the state events (located to CVode's own tolerance, about 100 ulps of t).
 *
 * CVode is restarted (CVodeReInit) at every communication point, because the held inputs jump
 * there, and after every event: a multistep method's history must not straddle a
 * discontinuity. Each restart costs it its order and step size, which is why it is the stiff
 * option and Dormand-Prince (me_dopri5.c) the default. It steps with CV_ONE_STEP and a stop
 * time at the next communication point or time event, so that fmiCompletedIntegratorStep is
 * called after every step it takes and it never integrates past where the inputs change.
 */
#include <stdio.h>
#include <string.h>

#include "me_driver.h"

enum { CV_BDF = 2, CV_ONE_STEP = 2, CV_SUCCESS = 0, CV_TSTOP_RETURN = 1, CV_ROOT_RETURN = 2 };

static const char *flag_name(int flag) {
    switch (flag) {
    case -1: return "too much work: too many steps";
    case -2: return "too much accuracy requested";
    case -3: return "error test failures";
    case -4: return "convergence test failures";
    case -6: case -7: return "the linear solver failed";
    case -8: case -9: case -10: case -11: return "the right-hand side failed";
    case -12: return "the root function failed";
    default: return "see the SUNDIALS documentation";
    }
}

static int solver_failed(Driver *d, const char *what, int flag) {
    snprintf(d->report->message, sizeof(d->report->message),
             "CVode %s at t = %.9g s (flag %d: %s)", what, d->t, flag, flag_name(flag));
    d->report->time = d->t;
    return ME_SOLVER_FAILED;
}

/* CVode's callbacks; the FMU's own failure is recorded by failed() for the error message */
static int rhs(double t, void *y, void *ydot, void *user_data) {
    Driver *d = user_data;
    const Sundials *s = d->o.sundials;
    const int r = derivatives(d, t, s->N_VGetArrayPointer(y), s->N_VGetArrayPointer(ydot));
    return r < 0 ? -1 : r; /* 1, a discarded state: CVode retries with a smaller step */
}

static int roots(double t, void *y, double *g, void *user_data) {
    Driver *d = user_data;
    int status;
    d->report->root_evaluations++;
    int call = -1;
    if ((status = set_time(d, t)) > fmi2Warning)
        call = F_SET_TIME;
    else if ((status = set_states(d, d->o.sundials->N_VGetArrayPointer(y))) > fmi2Warning)
        call = F_SET_STATES;
    else if ((status = get_indicators(d, g)) > fmi2Warning)
        call = F_GET_EVENT_INDICATORS;
    if (call < 0) return 0;
    failed(d, call, status);
    return -1;
}

int cvode_create(Driver *d) {
    const Sundials *s = d->o.sundials;
    const int64_t n = (int64_t)d->o.nx;
    if (s->SUNContext_Create(0, &d->context) != 0) return -1;
    s->SUNContext_ClearErrHandlers(d->context); /* errors come back as flags, unprinted */
    d->y = s->N_VNew_Serial(n, d->context);
    d->atol = s->N_VNew_Serial(n, d->context);
    d->A = s->SUNDenseMatrix(n, n, d->context);
    if (!d->y || !d->atol || !d->A) return -1;
    d->solver = s->SUNLinSol_Dense(d->y, d->A, d->context);
    d->cvode = s->CVodeCreate(CV_BDF, d->context);
    if (!d->solver || !d->cvode) return -1;
    double *y = s->N_VGetArrayPointer(d->y), *atol = s->N_VGetArrayPointer(d->atol);
    for (int64_t i = 0; i < n; i++) y[i] = 0, atol[i] = d->o.rtol;
    if (s->CVodeInit(d->cvode, rhs, 0.0, d->y) != CV_SUCCESS ||
        s->CVodeSetUserData(d->cvode, d) != CV_SUCCESS ||
        s->CVodeSVtolerances(d->cvode, d->o.rtol, d->atol) != CV_SUCCESS ||
        (d->o.nz && s->CVodeRootInit(d->cvode, (int)d->o.nz, roots) != CV_SUCCESS) ||
        s->CVodeSetLinearSolver(d->cvode, d->solver, d->A) != CV_SUCCESS ||
        s->CVodeSetNoInactiveRootWarn(d->cvode) != CV_SUCCESS ||
        s->CVodeSetMaxNumSteps(d->cvode, 100000) != CV_SUCCESS)
        return -1;
    return 0;
}

/* atol = rtol * nominal, after the nominals were read */
int cvode_tolerances(Driver *d) {
    const Sundials *s = d->o.sundials;
    double *atol = s->N_VGetArrayPointer(d->atol);
    for (size_t i = 0; i < d->o.nx; i++) atol[i] = d->o.rtol * d->nominal[i];
    const int flag = s->CVodeSVtolerances(d->cvode, d->o.rtol, d->atol);
    return flag == CV_SUCCESS ? 0 : solver_failed(d, "refused the tolerances", flag);
}

/* Integrate from d->t towards t_stop; stops early at a state or step event (whose causes go
 * into *causes, the FMU left at the event). */
int cvode_integrate(Driver *d, double t_stop, int *causes) {
    const Sundials *s = d->o.sundials;
    const size_t nx = d->o.nx, nz = d->o.nz;
    double *y = s->N_VGetArrayPointer(d->y);
    int r, status, flag;
    *causes = 0;
    if (t_stop - d->t <= same_time(t_stop)) return arrive(d, t_stop);
    if (!d->continuing) {
        memcpy(y, d->x, nx * sizeof(double));
        if ((flag = s->CVodeReInit(d->cvode, d->t, d->y)) != CV_SUCCESS)
            return solver_failed(d, "could not restart", flag);
        d->continuing = 1;
    }
    if ((flag = s->CVodeSetStopTime(d->cvode, t_stop)) != CV_SUCCESS)
        return solver_failed(d, "refused the stop time", flag);
    for (long n = 0;; n++) {
        double t_ret;
        flag = s->CVode(d->cvode, t_stop, d->y, &t_ret, CV_ONE_STEP);
        if (flag < 0)
            return d->report->failed_call >= 0 ? ME_FMI_ERROR : solver_failed(d, "failed", flag);
        d->report->steps++;
        d->t = flag == CV_TSTOP_RETURN ? t_stop : t_ret;
        memcpy(d->x, y, nx * sizeof(double));
        /* the FMU at the step's end: CVode's last evaluations may have been elsewhere */
        if ((status = set_time(d, d->t)) > fmi2Warning) return failed(d, F_SET_TIME, status);
        if ((status = set_states(d, d->x)) > fmi2Warning) return failed(d, F_SET_STATES, status);
        if (nz) {
            if ((status = get_indicators(d, d->z_new)) > fmi2Warning)
                return failed(d, F_GET_EVENT_INDICATORS, status);
            /* CVode finds sign changes; a domain change it cannot see (from exactly 0 to > 0)
             * is an event at the end of the step that made it */
            if (flag == CV_ROOT_RETURN || domain_changed(nz, d->z, d->z_new))
                *causes |= CAUSE_STATE;
            memcpy(d->z, d->z_new, nz * sizeof(double));
        }
        if ((r = integrator_step_completed(d, causes)) < 0) return r;
        if (*causes) {
            d->continuing = 0; /* CVode is past the event inside: restart after it */
            return 0;
        }
        if (flag == CV_TSTOP_RETURN) return 0;
        if (n >= MAX_STEPS_PER_CALL) return solver_failed(d, "took too many steps", -1);
    }
}

void cvode_free(Driver *d) {
    const Sundials *s = d->o.sundials;
    if (d->cvode) s->CVodeFree(&d->cvode);
    if (d->solver) s->SUNLinSolFree(d->solver);
    if (d->A) s->SUNMatDestroy(d->A);
    if (d->y) s->N_VDestroy(d->y);
    if (d->atol) s->N_VDestroy(d->atol);
    if (d->context) s->SUNContext_Free(&d->context);
}
