/* The co-simulation solver: an embedded Dormand-Prince 5(4) integrator with step-size control,
 * run inside doStep with the inputs held constant (zero-order hold) over the step. */
#ifndef COSIMULATION_H
#define COSIMULATION_H

#include "instance.h"

/* Integrate from instance->time to instance->time + h, ending exactly on the communication
 * point. On failure the problem is logged and the instance enters ModelError. */
Status doStep(ModelInstance *instance, double h);

#endif
