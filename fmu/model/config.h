/* MaglevSuspension: the variables of the EMS maglev plant (docs: docs/model.md).
 * The value references here are read by fmu/source_fmu.py, which writes the model descriptions;
 * start values come from the generated start_values.h (fmu.parameters.PAPER). */
#ifndef CONFIG_H
#define CONFIG_H

#include "start_values.h"

#define N_STATES 3 /* I, Z_dot, G: the order of x = [i, z_dot, gap] in docs/model.md */
#define N_EVENT_INDICATORS 0
#define HAS_EVENTS 0 /* no discrete states: no state or time events */

typedef enum {
    vr_time = 0, /* the independent variable, held by the instance */
    /* inputs */
    vr_V_coil = 1, vr_zt_dot = 2, vr_M = 3,
    /* outputs; G, I and Z_dot are also the continuous states */
    vr_G = 4, vr_I = 5, vr_Z_dot = 6, vr_B = 7, vr_F = 8, vr_Z_ddot = 9,
    /* state derivatives */
    vr_der_I = 10, vr_der_Z_dot = 11, vr_der_G = 12,
    /* parameters (Table I) and calculated parameters */
    vr_Ms = 13, vr_Go = 14, vr_Rc = 15, vr_Lc = 16, vr_Io = 17, vr_Nc = 18, vr_Ap = 19,
    vr_Bo = 20, vr_g = 21, vr_Kb = 22, vr_Kf = 23,
    /* co-simulation solver tolerances */
    vr_rtol = 24, vr_atol = 25
} ValueReference;

typedef struct {
    double V_coil, zt_dot, M;
    double G, I, Z_dot, B, F, Z_ddot;
    double der_I, der_Z_dot, der_G;
    double Ms, Go, Rc, Lc, Io, Nc, Ap, Bo, g, Kb, Kf;
    double rtol, atol;
} ModelData;

#endif
