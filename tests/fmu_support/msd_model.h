/* The mass-spring-damper of the test FMUs: m x'' + c x' + k x = F, states (x, v), written
 * as x' = v, v' = ((-k/m) x + (-c/m) v) + (1/m) F so that the derivatives are, bit for bit,
 * A x + B u of the native LTI plant with A = [[0, 1], [-k/m, -c/m]], B = [[0], [1/m]]
 * (compiled with -ffp-contract=off: no fused multiply-add).
 *
 * Events: the event indicator is x; each state event at which the sign of x has changed
 * increments `crossings`. A time event at t = 1.234 s records its time in `t_event`.
 * Co-Simulation integrates with classical RK4 in substeps of at most 0.1 ms and counts the
 * sign changes of x at the substep ends. */
#include <math.h>

#define T_EVENT 1.234
#define CS_SUBSTEP 1e-4

enum { VR_X, VR_V, VR_DX, VR_DV, VR_F, VR_M, VR_K, VR_C, VR_CROSSINGS, VR_T_EVENT, VR_TIME };

typedef struct {
    double t, x, v, F, m, k, c, crossings, t_event;
    int pos, done, cs;
} Model;

static void model_init(Model *s) {
    s->t = 0.0; s->x = 0.0; s->v = 0.0; s->F = 0.0;
    s->m = 1.0; s->k = 4.0; s->c = 0.4;
    s->crossings = 0.0; s->t_event = -1.0;
    s->pos = 0; s->done = 0;
}

static void model_derivatives(const Model *s, double x, double v, double *dx, double *dv) {
    *dx = v;
    *dv = ((-s->k / s->m) * x + (-s->c / s->m) * v) + (1.0 / s->m) * s->F;
}

static int model_get(const Model *s, unsigned vr, double *out) {
    double dx, dv;
    model_derivatives(s, s->x, s->v, &dx, &dv);
    switch (vr) {
    case VR_X: *out = s->x; return 1;
    case VR_V: *out = s->v; return 1;
    case VR_DX: *out = dx; return 1;
    case VR_DV: *out = dv; return 1;
    case VR_F: *out = s->F; return 1;
    case VR_M: *out = s->m; return 1;
    case VR_K: *out = s->k; return 1;
    case VR_C: *out = s->c; return 1;
    case VR_CROSSINGS: *out = s->crossings; return 1;
    case VR_T_EVENT: *out = s->t_event; return 1;
    case VR_TIME: *out = s->t; return 1;
    default: return 0;
    }
}

static int model_set(Model *s, unsigned vr, double v) {
    switch (vr) {
    case VR_X: s->x = v; return 1;
    case VR_V: s->v = v; return 1;
    case VR_F: s->F = v; return 1;
    case VR_M: s->m = v; return 1;
    case VR_K: s->k = v; return 1;
    case VR_C: s->c = v; return 1;
    default: return 0;
    }
}

/* The end of initialization: the sign of x is the reference for the crossings. */
static void model_initialized(Model *s) { s->pos = s->x > 0.0; }

/* Event mode: a crossing if the sign of x changed; the time event when its time has come. */
static void model_event(Model *s) {
    int pos = s->x > 0.0;
    if (pos != s->pos) s->crossings += 1.0;
    s->pos = pos;
    if (!s->done && s->t >= T_EVENT) { s->t_event = s->t; s->done = 1; }
}

static void model_cs_step(Model *s, double t, double h) {
    int n = (int)ceil(h / CS_SUBSTEP);
    if (n < 1) n = 1;
    double dt = h / n;
    for (int i = 0; i < n; i++) {
        double x = s->x, v = s->v, k1x, k1v, k2x, k2v, k3x, k3v, k4x, k4v;
        model_derivatives(s, x, v, &k1x, &k1v);
        model_derivatives(s, x + 0.5 * dt * k1x, v + 0.5 * dt * k1v, &k2x, &k2v);
        model_derivatives(s, x + 0.5 * dt * k2x, v + 0.5 * dt * k2v, &k3x, &k3v);
        model_derivatives(s, x + dt * k3x, v + dt * k3v, &k4x, &k4v);
        s->x = x + dt / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        s->v = v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        s->t = t + (i + 1) * dt;
        model_event(s);
    }
    s->t = t + h;
}
