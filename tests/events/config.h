/* MaglevSkids: the maglev plant of fmu/model with landing skids and a load step, a plant with
 * real events for the tests (model.c says why and how). The value references of the plant's
 * variables are the plant's; tests/events/__init__.py holds the variable table. */
#ifndef CONFIG_H
#define CONFIG_H

#include "start_values.h"

#define N_STATES 3           /* I, Z_dot, G, as in the plant */
#define N_EVENT_INDICATORS 2 /* z_land (landing on the skids), z_lift (lift-off) */
#define HAS_EVENTS 1         /* discrete states contact and loaded; the load step's time event */
#define PROVIDES_DIRECTIONAL_DERIVATIVE 0 /* the contact mode's partials are not derived */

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
    /* co-simulation solver: tolerances and work budget per communication step */
    vr_rtol = 24, vr_atol = 25, vr_max_steps = 26,
    /* the skids and the load step */
    vr_G_skid = 27, vr_t_load = 28, vr_M_load = 29,
    /* discrete states (0 or 1), the skids' force, the event indicators */
    vr_contact = 30, vr_loaded = 31, vr_F_skid = 32, vr_z_land = 33, vr_z_lift = 34
} ValueReference;

typedef struct {
    double V_coil, zt_dot, M;
    double G, I, Z_dot, B, F, Z_ddot;
    double der_I, der_Z_dot, der_G;
    double Ms, Go, Rc, Lc, Io, Nc, Ap, Bo, g, Kb, Kf;
    double rtol, atol, max_steps;
    double G_skid, t_load, M_load;
    double contact, loaded, F_skid, z_land, z_lift;
} ModelData;

#endif
