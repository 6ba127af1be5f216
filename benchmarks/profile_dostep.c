/* Where a doStep's time goes. Compiled by bench_cosim.py against the C sources shipped in an
 * FMU (it includes the runtime's model_core.c to reach its counters and its static
 * right-hand side and Jacobian); no FMI layer, no Python.
 *
 * usage: profile_dostep <inputs.bin> <n_steps> <h> <tolerance> <n_in> <vr_in...>
 *
 * Pass 1 replays the input table through core_do_step and reads the runtime's counters
 * (internal steps, rejected steps, right-hand sides, Jacobians, LU factorisations, solves).
 * Pass 2 times each kind of operation alone, repeated at the final state. Their products
 * are printed as one JSON object beside the measured total, so the unexplained rest
 * (step-size control, copies, extrapolation tableau) is visible too. */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "model_core.c"

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    static Core m;
    long n, k, reps = 200000;
    double h, tol, *u, t0, total;
    unsigned vr[16];
    int nin, i;
    FILE *f;
    if (argc < 6) { fprintf(stderr, "usage\n"); return 2; }
    n = atol(argv[2]); h = atof(argv[3]); tol = atof(argv[4]); nin = atoi(argv[5]);
    for (i = 0; i < nin; i++) vr[i] = (unsigned)atoi(argv[6 + i]);
    u = malloc(sizeof(double) * (size_t)(n * nin));
    f = fopen(argv[1], "rb");
    if (!f || fread(u, sizeof(double), (size_t)(n * nin), f) != (size_t)(n * nin)) { fprintf(stderr, "inputs\n"); return 2; }
    fclose(f);
    core_init(&m, "profile", 1, NULL, NULL, 0);
    m.rtol = tol;
    m.mode = MODE_STEP;
    t0 = now();
    for (k = 0; k < n; k++) {
        core_set(&m, vr, (size_t)nin, u + k * nin);
        if (core_do_step(&m, m.time, h) != CORE_OK) { fprintf(stderr, "doStep failed at %ld\n", k); return 4; }
    }
    total = now() - t0;
    {
        double x[N_X > 0 ? N_X : 1], xd[N_X > 0 ? N_X : 1], J[N_X * N_X > 0 ? N_X * N_X : 1], ft[N_X > 0 ? N_X : 1];
        double W[N_X * N_X > 0 ? N_X * N_X : 1], b[N_X > 0 ? N_X : 1], t_f, t_j, t_jt, t_lu, t_sol, sink = 0;
        int piv[N_X > 0 ? N_X : 1], nl = LU_DIM;
        long r, c_f = m.n_f, c_j = m.n_jac, c_jt = m.n_jt, c_lu = m.n_lu, c_sol = m.n_sol;
        memcpy(x, X(&m), sizeof x);
        t0 = now();
        for (r = 0; r < reps; r++) { x[0] += 1e-300; eval_f(&m, m.time, x, xd); sink += xd[0]; }
        t_f = (now() - t0) / reps;
        t0 = now();
        for (r = 0; r < reps; r++) { x[0] += 1e-300; eval_jac(&m, m.time, x, J, ft); sink += J[0]; }
        t_j = (now() - t0) / reps;
        t0 = now();
        for (r = 0; r < reps; r++) { x[0] += 1e-300; eval_jt(&m, m.time, x, ft); sink += ft[0]; }
        t_jt = (now() - t0) / reps;
        t0 = now();
        for (r = 0; r < reps; r++) {
            for (i = 0; i < nl * nl; i++) W[i] = -h * J[i % (N_X * N_X)];
            for (i = 0; i < nl; i++) W[i + i * nl] += 1.0;
            bench_lu_factor(W, piv, nl);
            sink += W[0];
        }
        t_lu = (now() - t0) / reps;
        t0 = now();
        for (r = 0; r < reps; r++) { for (i = 0; i < nl; i++) b[i] = xd[i % N_X]; bench_lu_solve(W, piv, nl, b); sink += b[0]; }
        t_sol = (now() - t0) / reps;
        printf("{\"doSteps\": %ld, \"us_per_doStep\": %.6f, \"internal_steps\": %ld, \"rejected\": %ld,"
               " \"states\": %d, \"lu_dimension\": %d,"
               " \"per_doStep\": {\"rhs\": %.4f, \"jacobian\": %.4f, \"df/dt\": %.4f, \"lu\": %.4f, \"solve\": %.4f},"
               " \"us_each\": {\"rhs\": %.6f, \"jacobian\": %.6f, \"df/dt\": %.6f, \"lu\": %.6f, \"solve\": %.6f},"
               " \"us_per_doStep_by_kind\": {\"rhs\": %.6f, \"jacobian\": %.6f, \"df/dt\": %.6f, \"lu\": %.6f, \"solve\": %.6f},"
               " \"sink\": %g}\n",
               n, 1e6 * total / n, m.n_steps, m.n_rejected, N_X, nl,
               (double)c_f / n, (double)c_j / n, (double)c_jt / n, (double)c_lu / n, (double)c_sol / n,
               1e6 * t_f, 1e6 * t_j, 1e6 * t_jt, 1e6 * t_lu, 1e6 * t_sol,
               1e6 * t_f * c_f / n, 1e6 * t_j * c_j / n, 1e6 * t_jt * c_jt / n, 1e6 * t_lu * c_lu / n, 1e6 * t_sol * c_sol / n,
               sink != sink ? 0.0 : 1.0);
    }
    return 0;
}
