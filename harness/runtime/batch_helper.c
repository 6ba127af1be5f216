/* Lockstep helper of harness/batch.py: one call sets the inputs, reads the signals tracked
 * at every step (after the inputs, as the recorder reads them), steps and reads the
 * measurements of B instances of one FMU (any exporter), through the FMU's own FMI
 * functions. Compiled on first use; it only loops, all the work is the FMU's. */
#include <stddef.h>

typedef int (*set2_t)(void *, const unsigned *, size_t, const double *);
typedef int (*get2_t)(void *, const unsigned *, size_t, double *);
typedef int (*step2_t)(void *, double, double, int);
typedef int (*set3_t)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*get3_t)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*step3_t)(void *, double, double, int, int *, int *, int *, double *);

void batch_step2(int B, void **comps, const int *active, void *set, void *step, void *get,
                 const unsigned *wvr, int nw, const double *U, double t, double h,
                 const unsigned *rvr, int nr, double *Y, const unsigned *tvr, int nt, double *Tr, int *status) {
    int i;
    for (i = 0; i < B; i++) {
        int st;
        if (!active[i]) continue;
        st = ((set2_t)set)(comps[i], wvr, (size_t)nw, U + (size_t)i * nw);
        if (st <= 1 && nt > 0) st = ((get2_t)get)(comps[i], tvr, (size_t)nt, Tr + (size_t)i * nt);
        if (st <= 1) st = ((step2_t)step)(comps[i], t, h, 1);
        if (st <= 1) st = ((get2_t)get)(comps[i], rvr, (size_t)nr, Y + (size_t)i * nr);
        status[i] = st;
    }
}

void batch_step3(int B, void **comps, const int *active, void *set, void *step, void *get,
                 const unsigned *wvr, int nw, const double *U, double t, double h,
                 const unsigned *rvr, int nr, double *Y, const unsigned *tvr, int nt, double *Tr, int *status) {
    int i, a, b, c;
    double last;
    for (i = 0; i < B; i++) {
        int st;
        if (!active[i]) continue;
        st = ((set3_t)set)(comps[i], wvr, (size_t)nw, U + (size_t)i * nw, (size_t)nw);
        if (st <= 1 && nt > 0) st = ((get3_t)get)(comps[i], tvr, (size_t)nt, Tr + (size_t)i * nt, (size_t)nt);
        if (st <= 1) st = ((step3_t)step)(comps[i], t, h, 1, &a, &b, &c, &last);
        if (st <= 1) st = ((get3_t)get)(comps[i], rvr, (size_t)nr, Y + (size_t)i * nr, (size_t)nr);
        status[i] = st;
    }
}

/* The recording of a lockstep step: set the inputs, then read the recorded variables (and,
 * with nt > 0, the tracked ones) of every active instance. status[i]: the first FMI status
 * above OK-or-warning, and which call gave it in call[i] (1 set, 2 get recorded, 3 get tracked). */
void batch_record2(int B, void **comps, const int *active, void *set, void *get,
                   const unsigned *wvr, int nw, const double *U, const unsigned *rvr, int nr, double *R,
                   const unsigned *tvr, int nt, double *Tr, int *status, int *call) {
    int i;
    for (i = 0; i < B; i++) {
        int st;
        if (!active[i]) continue;
        call[i] = 1;
        st = ((set2_t)set)(comps[i], wvr, (size_t)nw, U + (size_t)i * nw);
        if (st <= 1) { call[i] = 2; st = ((get2_t)get)(comps[i], rvr, (size_t)nr, R + (size_t)i * nr); }
        if (st <= 1 && nt > 0) { call[i] = 3; st = ((get2_t)get)(comps[i], tvr, (size_t)nt, Tr + (size_t)i * nt); }
        status[i] = st;
    }
}

void batch_record3(int B, void **comps, const int *active, void *set, void *get,
                   const unsigned *wvr, int nw, const double *U, const unsigned *rvr, int nr, double *R,
                   const unsigned *tvr, int nt, double *Tr, int *status, int *call) {
    int i;
    for (i = 0; i < B; i++) {
        int st;
        if (!active[i]) continue;
        call[i] = 1;
        st = ((set3_t)set)(comps[i], wvr, (size_t)nw, U + (size_t)i * nw, (size_t)nw);
        if (st <= 1) { call[i] = 2; st = ((get3_t)get)(comps[i], rvr, (size_t)nr, R + (size_t)i * nr, (size_t)nr); }
        if (st <= 1 && nt > 0) {
            call[i] = 3;
            st = ((get3_t)get)(comps[i], tvr, (size_t)nt, Tr + (size_t)i * nt, (size_t)nt);
        }
        status[i] = st;
    }
}
