/* The test mass-spring-damper (msd_model.h) as an FMI 3.0 FMU, Model Exchange and
 * Co-Simulation in one binary. The functions kairos calls are implemented here against the
 * standard header; the others are stubs (stubs.c, written by the test support). */
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"
#include "msd_model.h"

#define TOKEN "{8c4e810f-3df3-4a00-8276-176fa3c9f003}"
#define M ((Model *)instance)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    (void)instance; (void)on; (void)n; (void)cats;
    return fmi3OK;
}

static fmi3Instance make(fmi3String token, int cs) {
    if (!token || strcmp(token, TOKEN) != 0) return NULL;
    Model *s = calloc(1, sizeof(Model));
    if (!s) return NULL;
    model_init(s);
    s->cs = cs;
    return s;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res,
                                          fmi3Boolean visible, fmi3Boolean logging,
                                          fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)name; (void)res; (void)visible; (void)logging; (void)env; (void)log;
    return make(token, 0);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
                                         fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventMode,
                                         fmi3Boolean earlyReturn, const fmi3ValueReference req[], size_t nreq,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback upd) {
    (void)name; (void)res; (void)visible; (void)logging; (void)eventMode; (void)earlyReturn;
    (void)req; (void)nreq; (void)env; (void)log; (void)upd;
    return make(token, 1);
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tolDefined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDefined, fmi3Float64 stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    M->t = start;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) { model_initialized(M); return fmi3OK; }
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { (void)instance; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance instance) { (void)instance; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance instance) { int cs = M->cs; model_init(M); M->cs = cs; return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    if (nvr != nValues) return fmi3Error;
    for (size_t i = 0; i < nvr; i++)
        if (!model_get(M, vr[i], &values[i])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    if (nvr != nValues) return fmi3Error;
    for (size_t i = 0; i < nvr; i++)
        if (!model_set(M, vr[i], values[i])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextDefined, fmi3Float64 *next) {
    model_event(M);
    *needUpdate = fmi3False;
    *terminate = fmi3False;
    *nominalsChanged = fmi3False;
    *valuesChanged = fmi3False;
    *nextDefined = M->done ? fmi3False : fmi3True;
    *next = T_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { (void)instance; return fmi3OK; }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSet, fmi3Boolean *enter,
                                       fmi3Boolean *term) {
    (void)instance; (void)noSet;
    *enter = fmi3False;
    *term = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 t) { M->t = t; return fmi3OK; }

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    if (nx != 2) return fmi3Error;
    M->x = x[0];
    M->v = x[1];
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    if (nx != 2) return fmi3Error;
    model_derivatives(M, M->x, M->v, &dx[0], &dx[1]);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t ni) {
    if (ni != 1) return fmi3Error;
    z[0] = M->x;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    if (nx != 2) return fmi3Error;
    x[0] = M->x;
    x[1] = M->v;
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    (void)instance;
    for (size_t i = 0; i < nx; i++) x[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) { (void)instance; *n = 1; return fmi3OK; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) { (void)instance; *n = 2; return fmi3OK; }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { (void)instance; return fmi3OK; }

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *eventNeeded, fmi3Boolean *terminate, fmi3Boolean *early,
                      fmi3Float64 *last) {
    (void)noSet;
    if (!M->cs || h < 0.0) return fmi3Error;
    model_cs_step(M, t, h);
    *eventNeeded = fmi3False;
    *terminate = fmi3False;
    *early = fmi3False;
    *last = t + h;
    return fmi3OK;
}
