/* MaglevScenario: rail velocity and suspended mass as functions of time, the formulas of
 * cosim/scenarios.py (Track.rail_velocity, MassRamp.mass) in the same order of operations, so
 * that the FMU's outputs at a communication point are the values the project's master samples
 * there (both are held over the step that follows). */
#include <math.h>

#include "instance.h"

void setStartValues(ModelInstance *instance) {
    ModelData *m = &instance->data;
    m->speed_m_s = START_speed_m_s; m->gradient = START_gradient;
    m->accel_m_s2 = START_accel_m_s2; m->jerk_m_s3 = START_jerk_m_s3; m->start_s = START_start_s;
    m->mass_start_kg = START_mass_start_kg; m->mass_end_kg = START_mass_end_kg;
    m->ramp_start_s = START_ramp_start_s; m->ramp_end_s = START_ramp_end_s;
}

/* Track.rail_velocity: a jerk- and acceleration-limited rise to speed·gradient. */
static double railVelocity(const ModelData *m, double t) {
    const double v_end = m->speed_m_s * m->gradient, j = m->jerk_m_s3;
    if (v_end == 0.0) return 0.0;
    const double a = fmin(m->accel_m_s2, sqrt(fabs(v_end) * j));
    const double t_jerk = a / j, t_const = fabs(v_end) / a - t_jerk;
    const double tau = fmax(t - m->start_s, 0.0);
    const double t1 = t_jerk, t2 = t_jerk + t_const, t3 = t2 + t_jerk;
    double v;
    if (tau < t1) {
        v = 0.5 * j * (tau * tau);
    } else if (tau < t2) {
        v = 0.5 * j * (t1 * t1) + a * (tau - t1);
    } else if (tau < t3) {
        v = fabs(v_end) - 0.5 * j * ((t3 - tau) * (t3 - tau));
    } else {
        v = fabs(v_end);
    }
    return v_end > 0 ? v : -v;
}

Status calculateValues(ModelInstance *instance) {
    ModelData *m = &instance->data;
    if (!(m->ramp_end_s > m->ramp_start_s)) {
        return setProblem(instance, "the load ramp must end after it starts: ramp_end_s %g s "
                          "<= ramp_start_s %g s", m->ramp_end_s, m->ramp_start_s);
    }
    const double t = instance->time;
    m->zt_dot = railVelocity(m, t);
    const double frac = fmin(fmax((t - m->ramp_start_s) / (m->ramp_end_s - m->ramp_start_s),
                                  0.0), 1.0);
    m->M = m->mass_start_kg + frac * (m->mass_end_kg - m->mass_start_kg);
    return OK;
}

static double *variable(ModelData *m, ValueReference vr) {
    switch (vr) {
    case vr_zt_dot: return &m->zt_dot;            case vr_M: return &m->M;
    case vr_speed_m_s: return &m->speed_m_s;      case vr_gradient: return &m->gradient;
    case vr_accel_m_s2: return &m->accel_m_s2;    case vr_jerk_m_s3: return &m->jerk_m_s3;
    case vr_start_s: return &m->start_s;          case vr_mass_start_kg: return &m->mass_start_kg;
    case vr_mass_end_kg: return &m->mass_end_kg;  case vr_ramp_start_s: return &m->ramp_start_s;
    case vr_ramp_end_s: return &m->ramp_end_s;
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
    if (vr < vr_speed_m_s) {
        logError(instance, "%s is an output and cannot be set", variableName(vr));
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
