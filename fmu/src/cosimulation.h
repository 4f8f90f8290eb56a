/* The co-simulation solver: an embedded Dormand-Prince 5(4) integrator with step-size control,
 * run inside doStep with the inputs held constant (zero-order hold) over the step.
 *
 * Events, for a model with HAS_EVENTS, are handled inside doStep, as an importer of its Model
 * Exchange interface would: after each accepted step the event indicators are compared with
 * those at its start; a change of domain (z > 0 or z <= 0) is located on the step's dense
 * output to EVENT_TIME_TOLERANCE (1e-12 s), the step is cut there and the event iteration run;
 * time events (nextEventTime) end a step exactly. An indicator that crosses and crosses back
 * within one accepted step goes unseen, as with any detection by sign changes. */
#ifndef COSIMULATION_H
#define COSIMULATION_H

#include "instance.h"

/* Integrate from instance->time to instance->time + h, ending exactly on the communication
 * point. On failure the problem is logged and the instance enters ModelError. A step that needs
 * more than max_steps solver steps ends early with Discard (logged), the instance still in Step
 * Mode at the last accepted time: the importer restores a saved FMU state and redoes it shorter. */
Status doStep(ModelInstance *instance, double h);

#endif
