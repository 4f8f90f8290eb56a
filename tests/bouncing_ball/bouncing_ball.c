/* BouncingBall: a Model Exchange FMU with every kind of FMI event, for the driver's tests.
 *
 * A ball falls from h (start value) under gravity g plus the input acceleration a; it bounces
 * (v -> -e v) when h reaches 0 moving down: a state event on indicator z0 = h. The parameters
 * add the other kinds:
 *
 *   t_kick >= 0       a time event at t_kick (announced by nextEventTime) adds kick to v
 *   threshold, thrust z1 = a - threshold: while a > threshold (a relation updated only in
 *                     event mode) the ball gets thrust more acceleration; a input that jumps
 *                     across threshold at a communication point flips z1 there
 *   step_event_at >= 0  the first completed integrator step at or after it asks for event mode
 *   t_terminate >= 0  a time event at t_terminate asks to terminate the simulation
 *   v_min             a bounce slower than this leaves the ball at rest (no Zeno chattering)
 *   fail_at >= 0      from this time on, the derivatives are refused with Error
 *   nan_at >= 0       from this time on, the acceleration is NaN
 *
 * Outputs h, v and bounces (the number of bounces, a discrete-time Real). The FMI version is
 * FMI_VERSION (2 or 3), defined by the file that includes this one along with stubs returning
 * Error for every FMI function not written here (tests/bouncing_ball/__init__.py writes it).
 */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { vr_time, vr_h, vr_der_h, vr_v, vr_der_v, vr_a, vr_u2, vr_bounces, vr_g, vr_e, vr_t_kick,
       vr_kick, vr_threshold, vr_thrust, vr_step_event_at, vr_t_terminate, vr_v_min, vr_z0,
       vr_z1, vr_fail_at, vr_nan_at, N_VARIABLES };

typedef struct {
    double r[N_VARIABLES];
    int thrusting, kicked, step_event_done, resting;
    int log_errors; /* a logger was given */
    void *environment;
    void *logger;
    const char *name;
} Ball;

static const double START[N_VARIABLES] = {
    [vr_h] = 1.0,       [vr_g] = 9.81,        [vr_e] = 0.7,           [vr_t_kick] = -1,
    [vr_threshold] = 1e300, [vr_step_event_at] = -1, [vr_t_terminate] = -1, [vr_v_min] = 1e-3,
    [vr_fail_at] = -1, [vr_nan_at] = -1};

static int time_reached(const Ball *b, double at);

static void calculate(Ball *b) {
    double *r = b->r;
    r[vr_der_h] = b->resting ? 0 : r[vr_v];
    r[vr_der_v] = b->resting ? 0 : -r[vr_g] + r[vr_a] + (b->thrusting ? r[vr_thrust] : 0);
    if (time_reached(b, r[vr_nan_at])) r[vr_der_v] = NAN;
    r[vr_z0] = r[vr_h];
    r[vr_z1] = r[vr_a] - r[vr_threshold];
}

static int time_reached(const Ball *b, double at) {
    return at >= 0 && b->r[vr_time] >= at - 1e-13 * fmax(1, fabs(at));
}

/* Event mode: update the discrete state; returns whether the continuous states changed. */
static int event_update(Ball *b, int *terminate, int *next_defined, double *next) {
    double *r = b->r;
    int changed = 0;
    *terminate = time_reached(b, r[vr_t_terminate]);
    if (!b->resting && r[vr_h] <= 0 && r[vr_v] < 0) {
        r[vr_bounces] += 1;
        r[vr_v] = -r[vr_e] * r[vr_v];
        r[vr_h] = DBL_MIN; /* just above the ground: z0 does not cross again at once */
        if (r[vr_v] < r[vr_v_min]) {
            b->resting = 1;
            r[vr_v] = 0;
            r[vr_h] = 0;
        }
        changed = 1;
    }
    if (!b->kicked && time_reached(b, r[vr_t_kick])) {
        b->kicked = 1;
        b->resting = 0;
        r[vr_v] += r[vr_kick];
        changed = 1;
    }
    b->thrusting = r[vr_a] > r[vr_threshold];
    *next_defined = 0;
    *next = 0;
    if (!b->kicked && r[vr_t_kick] >= 0) *next_defined = 1, *next = r[vr_t_kick];
    if (r[vr_t_terminate] >= 0 && (!*next_defined || r[vr_t_terminate] < *next))
        *next_defined = 1, *next = r[vr_t_terminate];
    calculate(b);
    return changed;
}

static int completed_step(Ball *b) {
    if (b->step_event_done || !time_reached(b, b->r[vr_step_event_at])) return 0;
    b->step_event_done = 1;
    return 1;
}

static Ball *new_ball(const char *name) {
    Ball *b = calloc(1, sizeof(Ball));
    if (!b) return NULL;
    memcpy(b->r, START, sizeof(START));
    b->name = name;
    calculate(b);
    return b;
}

static void reset_ball(Ball *b) {
    memcpy(b->r, START, sizeof(START));
    b->thrusting = b->kicked = b->step_event_done = b->resting = 0;
    calculate(b);
}

static int set_real(Ball *b, const unsigned int vr[], size_t n, const double value[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARIABLES || vr[i] == vr_der_h || vr[i] == vr_der_v || vr[i] == vr_z0 ||
            vr[i] == vr_z1)
            return 0;
        b->r[vr[i]] = value[i];
    }
    calculate(b);
    return 1;
}

static int get_real(Ball *b, const unsigned int vr[], size_t n, double value[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARIABLES) return 0;
        value[i] = b->r[vr[i]];
    }
    return 1;
}

static void set_states(Ball *b, const double x[]) {
    b->r[vr_h] = x[0], b->r[vr_v] = x[1];
    calculate(b);
}

static void get_states(const Ball *b, double x[]) { x[0] = b->r[vr_h], x[1] = b->r[vr_v]; }

static void get_derivatives(const Ball *b, double dx[]) {
    dx[0] = b->r[vr_der_h], dx[1] = b->r[vr_der_v];
}

static void get_indicators(const Ball *b, double z[]) { z[0] = b->r[vr_z0], z[1] = b->r[vr_z1]; }

#if FMI_VERSION == 2
#include "fmi2Functions.h"

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String token,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)token, (void)location, (void)visible, (void)loggingOn, (void)cb;
    return type == fmi2ModelExchange ? new_ball(name) : NULL;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    (void)c, (void)on, (void)n, (void)categories;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined, (void)tol, (void)stopDefined, (void)stop;
    ((Ball *)c)->r[vr_time] = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Ball *b = (Ball *)c;
    b->thrusting = b->r[vr_a] > b->r[vr_threshold];
    calculate(b);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { reset_ball((Ball *)c); return fmi2OK; }

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    return set_real((Ball *)c, vr, n, value) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    return get_real((Ball *)c, vr, n, value) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    int terminate, defined;
    double next;
    const int changed = event_update((Ball *)c, &terminate, &defined, &next);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = terminate ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = defined ? fmi2True : fmi2False;
    info->nextEventTime = next;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetPrior,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetPrior;
    *enterEventMode = completed_step((Ball *)c) ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    Ball *b = (Ball *)c;
    b->r[vr_time] = time;
    calculate(b);
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    if (nx != 2) return fmi2Error;
    set_states((Ball *)c, x);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    if (nx != 2 || time_reached((Ball *)c, ((Ball *)c)->r[vr_fail_at])) return fmi2Error;
    get_derivatives((Ball *)c, dx);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    if (nz != 2) return fmi2Error;
    get_indicators((Ball *)c, z);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    if (nx != 2) return fmi2Error;
    get_states((Ball *)c, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)c;
    if (nx != 2) return fmi2Error;
    x_nominal[0] = x_nominal[1] = 1.0;
    return fmi2OK;
}

#else
#include "fmi3Functions.h"

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String path,
                                          fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment environment,
                                          fmi3LogMessageCallback logMessage) {
    (void)token, (void)path, (void)visible, (void)loggingOn, (void)environment;
    (void)logMessage;
    return new_ball(name);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String path,
                                         fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference required[], size_t n,
                                         fmi3InstanceEnvironment environment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback update) {
    (void)name, (void)token, (void)path, (void)visible, (void)loggingOn, (void)eventModeUsed;
    (void)earlyReturnAllowed, (void)required, (void)n, (void)environment, (void)logMessage;
    (void)update;
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token,
                                               fmi3String path, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment environment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lock,
                                               fmi3UnlockPreemptionCallback unlock) {
    (void)name, (void)token, (void)path, (void)visible, (void)loggingOn, (void)environment;
    (void)logMessage, (void)clockUpdate, (void)lock, (void)unlock;
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n,
                               const fmi3String categories[]) {
    (void)c, (void)on, (void)n, (void)categories;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDefined,
                                       fmi3Float64 stop) {
    (void)tolDefined, (void)tol, (void)stopDefined, (void)stop;
    ((Ball *)c)->r[vr_time] = start;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Ball *b = (Ball *)c;
    b->thrusting = b->r[vr_a] > b->r[vr_threshold];
    calculate(b);
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { reset_ball((Ball *)c); return fmi3OK; }

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                          const fmi3Float64 value[], size_t nValues) {
    if (nValues != n) return fmi3Error;
    return set_real((Ball *)c, vr, n, value) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                          fmi3Float64 value[], size_t nValues) {
    if (nValues != n) return fmi3Error;
    return get_real((Ball *)c, vr, n, value) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) { (void)c; return fmi3OK; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *again, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextDefined, fmi3Float64 *next) {
    int stop, defined;
    *valuesChanged = event_update((Ball *)c, &stop, &defined, next);
    *again = fmi3False;
    *terminate = stop;
    *nominalsChanged = fmi3False;
    *nextDefined = defined;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { (void)c; return fmi3OK; }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetPrior,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetPrior;
    *enterEventMode = completed_step((Ball *)c);
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    Ball *b = (Ball *)c;
    b->r[vr_time] = time;
    calculate(b);
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    if (nx != 2) return fmi3Error;
    set_states((Ball *)c, x);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
    if (nx != 2 || time_reached((Ball *)c, ((Ball *)c)->r[vr_fail_at])) return fmi3Error;
    get_derivatives((Ball *)c, dx);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) {
    if (nz != 2) return fmi3Error;
    get_indicators((Ball *)c, z);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    if (nx != 2) return fmi3Error;
    get_states((Ball *)c, x);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t nx) {
    (void)c;
    if (nx != 2) return fmi3Error;
    nominals[0] = nominals[1] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    (void)c;
    *n = 2;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    (void)c;
    *n = 2;
    return fmi3OK;
}
#endif
