/* The FMU state, as the Reference FMUs keep it: a copy of the model instance. Everything in it
 * but the identity (name, interface type, logger, log categories) is state: the time, the mode,
 * every variable, the co-simulation solver's step size and the event flags. Restoring a state
 * therefore repeats the steps that followed it bit for bit.
 *
 * Serialized, a state is a header followed by the instance's bytes. The header carries a format
 * version, the size of the instance and the instantiation token, so that bytes written by
 * another model, another build of this one, or a platform with other sizes or byte order are
 * refused rather than copied into the instance. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"

#define STATE_MAGIC "FMUSTATE"
#define STATE_FORMAT 1u /* native byte order: written by a foreign one, it reads as another */

typedef struct {
    char magic[8];
    uint32_t format;
    uint32_t size; /* sizeof(ModelInstance) */
    char token[sizeof(INSTANTIATION_TOKEN)];
} StateHeader;

/* Copy src's state into dst, keeping dst's identity. */
static void copyState(ModelInstance *dst, const ModelInstance *src) {
    ModelInstance identity = *dst;
    memcpy(dst, src, sizeof(ModelInstance));
    dst->instanceName = identity.instanceName;
    dst->type = identity.type;
    dst->log = identity.log;
    dst->environment = identity.environment;
    dst->logEvents = identity.logEvents;
    dst->logStatusDiscard = identity.logStatusDiscard;
    dst->logStatusError = identity.logStatusError;
}

static bool isModelState(int state) {
    return state > 0 && state <= ANY_STATE && (state & (state - 1)) == 0; /* exactly one bit */
}

static Status refuse(ModelInstance *instance, const char *f, const char *why) {
    logError(instance, "%s: %s", f, why);
    return finish(instance, Error);
}

Status getFMUState(ModelInstance *instance, const char *f, void **state) {
    if (!state) return refuse(instance, f, "FMUstate is NULL");
    ModelInstance *copy = *state ? (ModelInstance *)*state : calloc(1, sizeof(ModelInstance));
    if (!copy) return refuse(instance, f, "out of memory");
    memcpy(copy, instance, sizeof(ModelInstance));
    /* the identity is not state: never let a copy's pointers be mistaken for live ones */
    copy->instanceName = NULL;
    copy->log = NULL;
    copy->environment = NULL;
    *state = copy;
    return OK;
}

Status setFMUState(ModelInstance *instance, const char *f, const void *state) {
    if (!state) return refuse(instance, f, "FMUstate is NULL");
    const ModelInstance *saved = (const ModelInstance *)state;
    if (saved->type != instance->type) {
        logError(instance, "%s: the state was saved by a %s instance, this one is %s", f,
                 saved->type == ModelExchange ? "Model Exchange" : "Co-Simulation",
                 instance->type == ModelExchange ? "Model Exchange" : "Co-Simulation");
        return finish(instance, Error);
    }
    copyState(instance, saved);
    logEvent(instance, "%s: restored the state at t = %.17g s", f, instance->time);
    return OK;
}

void freeFMUState(void **state) {
    if (!state) return;
    free(*state);
    *state = NULL;
}

size_t serializedFMUStateSize(void) { return sizeof(StateHeader) + sizeof(ModelInstance); }

Status serializeFMUState(ModelInstance *instance, const char *f, const void *state, void *bytes,
                         size_t size) {
    if (!state || !bytes) return refuse(instance, f, "FMUstate or serializedState is NULL");
    if (size != serializedFMUStateSize()) {
        logError(instance, "%s: size = %zu bytes, a serialized state has %zu", f, size,
                 serializedFMUStateSize());
        return finish(instance, Error);
    }
    StateHeader header;
    memset(&header, 0, sizeof(header));
    memcpy(header.magic, STATE_MAGIC, sizeof(header.magic));
    header.format = STATE_FORMAT;
    header.size = (uint32_t)sizeof(ModelInstance);
    memcpy(header.token, INSTANTIATION_TOKEN, sizeof(header.token));
    memcpy(bytes, &header, sizeof(header));
    memcpy((char *)bytes + sizeof(header), state, sizeof(ModelInstance));
    return OK;
}

Status deserializeFMUState(ModelInstance *instance, const char *f, const void *bytes,
                           size_t size, void **state) {
    if (!bytes || !state) return refuse(instance, f, "serializedState or FMUstate is NULL");
    static const char *notOurs = "the bytes are not a serialized state of this FMU";
    StateHeader header;
    if (size < sizeof(header)) return refuse(instance, f, notOurs);
    memcpy(&header, bytes, sizeof(header));
    if (memcmp(header.magic, STATE_MAGIC, sizeof(header.magic)) != 0) {
        return refuse(instance, f, notOurs);
    }
    if (header.format != STATE_FORMAT) {
        logError(instance, "%s: serialized state format %u, this FMU reads format %u (or the "
                 "bytes come from a platform of the other byte order)", f,
                 (unsigned)header.format, STATE_FORMAT);
        return finish(instance, Error);
    }
    if (header.size != sizeof(ModelInstance) || size != serializedFMUStateSize()) {
        logError(instance, "%s: the serialized state holds %zu bytes for an instance of %u, this "
                 "build has %zu: it was written by another build or platform", f,
                 size - sizeof(header), (unsigned)header.size, sizeof(ModelInstance));
        return finish(instance, Error);
    }
    if (memcmp(header.token, INSTANTIATION_TOKEN, sizeof(header.token)) != 0) {
        logError(instance, "%s: the serialized state belongs to the FMU with instantiation "
                 "token %.*s, this one is %s", f, (int)(sizeof(header.token) - 1), header.token,
                 INSTANTIATION_TOKEN);
        return finish(instance, Error);
    }
    ModelInstance *copy = calloc(1, sizeof(ModelInstance));
    if (!copy) return refuse(instance, f, "out of memory");
    memcpy(copy, (const char *)bytes + sizeof(header), sizeof(ModelInstance));
    if (!(copy->type == ModelExchange || copy->type == CoSimulation)
        || !isModelState((int)copy->state)) {
        free(copy);
        return refuse(instance, f, "the serialized state is corrupt (interface type or mode)");
    }
    copy->instanceName = NULL;
    copy->log = NULL;
    copy->environment = NULL;
    *state = copy;
    return OK;
}
