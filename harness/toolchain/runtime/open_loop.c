/* The open loop of harness/fmi/simulation.py (simulate, Co-Simulation) with no Python per step:
 * for each step k = 1..n set the step's inputs (precomputed, or none), doStep from grid[k-1] to
 * grid[k], read the recorded outputs into row k. The calls and the time arithmetic are those
 * of the Python loop, so both give the same numbers. Anything but a plain step (an FMI 2 status
 * other than OK or warning; an FMI 3 early return, request to terminate or error) stops the
 * loop after that doStep, and the caller finishes that step as the Python loop would (it
 * resolves the status) and calls again from the next step. Compiled on first use. */
#include <stddef.h>

#include "fmi_calls.h"

/* what ended the loop (out[1]) */
enum { END_OK = 0, END_STEP = 1, END_SET = 2, END_GET = 3 };

/* out: [k where it stopped (n + 1 when done), END_*, FMI status, FMI 3 terminate, FMI 3 early return]
 * and *last: FMI 3 lastSuccessfulTime */
void open_loop(const Unit *P, long k0, long n, const double *grid, const unsigned *u_vr, int n_u, const double *U,
               const unsigned *r_vr, int n_r, double *Y, long *out, double *last) {
    long k;
    int st = 0, event = 0, term = 0, early = 0;
    for (k = k0; k <= n; k++) {
        double t = grid[k - 1], h = grid[k] - grid[k - 1];
        if (n_u > 0 && (st = set_(P, u_vr, n_u, U + (k - 1) * n_u)) > 1) { out[1] = END_SET; goto done; }
        if (P->fmi == 2) {
            st = ((step2_t)P->step)(P->comp, t, h, 1);
            if (st > 1) { out[1] = END_STEP; goto done; }
        } else {
            st = ((step3_t)P->step)(P->comp, t, h, 1, &event, &term, &early, last);
            if (st > 1 || term || early) { out[1] = END_STEP; goto done; }
        }
        if ((st = get_(P, r_vr, n_r, Y + k * n_r)) > 1) { out[1] = END_GET; goto done; }
    }
    out[1] = END_OK;
    st = 0;
done:
    out[0] = k; out[2] = st; out[3] = term; out[4] = early;
}
