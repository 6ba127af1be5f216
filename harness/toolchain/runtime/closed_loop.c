/* The compiled closed loop of harness/cosim.py: a plant FMU and a controller FMU (any
 * exporter, FMI 2 or 3, through their own FMI functions) stepped under sample-and-hold
 * with no Python in the loop. The sequence of FMI calls is the one of cosim.simulate's
 * Python loop, call for call and with the same time arithmetic, so both give the same
 * numbers; the run stops where the Python loop would stop and says why (the caller
 * words the reason from what is returned). Compiled on first use. */
#include <math.h>

#include "fmi_calls.h"

/* what ended the run (out[3]) */
enum { END_OK = 0, END_MEASUREMENT = 1, END_INPUT = 2, END_SAMPLE = 3, END_PLANT = 4, END_CONTROLLER = 5,
       END_TERMINATE = 6, END_TERMINATE_CONTROLLER = 7, END_PAUSE = 8 };

static int all_finite(const double *v, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* out: [records written, tracked steps written, step index where it ended, END_*, CALL_* (fmi_calls.h),
 *       FMI status, measurement not finite, (in) resume after the end]
 * The run is made in pieces [k_begin, k_end): a piece ends with END_PAUSE at the top of step k_end (the
 * caller's watch then looks at the wall clock), and the next piece goes on from there with the state
 * kept in y, u and out. A run that ended (END_OK at its last step k_begin) goes on over a longer
 * horizon n with out[7] = 1: step k_begin's inputs, tracked signals and record are already there, so
 * the piece starts with its doStep, and the FMI calls are those of a run made to n at once. */
void closed_loop(const Unit *P, const Unit *C, long k_begin, long k_end, long n, double t0, double h,
                 long record_every, long nrec,
                 const unsigned *p_read, const unsigned *c_in, int n_y,
                 const unsigned *c_out, const unsigned *p_write, int n_u,
                 const unsigned *c_sig, int n_sig, const unsigned *p_rec, int n_rec,
                 const unsigned *p_trk, int n_trk, const int *b_col, const double *b_lo, const double *b_hi, int n_b,
                 double *T, double *Y, double *Ui, double *S, double *Tt, double *D,
                 double *y, double *u, long *out) {
    long k = k_begin, k_rec = 0, k_trk = 0;
    int st, end = END_OK, call = 0, bad_y = 0, i, resumed = 0;
    double t = t0, tn;
#define FAIL(E, CALL, ST) do { end = (E); call = (CALL); st = (ST); goto done; } while (0)
    st = 0;
    if (k_begin == 0) {
        if ((st = get_(P, p_read, n_y, y)) > 1) FAIL(END_PLANT, CALL_GET, st);
        bad_y = !all_finite(y, n_y);
        if (!bad_y) {
            if ((st = set_(C, c_in, n_y, y)) > 1) FAIL(END_CONTROLLER, CALL_SET, st);
            if ((st = get_(C, c_out, n_u, u)) > 1) FAIL(END_CONTROLLER, CALL_GET, st);
        }
    } else {
        k_rec = out[0]; k_trk = out[1]; bad_y = (int)out[6]; resumed = out[7] == 1;
    }
    for (k = k_begin; k <= n; k++) {
        t = t0 + k * h;
        if (resumed) {            /* the top of this step was made by the run that ended here */
            resumed = 0;
            goto step;
        }
        if (k == k_end) FAIL(END_PAUSE, 0, 0);
        if (bad_y) FAIL(END_MEASUREMENT, 0, 0);
        if (!all_finite(u, n_u)) FAIL(END_INPUT, 0, 0);
        if ((st = set_(P, p_write, n_u, u)) > 1) FAIL(END_PLANT, CALL_SET, st);
        if (n_trk > 0) {
            Tt[k_trk] = t;
            if ((st = get_(P, p_trk, n_trk, D + k_trk * n_trk)) > 1) FAIL(END_PLANT, CALL_GET, st);
            k_trk++;
        }
        if (k % record_every == 0 || k == n) {
            double *row;
            if (k_rec == nrec) break;
            row = Y + k_rec * n_rec;
            if ((st = get_(P, p_rec, n_rec, row)) > 1) FAIL(END_PLANT, CALL_GET, st);
            T[k_rec] = t;
            for (i = 0; i < n_u; i++) Ui[k_rec * n_u + i] = u[i];
            if ((st = get_(C, c_sig, n_sig, S + k_rec * n_sig)) > 1) FAIL(END_CONTROLLER, CALL_GET, st);
            k_rec++;
            if (!all_finite(row, n_rec)) FAIL(END_SAMPLE, 0, 0);
            for (i = 0; i < n_b; i++)
                if (!(b_lo[i] <= row[b_col[i]] && row[b_col[i]] <= b_hi[i])) FAIL(END_SAMPLE, 0, 0);
        }
        if (k == n) break;
    step:
        if ((st = step_(P, t, h)) > 1 || st < 0) FAIL(st < 0 ? END_TERMINATE : END_PLANT, CALL_STEP, st);
        tn = t0 + (k + 1) * h;
        if ((st = get_(P, p_read, n_y, y)) > 1) FAIL(END_PLANT, CALL_GET, st);
        if ((st = step_(C, tn - h, h)) > 1 || st < 0)
            FAIL(st < 0 ? END_TERMINATE_CONTROLLER : END_CONTROLLER, CALL_STEP, st);
        bad_y = !all_finite(y, n_y);
        if (bad_y) continue;
        if ((st = set_(C, c_in, n_y, y)) > 1) FAIL(END_CONTROLLER, CALL_SET, st);
        if ((st = get_(C, c_out, n_u, u)) > 1) FAIL(END_CONTROLLER, CALL_GET, st);
    }
    st = 0;
done:
    out[0] = k_rec; out[1] = k_trk; out[2] = k; out[3] = end; out[4] = call; out[5] = st; out[6] = bad_y;
#undef FAIL
}
