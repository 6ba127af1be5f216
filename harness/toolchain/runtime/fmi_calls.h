/* The FMI calls the master's C loops make (closed_loop.c, batch_helper.c), for FMI 2 and
 * FMI 3 alike: a unit is a component with its own set/get/doStep functions and its version. */
#ifndef BENCH_FMI_CALLS_H
#define BENCH_FMI_CALLS_H
#include <stddef.h>

typedef int (*set2_t)(void *, const unsigned *, size_t, const double *);
typedef int (*get2_t)(void *, const unsigned *, size_t, double *);
typedef int (*step2_t)(void *, double, double, int);
typedef int (*set3_t)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*get3_t)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*step3_t)(void *, double, double, int, int *, int *, int *, double *);

/* which call failed, as the C loops report it (harness/compiled.py: call_name) */
enum { CALL_GET = 1, CALL_SET = 2, CALL_STEP = 3 };

typedef struct {
    void *comp;
    int fmi;                 /* 2 or 3 */
    void *set, *get, *step;
} Unit;

static int set_(const Unit *u, const unsigned *vr, int n, const double *v) {
    if (n == 0) return 0;
    if (u->fmi == 2) return ((set2_t)u->set)(u->comp, vr, (size_t)n, v);
    return ((set3_t)u->set)(u->comp, vr, (size_t)n, v, (size_t)n);
}

static int get_(const Unit *u, const unsigned *vr, int n, double *v) {
    if (n == 0) return 0;
    if (u->fmi == 2) return ((get2_t)u->get)(u->comp, vr, (size_t)n, v);
    return ((get3_t)u->get)(u->comp, vr, (size_t)n, v, (size_t)n);
}

/* the FMI status (> 1 an error), or -1 when an FMI 3 unit asked to terminate or returned early */
static int step_(const Unit *u, double t, double h) {
    int st, event = 0, term = 0, early = 0;
    double last = 0.0;
    if (u->fmi == 2) return ((step2_t)u->step)(u->comp, t, h, 1);
    st = ((step3_t)u->step)(u->comp, t, h, 1, &event, &term, &early, &last);
    if (st > 1) return st;
    return (term || early) ? -1 : st;
}
#endif
