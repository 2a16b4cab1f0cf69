/* A minimal FMI 2.0 Co-Simulation slave: two Real inputs q[1..2] (vr 0, 1) and two Real
 * outputs tau[1..2] (vr 2, 3) with tau = q (direct feedthrough). The baseline of
 * fmu/benches/dostep.rs: what an FMU costs an importer when it does nothing else. Only the
 * functions the `fmi` crate calls in the benchmark do real work; the rest answer fmi2Error.
 * Types are spelled out so that no FMI header is needed. */
#include <stdlib.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef int fmi2Status;

enum { fmi2OK = 0, fmi2Error = 3 };

#define EXPORT __attribute__((visibility("default")))

typedef struct {
    double q[2];
    double time;
} Slave;

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, int type, fmi2String guid,
                                     fmi2String resources, const void *functions,
                                     fmi2Boolean visible, fmi2Boolean logging) {
    (void)name; (void)guid; (void)resources; (void)functions; (void)visible; (void)logging;
    if (type != 1) /* fmi2CoSimulation */
        return NULL;
    return calloc(1, sizeof(Slave));
}

EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[]) {
    (void)c; (void)on; (void)n; (void)categories;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                                      fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    if (!c)
        return fmi2Error;
    ((Slave *)c)->time = start;
    return fmi2OK;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { return c ? fmi2OK : fmi2Error; }

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real value[]) {
    const Slave *s = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > 3)
            return fmi2Error;
        value[i] = s->q[vr[i] & 1]; /* q[j] or tau[j] = q[j] */
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real value[]) {
    Slave *s = c;
    for (size_t i = 0; i < n; i++)
        if (vr[i] > 1)
            return fmi2Error;
    for (size_t i = 0; i < n; i++)
        s->q[vr[i]] = value[i];
    return fmi2OK;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Slave *s = c;
    if (!(h > 0.0))
        return fmi2Error;
    s->time = t + h;
    return fmi2OK;
}

#define NO_VALUES(name, type)                                                                  \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, type v) {  \
        (void)c; (void)vr; (void)v;                                                            \
        return n == 0 ? fmi2OK : fmi2Error;                                                    \
    }
NO_VALUES(fmi2GetInteger, fmi2Integer *)
NO_VALUES(fmi2GetBoolean, fmi2Boolean *)
NO_VALUES(fmi2GetString, fmi2String *)
NO_VALUES(fmi2SetInteger, const fmi2Integer *)
NO_VALUES(fmi2SetBoolean, const fmi2Boolean *)
NO_VALUES(fmi2SetString, const fmi2String *)
