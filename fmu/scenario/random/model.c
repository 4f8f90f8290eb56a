/* MaglevScenario, random track: at the grid point t_k = t0 + k·h the rail velocity is
 * RandomTrack's k-th draw, sigma·z_k with sigma = sqrt(2π²·A_r·V/h) in the order of operations
 * of cosim/scenarios.py and z_k the k-th standard normal of the seeded stream (rail_table.h),
 * which is what NumPy's normal(0, sigma) returns for that draw. The draws exist only at the
 * grid points, so the FMU refuses any other time, a step other than h, a start elsewhere than
 * t0 and a time beyond the table; and the numbers the table was drawn for cannot be set. */
#include <math.h>

#include "instance.h"
#include "rail_table.h"

void setStartValues(ModelInstance *instance) {
    ModelData *m = &instance->data;
    m->roughness_m = START_roughness_m; m->speed_m_s = START_speed_m_s;
    m->mass_kg = START_mass_kg; m->seed = START_seed; m->grid_start_s = START_grid_start_s;
    m->grid_step_s = START_grid_step_s; m->grid_end_s = START_grid_end_s;
    m->last_sample = -1;
}

/* The grid point of time t, or -1 (with the problem set) when t is none of the table's. */
static long samplePoint(ModelInstance *instance, double t) {
    const ModelData *m = &instance->data;
    const double position = (t - m->grid_start_s) / m->grid_step_s;
    const double k = nearbyint(position);
    if (!(fabs(position - k) <= 1e-6)) {
        setProblem(instance, "not a point of the grid t0 + k*h (t0 = %g s, h = %g s) of the "
                   "draws: step the FMU by h", m->grid_start_s, m->grid_step_s);
        return -1;
    }
    if (!(k >= 0 && k < TABLE_SAMPLES)) {
        setProblem(instance, "beyond the table of rail velocities (%g to %g s): export the "
                   "scenario again for a longer run", m->grid_start_s, m->grid_end_s);
        return -1;
    }
    return (long)k;
}

Status calculateValues(ModelInstance *instance) {
    ModelData *m = &instance->data;
    if (instance->type == ModelExchange) {
        return setProblem(instance, "the random track is a sequence of draws on the "
                          "communication grid, not a function of time: use Co-Simulation");
    }
    long k = 0;
    if (instance->state != Instantiated) { /* before: the start values, at t0 */
        k = samplePoint(instance, instance->time);
        if (k < 0) return Error;
        if (m->last_sample < 0 && k != 0) {
            return setProblem(instance, "the draws start at t0 = %g s: start the experiment "
                              "there", m->grid_start_s);
        }
        if (m->last_sample >= 0 && k != m->last_sample && k != m->last_sample + 1) {
            return setProblem(instance, "a step from t = %.9g s: the draws are for steps of "
                              "h = %g s; step by h, or export the scenario for another step",
                              m->grid_start_s + (double)m->last_sample * m->grid_step_s,
                              m->grid_step_s);
        }
        m->last_sample = k;
    }
    const double sigma = sqrt(2.0 * PI_SQUARED * m->roughness_m * m->speed_m_s
                              / m->grid_step_s);
    m->zt_dot = 0.0 + sigma * STANDARD_NORMALS[k]; /* NumPy's loc + scale * gauss */
    m->M = m->mass_kg;
    return OK;
}

static double *variable(ModelData *m, ValueReference vr) {
    switch (vr) {
    case vr_zt_dot: return &m->zt_dot;                case vr_M: return &m->M;
    case vr_roughness_m: return &m->roughness_m;      case vr_speed_m_s: return &m->speed_m_s;
    case vr_mass_kg: return &m->mass_kg;              case vr_seed: return &m->seed;
    case vr_grid_start_s: return &m->grid_start_s;    case vr_grid_step_s: return &m->grid_step_s;
    case vr_grid_end_s: return &m->grid_end_s;
    case vr_time: break;
    }
    return NULL;
}

Status getFloat64(ModelInstance *instance, ValueReference vr, double *value) {
    if (vr == vr_time) {
        *value = instance->time;
        return OK;
    }
    const double *v = variable(&instance->data, vr);
    if (!v) {
        logError(instance, "unknown value reference %u", (unsigned)vr);
        return Error;
    }
    *value = *v;
    return OK;
}

Status setFloat64(ModelInstance *instance, ValueReference vr, double value) {
    double *v = variable(&instance->data, vr);
    if (!v) {
        logError(instance, "unknown value reference %u", (unsigned)vr);
        return Error;
    }
    if (vr < vr_roughness_m) {
        logError(instance, "%s is an output and cannot be set", variableName(vr));
        return Error;
    }
    if (vr >= vr_seed && value != *v) {
        logError(instance, "%s = %g cannot be set: the table of rail velocities was drawn at "
                 "export for seed %.0f on the grid %g s + k*%g s to %g s; export the scenario "
                 "again for another", variableName(vr), value, instance->data.seed,
                 instance->data.grid_start_s, instance->data.grid_step_s,
                 instance->data.grid_end_s);
        return Error;
    }
    if (!(instance->state & (Instantiated | InitializationMode))) {
        logError(instance, "parameter %s is fixed: set it before exiting initialization mode",
                 variableName(vr));
        return Error;
    }
    *v = value;
    return OK;
}

void getContinuousStates(ModelInstance *instance, double x[]) { (void)instance; (void)x; }
void setContinuousStates(ModelInstance *instance, const double x[]) { (void)instance; (void)x; }
void getDerivatives(ModelInstance *instance, double dx[]) { (void)instance; (void)dx; }
void getNominals(ModelInstance *instance, double nominals[]) { (void)instance; (void)nominals; }
