/* The FMI-version-neutral model instance: state machine, logging, and the interface that
 * model.c implements. fmi2Functions.c and fmi3Functions.c translate the standard's calls
 * into these functions; neither the physics nor this file includes an FMI header. */
#ifndef INSTANCE_H
#define INSTANCE_H

#include <stdbool.h>
#include <stddef.h>

#include "config.h"

typedef enum { OK, Warning, Discard, Error, Fatal } Status;

typedef enum { ModelExchange, CoSimulation } InterfaceType;

/* One bit per state, so that each FMI function can name the states it is legal in. */
typedef enum {
    Instantiated       = 1 << 0,
    InitializationMode = 1 << 1,
    EventMode          = 1 << 2,
    ContinuousTimeMode = 1 << 3,
    StepMode           = 1 << 4, /* FMI 2 "stepComplete" */
    Terminated         = 1 << 5,
    ModelError         = 1 << 6
} ModelState;

#define ANY_STATE 0x7F

typedef void (*LogFunction)(void *environment, const char *instanceName, Status status,
                            const char *category, const char *message);

typedef struct {
    char *instanceName;
    InterfaceType type;
    ModelState state;
    LogFunction log;
    void *environment;
    bool logEvents;      /* category "logEvents" */
    bool logStatusError; /* category "logStatusError" */
    double time;
    bool isDirty;        /* inputs, states or time changed since the last calculateValues */
    ModelData data;
    double stepSize;     /* the co-simulation solver's step-size suggestion, kept across steps */
    char problem[256];   /* why the last calculateValues failed, with the time */
} ModelInstance;

ModelInstance *createModelInstance(const char *instanceName, InterfaceType type, LogFunction log,
                                   void *environment, bool loggingOn);
void freeModelInstance(ModelInstance *instance);

void logEvent(ModelInstance *instance, const char *format, ...);
void logError(ModelInstance *instance, const char *format, ...);
/* Record (not log) why the values are invalid; returns Error. */
Status setProblem(ModelInstance *instance, const char *format, ...);

/* False (and an error logged) if function f is not legal in the current state. */
bool allowedIn(ModelInstance *instance, const char *f, int states);
Status setDebugLogging(ModelInstance *instance, bool loggingOn, size_t nCategories,
                       const char *const categories[]);
Status enterInitializationMode(ModelInstance *instance, double startTime);
Status exitInitializationMode(ModelInstance *instance);
void reset(ModelInstance *instance);
/* Recalculate if dirty; on failure log the problem and enter ModelError. */
Status updateValues(ModelInstance *instance);
/* Every function returning status > Warning moves the instance into ModelError. */
Status finish(ModelInstance *instance, Status status);

Status getFloat64s(ModelInstance *instance, const unsigned vr[], size_t nvr, double values[]);
Status setFloat64s(ModelInstance *instance, const unsigned vr[], size_t nvr,
                   const double values[]);
Status unknownValueReferences(ModelInstance *instance, const char *type, size_t nvr);

/* Implemented by model.c: the physics. */
void setStartValues(ModelInstance *instance);
Status calculateValues(ModelInstance *instance);
Status getFloat64(ModelInstance *instance, ValueReference vr, double *value);
Status setFloat64(ModelInstance *instance, ValueReference vr, double value);
void getContinuousStates(ModelInstance *instance, double x[]);
void setContinuousStates(ModelInstance *instance, const double x[]);
void getDerivatives(ModelInstance *instance, double dx[]);
void getNominals(ModelInstance *instance, double nominals[]);

#endif
