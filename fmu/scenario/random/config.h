/* MaglevScenario, random track: the rail velocity of cosim/scenarios.py's RandomTrack on one
 * communication grid, from the standard normal draws of its seeded NumPy stream that
 * cosim/export/scenario.py writes into rail_table.h at export. The value references are read
 * by fmu/source_fmu.py, which writes the model descriptions from the variable table. */
#ifndef CONFIG_H
#define CONFIG_H

#include "start_values.h"

#define N_STATES 0 /* a sequence on the grid: nothing to integrate */
#define N_EVENT_INDICATORS 0
#define HAS_EVENTS 0
#define PROVIDES_DIRECTIONAL_DERIVATIVE 0

typedef enum {
    vr_time = 0,
    /* outputs: the plant's disturbance inputs */
    vr_zt_dot = 1, vr_M = 2,
    /* RandomTrack's numbers that scale the draws, and the constant mass: settable */
    vr_roughness_m = 3, vr_speed_m_s = 4, vr_mass_kg = 5,
    /* what the table was drawn for: fixed at export */
    vr_seed = 6, vr_grid_start_s = 7, vr_grid_step_s = 8, vr_grid_end_s = 9
} ValueReference;

typedef struct {
    double zt_dot, M;
    double roughness_m, speed_m_s, mass_kg;
    double seed, grid_start_s, grid_step_s, grid_end_s;
    long last_sample; /* the grid point of the last evaluation; -1 before initialization */
} ModelData;

#endif
