/* Lockstep helper of harness/batch.py: one call sets the inputs, reads the signals tracked
 * at every step (after the inputs, as the recorder reads them), steps and reads the
 * measurements of B instances of one FMU (any exporter, FMI 2 or 3), through the FMU's own
 * FMI functions; another sets the inputs and reads the recorded variables. Compiled on first
 * use; it only loops, all the work is the FMU's. */
#include "fmi_calls.h"

/* status[i]: the FMI status of instance i (> 1: the call that failed ended its step) */
void batch_step(int fmi, int B, void **comps, const int *active, void *set, void *step, void *get,
                const unsigned *wvr, int nw, const double *U, double t, double h,
                const unsigned *rvr, int nr, double *Y, const unsigned *tvr, int nt, double *Tr, int *status) {
    int i;
    for (i = 0; i < B; i++) {
        Unit u = {comps[i], fmi, set, get, step};
        int st;
        if (!active[i]) continue;
        st = set_(&u, wvr, nw, U + (size_t)i * nw);
        if (st <= 1 && nt > 0) st = get_(&u, tvr, nt, Tr + (size_t)i * nt);
        if (st <= 1) st = step_(&u, t, h);
        if (st <= 1) st = get_(&u, rvr, nr, Y + (size_t)i * nr);
        status[i] = st < 0 ? 0 : st;          /* an FMI 3 early return is not an error here */
    }
}

/* The recording of a lockstep step: set the inputs, then read the recorded variables (and,
 * with nt > 0, the tracked ones) of every active instance. status[i]: the first FMI status
 * above OK-or-warning, and which call gave it in call[i] (CALL_SET or CALL_GET). */
void batch_record(int fmi, int B, void **comps, const int *active, void *set, void *get,
                  const unsigned *wvr, int nw, const double *U, const unsigned *rvr, int nr, double *R,
                  const unsigned *tvr, int nt, double *Tr, int *status, int *call) {
    int i;
    for (i = 0; i < B; i++) {
        Unit u = {comps[i], fmi, set, get, NULL};
        int st;
        if (!active[i]) continue;
        call[i] = CALL_SET;
        st = set_(&u, wvr, nw, U + (size_t)i * nw);
        if (st <= 1) { call[i] = CALL_GET; st = get_(&u, rvr, nr, R + (size_t)i * nr); }
        if (st <= 1 && nt > 0) st = get_(&u, tvr, nt, Tr + (size_t)i * nt);
        status[i] = st;
    }
}
