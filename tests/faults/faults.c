/* MaglevFaults: a harmless stand-in for the maglev plant that misbehaves on request.
 *
 * It has the plant's interface (inputs V_coil, zt_dot, M; outputs G, I, Z_dot) and holds the
 * equilibrium G = 0.015 m, I = 10 A, Z_dot = 0, so that a controller regulating about it
 * outputs ~0 and a run proceeds normally until the fault time. The parameters choose the fault:
 *
 *   fault       0 none, 1 segfault, 2 abort, 3 hang, 4 return Discard, 5 return Error,
 *               6 return Fatal, 7 output NaN, 8 return Warning, 9 exit(3)
 *   fault_time  the first communication point at which doStep misbehaves [s]
 *   fault_call  0 fmi2DoStep, 1 fmi2ExitInitializationMode, 2 fmi2GetReal
 *   discard_max_step  with fault 4: steps no longer than this succeed [s] (0: none does)
 *
 * fmi2Instantiate itself crashes for the instance name "crash-in-instantiate" (the parameters
 * cannot be set before it), and logs a line for "log-in-instantiate". Every fault is announced through the logger callback first, so a
 * test can check that the FMU's last words reach the user.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

enum { vr_V_coil, vr_zt_dot, vr_M, vr_G, vr_I, vr_Z_dot, vr_fault, vr_fault_time, vr_fault_call,
       vr_discard_max_step, N_VARIABLES };

enum { NONE, SEGFAULT, ABORT, HANG, DISCARD, ERROR, FATAL, OUTPUT_NAN, WARNING, EXIT };
enum { IN_DO_STEP, IN_EXIT_INITIALIZATION, IN_GET_REAL };

static const char *FAULT_NAMES[] = {"none", "segfault", "abort", "hang", "discard", "error",
                                    "fatal", "nan", "warning", "exit"};
static const char *CALL_NAMES[] = {"fmi2DoStep", "fmi2ExitInitializationMode", "fmi2GetReal"};
static const char *STATUS_NAMES[] = {"OK", "Warning", "Discard", "Error", "Fatal"};

typedef struct {
    fmi2Real values[N_VARIABLES];
    fmi2Real time;
    fmi2Boolean nan_outputs;
    fmi2String name;
    fmi2CallbackFunctions cb;
} Instance;

static const fmi2Real START[N_VARIABLES] = {100.0, 0.0, 1000.0, 0.015, 10.0, 0.0, 0.0, 0.0,
                                            0.0, 0.0};

static fmi2Status misbehave(Instance *m, int call, fmi2Real step) {
    int fault = (int)m->values[vr_fault];
    fmi2Status status = fmi2OK;
    if (fault <= NONE || fault > EXIT || (int)m->values[vr_fault_call] != call) return fmi2OK;
    if (call == IN_DO_STEP && m->time < m->values[vr_fault_time] - 1e-12) return fmi2OK;
    m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Warning, "logStatusWarning",
                 "injected fault %s in %s at t = %g s", FAULT_NAMES[fault], CALL_NAMES[call],
                 m->time);
    switch (fault) {
    case SEGFAULT: {
        volatile int *volatile p = NULL; /* both volatile, or gcc drops the store */
        *p = 1;
        break;
    }
    case ABORT: abort();
    case HANG: for (;;) sleep(1);
    case EXIT: _exit(3);
    case DISCARD:
        if (step > 0 && step <= m->values[vr_discard_max_step]) return fmi2OK;
        status = fmi2Discard;
        break;
    case ERROR: status = fmi2Error; break;
    case FATAL: status = fmi2Fatal; break;
    case WARNING: status = fmi2Warning; break;
    case OUTPUT_NAN: m->nan_outputs = fmi2True; return fmi2OK;
    }
    m->cb.logger(m->cb.componentEnvironment, m->name, status, "logStatusError",
                 "%s returns %s at t = %g s (injected)", CALL_NAMES[call],
                 STATUS_NAMES[status], m->time);
    return status;
}

static fmi2Status unsupported(fmi2Component c, const char *function) {
    Instance *m = (Instance *)c;
    m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Error, "logStatusError",
                 "%s is not supported", function);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    (void)c; (void)on; (void)n; (void)categories;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String token,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *m;
    (void)token; (void)location; (void)visible; (void)loggingOn;
    if (type != fmi2CoSimulation || !cb || !cb->logger) return NULL;
    if (name && strcmp(name, "crash-in-instantiate") == 0) {
        volatile int *volatile p = NULL;
        *p = 1;
    }
    m = calloc(1, sizeof(Instance));
    if (!m) return NULL;
    m->cb = *cb;
    m->name = strdup(name ? name : "");
    if (!m->name) {
        free(m);
        return NULL;
    }
    memcpy(m->values, START, sizeof(START));
    if (strcmp(m->name, "log-in-instantiate") == 0)
        cb->logger(cb->componentEnvironment, m->name, fmi2OK, "logStatusWarning",
                   "instantiated %s", m->name);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *m = (Instance *)c;
    if (!m) return;
    free((void *)m->name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    ((Instance *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return misbehave((Instance *)c, IN_EXIT_INITIALIZATION, 0.0);
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *m = (Instance *)c;
    memcpy(m->values, START, sizeof(START));
    m->time = 0.0;
    m->nan_outputs = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    Instance *m = (Instance *)c;
    size_t i;
    fmi2Status status = misbehave(m, IN_GET_REAL, 0.0);
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_VARIABLES) return unsupported(c, "fmi2GetReal of this value reference");
        value[i] = m->values[vr[i]];
        if (m->nan_outputs && vr[i] >= vr_G && vr[i] <= vr_Z_dot) value[i] = NAN;
    }
    return status;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    Instance *m = (Instance *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_VARIABLES || (vr[i] >= vr_G && vr[i] <= vr_Z_dot))
            return unsupported(c, "fmi2SetReal of this value reference");
        m->values[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *m = (Instance *)c;
    fmi2Status status;
    (void)noSetPrior;
    /* FMI: a step starts where the last one ended. Checking it makes the FMU notice a master
     * that redoes a discarded step from the wrong state, or skips part of it. */
    if (fabs(t - m->time) > 1e-12 * (1 + fabs(t))) {
        if (m->cb.logger)
            m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Error, "logStatusError",
                         "doStep from t = %.17g s, but the FMU is at t = %.17g s", t, m->time);
        return fmi2Error;
    }
    status = misbehave(m, IN_DO_STEP, h);
    if (status == fmi2OK || status == fmi2Warning) m->time = t + h;
    return status;
}

/* FMU state: a copy of the instance, so that a master can redo a discarded step */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    /* FMI: a non-NULL *state is a state this FMU made before: overwrite it, no new copy */
    Instance *copy = *state ? (Instance *)*state : malloc(sizeof(Instance));
    if (!copy) return fmi2Error;
    memcpy(copy, c, sizeof(Instance));
    *state = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    memcpy(c, state, sizeof(Instance));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    free(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer value[]) {
    (void)vr; (void)n; (void)value;
    return unsupported(c, "fmi2GetInteger");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean value[]) {
    (void)vr; (void)n; (void)value;
    return unsupported(c, "fmi2GetBoolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    (void)vr; (void)n; (void)value;
    return unsupported(c, "fmi2GetString");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer value[]) {
    (void)vr; (void)n; (void)value;
    return unsupported(c, "fmi2SetInteger");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean value[]) {
    (void)vr; (void)n; (void)value;
    return unsupported(c, "fmi2SetBoolean");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    (void)vr; (void)n; (void)value;
    return unsupported(c, "fmi2SetString");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s; (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[],
                                 size_t size) {
    (void)s; (void)bytes; (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *s) {
    (void)bytes; (void)size; (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *m = (Instance *)c;
    if (s != fmi2LastSuccessfulTime) return unsupported(c, "fmi2GetRealStatus of this kind");
    *value = m->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s,
                                fmi2Boolean *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
