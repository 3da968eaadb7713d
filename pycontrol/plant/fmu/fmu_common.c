/*
 * What every core of the project's FMUs shares (see fmu_core.h): logging, the
 * call-sequence state machine's checks, argument checks, instance allocation and the FMU
 * state functions (a state is a copy of the core's state bytes, checked by the core before
 * it is taken). Hand-written and model-independent; it sees an instance through its Common
 * part only.
 */
#include "fmu_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* More elements than any request of these models needs: a negative size passed as size_t. */
#define MAX_ARRAY ((size_t)1 << 24)

/* ---- logging and the state machine ---------------------------------------------------- */

static void vlog(Instance* c, Status status, const char* category, const char* fmt, va_list ap) {
    char buf[1024];
    if (c == NULL || COMMON(c)->emit == NULL) return;
    /* errors and warnings are always reported; the rest only with logging on */
    if (status == STATUS_OK && !COMMON(c)->logging_on) return;
    vsnprintf(buf, sizeof buf, fmt, ap);
    COMMON(c)->emit(c, status, category, buf);
}

void core_log(Instance* c, Status status, const char* category, const char* fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(c, status, category, fmt, ap);
    va_end(ap);
}

Status core_error(Instance* c, const char* fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(c, STATUS_ERROR, "logStatusError", fmt, ap);
    va_end(ap);
    return STATUS_ERROR;
}

const char* core_mode_name(Mode mode) {
    switch (mode) {
    case MODE_INSTANTIATED: return "instantiated";
    case MODE_INITIALIZATION: return "initialization mode";
    case MODE_EVENT: return "event mode";
    case MODE_CONTINUOUS_TIME: return "continuous-time mode";
    case MODE_STEP: return "step mode";
    case MODE_TERMINATED: return "terminated";
    case MODE_ERROR: return "error (after a failed call: reset or free the instance)";
    }
    return "unknown";
}

int core_allowed(Instance* c, const char* function, unsigned allowed) {
    if (c == NULL) return 0; /* nothing to log to */
    if ((unsigned)COMMON(c)->mode & allowed) return 1;
    core_error(c, "%s: not allowed when the instance is %s", function, core_mode_name(COMMON(c)->mode));
    return 0;
}

int core_allowed_kind(Instance* c, const char* function, unsigned allowed, Kind kind) {
    if (c == NULL) return 0;
    if (COMMON(c)->kind != kind) {
        core_error(c, "%s is for %s; this instance is %s", function,
                   kind == KIND_ME ? "Model Exchange" : "Co-Simulation",
                   COMMON(c)->kind == KIND_ME ? "Model Exchange" : "Co-Simulation");
        return 0;
    }
    return core_allowed(c, function, allowed);
}

int core_array_ok(Instance* c, const char* function, const char* what, const void* array, size_t n) {
    if (n > MAX_ARRAY) {
        core_error(c, "%s: %s has %zu elements (a negative size?)", function, what, n);
        return 0;
    }
    if (n > 0 && array == NULL) {
        core_error(c, "%s: %s is NULL but has %zu elements", function, what, n);
        return 0;
    }
    return 1;
}

int core_pointer_ok(Instance* c, const char* function, const char* what, const void* pointer) {
    if (pointer != NULL) return 1;
    core_error(c, "%s: %s is NULL", function, what);
    return 0;
}

Status core_refuse_values(Instance* c, const char* function, const ValueReference vr[], size_t nvr, const char* why) {
    if (!core_array_ok(c, function, "the value references", vr, nvr)) return STATUS_ERROR;
    return nvr == 0 ? STATUS_OK : core_error(c, "%s", why);
}

Status core_no_variables(Instance* c, const char* function, const ValueReference vr[], size_t nvr) {
    if (!core_array_ok(c, function, "the value references", vr, nvr)) return STATUS_ERROR;
    if (nvr == 0) return STATUS_OK;
    return core_error(c, "%s: the model has no variable of this type (value reference %u)", function,
                      (unsigned)vr[0]);
}

Status core_check_step(Instance* c, double now, int stop_time_defined, double stop_time, double current_time,
                       double step, double* t_end) {
    if (!(step > 0) || !isfinite(step))
        return core_error(c, "communicationStepSize = %g must be finite and > 0", step);
    if (!isfinite(current_time) || fabs(current_time - now) > 1e-9 * (1 + fabs(now)))
        return core_error(c, "currentCommunicationPoint = %.17g s but the FMU is at %.17g s", current_time, now);
    *t_end = current_time + step;
    if (!isfinite(*t_end))
        return core_error(c, "the step from %g s by %g s ends beyond any time", current_time, step);
    /* stopTime given at initialization: stepping past it is an error (FMI 2.0 sec. 2.1.6,
       FMI 3.0 fmi3EnterInitializationMode), beyond an importer's rounding */
    if (stop_time_defined && *t_end > stop_time + 1e-9 * (1 + fabs(stop_time)))
        return core_error(c, "the step to %.17g s goes past stopTime = %.17g s", *t_end, stop_time);
    return STATUS_OK;
}

/* ---- instance life -------------------------------------------------------------------- */

Instance* core_new(size_t size, Kind kind, const char* name, const char* token, const char* expected_token,
                   int logging_on, Emit emit, void* env, void (*callback)(void)) {
    Common probe, *c;
    memset(&probe, 0, sizeof probe);
    probe.name = (char*)(name ? name : "");
    probe.emit = emit; probe.env = env; probe.callback = callback;
    if (token == NULL || strcmp(token, expected_token) != 0) {
        core_error((Instance*)&probe, "instantiation token %s does not match this binary (%s)",
                   token ? token : "(null)", expected_token);
        return NULL;
    }
    c = (Common*)calloc(1, size);
    if (c == NULL) { core_error((Instance*)&probe, "out of memory"); return NULL; }
    c->name = (char*)malloc(strlen(probe.name) + 1);
    if (c->name == NULL) { free(c); core_error((Instance*)&probe, "out of memory"); return NULL; }
    strcpy(c->name, probe.name);
    c->kind = kind;
    c->mode = MODE_INSTANTIATED;
    c->logging_on = logging_on;
    c->emit = emit; c->env = env; c->callback = callback;
    return (Instance*)c;
}

void core_free(Instance* c) {
    if (c == NULL) return;
    free(COMMON(c)->name);
    free(c);
}

/* ---- FMU state ------------------------------------------------------------------------ */

Status core_get_state(Instance* c, void** state) {
    void* s;
    if (!core_pointer_ok(c, "get FMU state", "the state pointer", state)) return STATUS_ERROR;
    s = *state ? *state : malloc(core_state_size());
    if (s == NULL) return core_error(c, "out of memory");
    memcpy(s, core_state(c), core_state_size());
    *state = s;
    return STATUS_OK;
}

Status core_set_state(Instance* c, const void* state) {
    if (!core_pointer_ok(c, "set FMU state", "the state", state)) return STATUS_ERROR;
    if (core_check_state(c, state) != STATUS_OK) return STATUS_ERROR;
    memcpy(core_state(c), state, core_state_size());
    core_state_restored(c);
    if (COMMON(c)->mode == MODE_ERROR) COMMON(c)->mode = COMMON(c)->kind == KIND_ME ? MODE_EVENT : MODE_STEP;
    return STATUS_OK;
}

Status core_free_state(Instance* c, void** state) {
    (void)c;
    if (state) { free(*state); *state = NULL; }
    return STATUS_OK;
}

Status core_serialize_state(Instance* c, const void* state, unsigned char* bytes, size_t size) {
    if (!core_pointer_ok(c, "serialize FMU state", "the state", state)
        || !core_array_ok(c, "serialize FMU state", "the byte array", bytes, size))
        return STATUS_ERROR;
    if (size != core_state_size())
        return core_error(c, "serialized state has %zu bytes, not %zu", size, core_state_size());
    memcpy(bytes, state, size);
    return STATUS_OK;
}

Status core_deserialize_state(Instance* c, const unsigned char* bytes, size_t size, void** state) {
    void* copy;
    if (!core_pointer_ok(c, "deserialize FMU state", "the state pointer", state)
        || !core_array_ok(c, "deserialize FMU state", "the byte array", bytes, size))
        return STATUS_ERROR;
    if (size != core_state_size())
        return core_error(c, "serialized state has %zu bytes, not %zu", size, core_state_size());
    copy = malloc(size);
    if (copy == NULL) return core_error(c, "out of memory");
    memcpy(copy, bytes, size); /* aligned for the core's check */
    if (core_check_state(c, copy) != STATUS_OK) { free(copy); return STATUS_ERROR; }
    if (*state == NULL) *state = copy;
    else { memcpy(*state, copy, size); free(copy); }
    return STATUS_OK;
}
