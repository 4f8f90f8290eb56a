/* MaglevScenario: the deterministic disturbance scenarios of cosim/scenarios.py (the gradient
 * entry of the track and the load ramp) as a source FMU on the shared FMI plumbing of fmu/src.
 * The value references are read by fmu/source_fmu.py, which writes the model descriptions from
 * the variable table (cosim/export/scenario.py); the scenario's numbers are parameters. */
#ifndef CONFIG_H
#define CONFIG_H

#include "start_values.h"

#define N_STATES 0 /* a function of time: nothing to integrate */
#define N_EVENT_INDICATORS 0
#define HAS_EVENTS 0
#define PROVIDES_DIRECTIONAL_DERIVATIVE 0

typedef enum {
    vr_time = 0,
    /* outputs: the plant's disturbance inputs */
    vr_zt_dot = 1, vr_M = 2,
    /* Track: the gradient entry */
    vr_speed_m_s = 3, vr_gradient = 4, vr_accel_m_s2 = 5, vr_jerk_m_s3 = 6, vr_start_s = 7,
    /* MassRamp: the load variation (a constant mass is a ramp from it to itself) */
    vr_mass_start_kg = 8, vr_mass_end_kg = 9, vr_ramp_start_s = 10, vr_ramp_end_s = 11
} ValueReference;

typedef struct {
    double zt_dot, M;
    double speed_m_s, gradient, accel_m_s2, jerk_m_s3, start_s;
    double mass_start_kg, mass_end_kg, ramp_start_s, ramp_end_s;
} ModelData;

#endif
