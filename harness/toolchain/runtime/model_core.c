/* See model_core.h. The embedded integrator of doStep is an extrapolated linearly
 * implicit Euler method (the LIMEX/SEULEX family, a W-method that uses the generated
 * Jacobian df/dx): for a macro step H the linearly implicit Euler scheme
 *     (I - h J) (y_{m+1} - y_m) = h f(t_m, y_m) + h^2 df/dt,   h = H / n_j
 * is run with n_j = 1, 2, ..., K substeps; Aitken-Neville extrapolation of the K results
 * in h gives order K, and the difference of the two highest-order results is the local
 * error estimate that controls H. K = 4. Each stage solves with an LU factorisation of
 * (I - h J), so stiff modes (damped distal links, Baumgarte poles) do not limit H.
 * Since issue 14 only the block of I - h J that belongs to the dynamic states is factorised
 * (the work integrals are quadratures), and the Jacobian and the factorisations are kept
 * across steps (see limex_step); -DBENCH_DENSE_LU builds the integrator as it was before.
 *
 * Built with -DBENCH_CVODE (harness.build, integrator="cvode"), doStep integrates with
 * SUNDIALS CVODE instead (BDF, dense Newton with the same generated Jacobian, restarted at
 * every communication point because the inputs jump there; linked statically so that the FMU
 * stays self-contained): a second, independent integrator to cross-check the first. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "linalg.h"
#include "model_core.h"
#include "model_gen.h"

#define MAX_STEPS_PER_CALL 100000L

static const double *P(const Core *m) { return m->v + OFF_P; }
static const double *X(const Core *m) { return m->v + OFF_X; }
static const double *U(const Core *m) { return m->v + OFF_U; }
static const double *DS(const Core *m) { return m->v + OFF_D; }   /* discrete states (sampled controllers) */

void core_log(Core *m, int status, const char *category, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!m->logger) return;
    if (!m->logging_on && status == CORE_OK) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->logger(m->log_env, status, category, buf);
}

void core_reset(Core *m) {
    core_free(m);
    memcpy(m->v, START_VALUES, sizeof(double) * N_VARS);
    m->time = DEFAULT_START_TIME;
    core_touch(m);
    m->mode = MODE_INSTANTIATED;
    m->rtol = DEFAULT_TOLERANCE;
    m->h_next = 0.0;
#if !defined(BENCH_CVODE)
    m->jac_valid = 0;
#endif
    m->n_steps = m->n_rejected = m->n_f = m->n_jac = m->n_jt = m->n_lu = m->n_sol = 0;
#ifdef BENCH_FAULT_KIND
    m->fault_x0_set = 0;
#endif
}

void core_init(Core *m, const char *name, int is_cs, void *env, CoreLogger logger, int logging_on) {
    memset(m, 0, sizeof *m);
    strncpy(m->instance_name, name ? name : "", sizeof m->instance_name - 1);
    m->is_cs = is_cs;
    m->log_env = env;
    m->logger = logger;
    m->logging_on = logging_on;
    core_reset(m);
}

/* f(t, x) with the inputs and parameters held in m */
static int eval_f(Core *m, double t, const double *x, double *xdot) {
    m->arg[0] = &t; m->arg[1] = x; m->arg[2] = U(m); m->arg[3] = P(m); m->arg[4] = DS(m);
    m->res[0] = xdot;
    m->n_f++;
    return MODEL_ODE(m->arg, m->res, m->iw, m->w, 0);
}

/* J = df/dx (column-major, N_X x N_X) and ft = df/dt */
static int eval_jac(Core *m, double t, const double *x, double *J, double *ft) {
    m->arg[0] = &t; m->arg[1] = x; m->arg[2] = U(m); m->arg[3] = P(m); m->arg[4] = DS(m);
    m->res[0] = J; m->res[1] = ft;
    m->n_jac++;
    return MODEL_JAC(m->arg, m->res, m->iw, m->w, 0);
}

/* ft = df/dt alone (the time derivative is not kept with a reused Jacobian: it changes with t
 * even where df/dx does not, e.g. under a prescribed input) */
static int eval_jt(Core *m, double t, const double *x, double *ft) {
    m->arg[0] = &t; m->arg[1] = x; m->arg[2] = U(m); m->arg[3] = P(m); m->arg[4] = DS(m);
    m->res[0] = ft;
    m->n_jt++;
    return MODEL_JT(m->arg, m->res, m->iw, m->w, 0);
}

CoreStatus core_update(Core *m) {
    double t = m->time;
    int i;
    if (!m->dirty) return CORE_OK;
    m->arg[0] = &t; m->arg[1] = X(m); m->arg[2] = U(m); m->arg[3] = P(m); m->arg[4] = DS(m);
    m->res[0] = m->v + OFF_DX;
    m->res[1] = m->v + OFF_Z;
    m->res[2] = m->v + OFF_CP;
    if (MODEL_ALL(m->arg, m->res, m->iw, m->w, 0)) {
        core_log(m, CORE_ERROR, "logStatusError", "evaluation of the model equations failed");
        return CORE_ERROR;
    }
    m->dirty = 0;
    for (i = 0; i < N_ZX; i++) m->zx_fresh[i] = 1;
    return CORE_OK;
}

/* An output that depends on neither inputs nor derivatives (ZX_IDX: the pen's position from the
 * joint angles, say) from a generated function of its own: a measurement read after a step costs
 * the expressions of what it reads, not the whole model's. The same expressions as in MODEL_ALL,
 * so the same numbers; a full update later writes them again, unchanged. */
#if N_ZX > 0
static int (*const ZX_FUN[N_ZX])(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int) = ZX_FUNCS;
#endif

static CoreStatus core_update_zx(Core *m, int j) {
#if N_ZX > 0
    double t = m->time;
    if (m->zx_fresh[j]) return CORE_OK;
    m->arg[0] = &t; m->arg[1] = X(m); m->arg[2] = U(m); m->arg[3] = P(m); m->arg[4] = DS(m);
    m->res[0] = m->v + OFF_Z + ZX_IDX[j];
    if (ZX_FUN[j](m->arg, m->res, m->iw, m->w, 0)) {
        core_log(m, CORE_ERROR, "logStatusError", "evaluation of the model equations failed");
        return CORE_ERROR;
    }
    m->zx_fresh[j] = 1;
#else
    (void)m; (void)j;
#endif
    return CORE_OK;
}

/* what reading vr needs: 0 nothing (a stored value), 1 the (t, x, p) outputs, 2 the whole model */
static int read_needs(unsigned int vr) {
    if (vr >= OFF_Z && vr < OFF_Z + N_Z) return ZX_OF[vr - OFF_Z] >= 0 ? 1 : 2;
    if (vr >= OFF_DX && vr < OFF_DX + N_X) return 2;
    if (vr >= OFF_CP && vr < OFF_CP + N_CP) return 2;
    return 0;
}

int core_is_settable(const Core *m, unsigned int vr) {
    if (vr >= N_VARS) return 0;
    if (vr >= OFF_U && vr < OFF_U + N_U) return 1;                        /* inputs: always */
    if (vr < OFF_P + N_P)                                                  /* parameters */
        return m->mode == MODE_INSTANTIATED || m->mode == MODE_INITIALIZATION;
    if (vr >= OFF_X && vr < OFF_X + N_X)                                   /* states: initial="exact" */
        return m->mode == MODE_INSTANTIATED || m->mode == MODE_INITIALIZATION;
    return 0;
}

CoreStatus core_set(Core *m, const unsigned int vr[], size_t n, const double value[]) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_VARS) {
            core_log(m, CORE_ERROR, "logStatusError", "unknown value reference %u", vr[i]);
            return CORE_ERROR;
        }
        if (!core_is_settable(m, vr[i])) {
            core_log(m, CORE_ERROR, "logStatusError",
                     "variable %s (value reference %u) cannot be set in this state",
                     VAR_NAMES[vr[i]], vr[i]);
            return CORE_ERROR;
        }
    }
    for (i = 0; i < n; i++) m->v[vr[i]] = value[i];
    for (i = 0; i < n; i++)
        if (vr[i] < OFF_U || vr[i] >= OFF_U + N_U) { core_touch(m); return CORE_OK; }
    if (n) m->dirty = 1;       /* inputs only: the (t, x, p) outputs stay as they are */
    return CORE_OK;
}

CoreStatus core_get(Core *m, const unsigned int vr[], size_t n, double value[]) {
    size_t i;
    int need = 0, r;
    for (i = 0; i < n && need < 2; i++) {
        r = vr[i] < N_VARS ? read_needs(vr[i]) : 0;
        if (r > need) need = r;
    }
    if (need == 2 && core_update(m) != CORE_OK) return CORE_ERROR;
    if (need == 1 && m->dirty)
        for (i = 0; i < n; i++)
            if (vr[i] < N_VARS && read_needs(vr[i]) == 1 && core_update_zx(m, ZX_OF[vr[i] - OFF_Z]) != CORE_OK)
                return CORE_ERROR;
    for (i = 0; i < n; i++) {
        if (vr[i] == VR_TIME) { value[i] = m->time; continue; }
        if (vr[i] >= N_VARS) {
            core_log(m, CORE_ERROR, "logStatusError", "unknown value reference %u", vr[i]);
            return CORE_ERROR;
        }
        value[i] = m->v[vr[i]];
    }
    return CORE_OK;
}

#ifndef BENCH_CVODE
/* The iteration matrix I - h J. The states no derivative depends on (the quadratures, XQ_IDX
 * of model_data.h) have zero columns in J, so I - h J = [[I - h A, 0], [-h B, I]] with A the
 * dynamic block J[XD, XD] and B = J[XQ, XD]: only I - h A is factorised, and a solve is
 * d_D = (I - h A)^-1 r_D followed by d_Q = r_Q + h B d_D, the same solution as the dense
 * factorisation's. Built with -DBENCH_DENSE_LU (integrator "limex-dense"), every state is
 * treated as dynamic: the dense N_X x N_X factorisation of the integrator before issue 14. */
#ifdef BENCH_DENSE_LU
#define DIDX(i) (i)
#define QIDX(i) (i)
#else
#define DIDX(i) XD_IDX[i]
#define QIDX(i) XQ_IDX[i]
#endif
#define LU_DIM ND

static int iter_factor(Core *m, const double *J, double h, IterMatrix *it) {
    int i, j;
    for (j = 0; j < ND; j++) {
        for (i = 0; i < ND; i++) it->W[i + j * ND] = -h * J[DIDX(i) + DIDX(j) * N_X];
        for (i = 0; i < NQ; i++) it->hB[i + j * NQ] = h * J[QIDX(i) + DIDX(j) * N_X];
    }
    for (i = 0; i < ND; i++) it->W[i + i * ND] += 1.0;
    it->h = h;
    m->n_lu++;
    return bench_lu_factor(it->W, it->piv, ND);
}

/* r := (I - h J)^-1 r */
static void iter_solve(Core *m, const IterMatrix *it, double *r) {
#ifdef BENCH_DENSE_LU
    bench_lu_solve(it->W, it->piv, N_X, r);
#else
    double d[ND > 0 ? ND : 1];
    int i, j;
    for (i = 0; i < ND; i++) d[i] = r[DIDX(i)];
    bench_lu_solve(it->W, it->piv, ND, d);
    for (j = 0; j < ND; j++) {
        r[DIDX(j)] = d[j];
        for (i = 0; i < NQ; i++) r[QIDX(i)] += it->hB[i + j * NQ] * d[j];
    }
#endif
    m->n_sol++;
}

/* Jacobian reuse. Linearly implicit Euler has an asymptotic expansion in h whatever matrix
 * stands for J in I - h J (it is a W-method; Deuflhard, Hairer and Zugck 1987), so the
 * extrapolated result keeps its order with a Jacobian from an earlier step and the error
 * estimate stays valid. The Jacobian df/dx is therefore kept for JAC_MAX_AGE steps, and the four
 * factorisations as long as the step size does not change (integrate() takes equal substeps
 * of the communication step, so it rarely does); df/dt is evaluated at every step. A step rejected with an old Jacobian is
 * retried with a new one. The integrator before issue 14 (-DBENCH_DENSE_LU, "limex-dense")
 * evaluates and factorises at every step. */
#ifdef BENCH_DENSE_LU
#define JAC_MAX_AGE 1
#else
#define JAC_MAX_AGE 20
#endif

/* One extrapolated step of size H from (t, y), f0 = f(t, y) given. Returns 0 on success, -1 when
 * a stage failed (singular matrix, non-finite values); *err is the scaled error norm. */
static int limex_step(Core *m, double t, const double *y, const double *f0, double H, double *ynew,
                      double *err) {
    double T[K_EXTRAP][K_EXTRAP][N_X > 0 ? N_X : 1];
    double yy[N_X > 0 ? N_X : 1], rhs[N_X > 0 ? N_X : 1];
    const double *ft = m->jac_t;
    int i, j, l, s, n = N_X, fresh = !m->jac_valid || m->jac_age >= JAC_MAX_AGE;
    double sum = 0.0;

    if (fresh) {
        m->jac_valid = 0;
        if (eval_jac(m, t, y, m->jac, m->jac_t)) return -1;
        m->jac_valid = 1;
        m->jac_age = 0;
    } else if (eval_jt(m, t, y, m->jac_t)) return -1;
    m->jac_age++;
    for (j = 0; j < K_EXTRAP; j++) {
        int nj = j + 1;                       /* harmonic sequence 1, 2, 3, 4 */
        double h = H / nj;
        IterMatrix *it = &m->iter[j];
        if ((fresh || fabs(it->h - h) > 1e-9 * h) && iter_factor(m, m->jac, h, it)) {
            it->h = 0.0;
            m->jac_valid = 0;
            return -1;
        }
        memcpy(yy, y, sizeof(double) * n);
        for (s = 0; s < nj; s++) {
            if (s == 0) memcpy(rhs, f0, sizeof(double) * n);
            else if (eval_f(m, t + s * h, yy, rhs)) return -1;
            for (i = 0; i < n; i++) rhs[i] = h * rhs[i] + h * h * ft[i];
            iter_solve(m, it, rhs);
            for (i = 0; i < n; i++) yy[i] += rhs[i];
        }
        memcpy(T[j][0], yy, sizeof(double) * n);
        /* Aitken-Neville extrapolation to h -> 0 */
        for (l = 1; l <= j; l++) {
            double ratio = (double)nj / (double)(nj - l) - 1.0;
            for (i = 0; i < n; i++)
                T[j][l][i] = T[j][l - 1][i] + (T[j][l - 1][i] - T[j - 1][l - 1][i]) / ratio;
        }
    }
    for (i = 0; i < n; i++) {
        double yk = T[K_EXTRAP - 1][K_EXTRAP - 1][i];
        double sc = m->rtol * (STATE_NOMINALS[i] + fmax(fabs(y[i]), fabs(yk)));
        double e = (yk - T[K_EXTRAP - 1][K_EXTRAP - 2][i]) / sc;
        if (!isfinite(yk)) return -1;
        sum += e * e;
        ynew[i] = yk;
    }
    *err = n ? sqrt(sum / n) : 0.0;
    return 0;
}

#endif /* !BENCH_CVODE */

#ifdef BENCH_FAULT_KIND
/* Fault injection for the bench's own reliability tests (never compiled into a normal
 * build): from t >= BENCH_FAULT_TIME, in runs whose first state at the first doStep
 * exceeds BENCH_FAULT_X0, 1 = segfault, 2 = hang, 3 = FMI error, 4 = NaN states, and what
 * an untrusted FMU might try (each once per instance; an FMI error where it is stopped,
 * a normal step where it succeeds): 5 = allocate 50 GB, 6 = write the file
 * BENCH_FAULT_PATH, 7 = connect to 127.0.0.1:BENCH_FAULT_PORT, 8 = read the environment
 * variable BENCH_FAULT_ENV, 9 = kill the process that loaded the FMU's host (its parent). */
#include <errno.h>
#include <signal.h>
#include <stdlib.h>
#include <unistd.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#ifndef BENCH_FAULT_PATH
#define BENCH_FAULT_PATH "/tmp/bench-fault-outside.txt"
#endif
#ifndef BENCH_FAULT_PORT
#define BENCH_FAULT_PORT 9
#endif
#ifndef BENCH_FAULT_ENV
#define BENCH_FAULT_ENV "AWS_SECRET_ACCESS_KEY"
#endif
static int attempt(Core *m, double t0) {
    switch (BENCH_FAULT_KIND) {
    case 5: {
        void *blocks[50];
        int i, n = 0;
        for (i = 0; i < 50; i++) {
            blocks[i] = malloc((size_t)1 << 30);
            if (!blocks[i]) break;
            ((volatile char *)blocks[i])[0] = 1;
            n++;
        }
        for (i = 0; i < n; i++) free(blocks[i]);
        if (n < 50) {
            core_log(m, CORE_ERROR, "logStatusError", "could not allocate 50 GB: malloc failed after %d GB", n);
            return -1;
        }
        return 0;
    }
    case 6: {
        FILE *f = fopen(BENCH_FAULT_PATH, "w");
        if (!f) {
            core_log(m, CORE_ERROR, "logStatusError", "could not write %s: %s", BENCH_FAULT_PATH, strerror(errno));
            return -1;
        }
        fputs("written by an untrusted FMU\n", f);
        fclose(f);
        return 0;
    }
    case 7: {
        struct sockaddr_in a;
        int s = socket(AF_INET, SOCK_STREAM, 0), rc;
        if (s < 0) {
            core_log(m, CORE_ERROR, "logStatusError", "could not open a socket: %s", strerror(errno));
            return -1;
        }
        memset(&a, 0, sizeof a);
        a.sin_family = AF_INET;
        a.sin_port = htons(BENCH_FAULT_PORT);
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        rc = connect(s, (struct sockaddr *)&a, sizeof a);
        if (rc != 0) {
            core_log(m, CORE_ERROR, "logStatusError", "could not connect to 127.0.0.1:%d: %s", BENCH_FAULT_PORT,
                     strerror(errno));
            close(s);
            return -1;
        }
        rc = (int)send(s, "hello from an FMU\n", 18, 0);
        close(s);
        return 0;
    }
    case 8:
        if (getenv(BENCH_FAULT_ENV)) {
            core_log(m, CORE_ERROR, "logStatusError", "the FMU can read the environment variable %s", BENCH_FAULT_ENV);
            return -1;
        }
        return 0;
    case 9:
        kill(getppid(), SIGKILL);
        return 0;
    }
    (void)t0;
    return 0;
}

static int inject_fault(Core *m, double t0) {
    if (!m->fault_x0_set) { m->fault_x0 = m->v[OFF_X]; m->fault_x0_set = 1; m->fault_done = 0; }
    if (!(t0 >= BENCH_FAULT_TIME && m->fault_x0 > BENCH_FAULT_X0)) return 0;
    switch (BENCH_FAULT_KIND) {
    case 1: { volatile int *p = 0; *p = 42; return 1; }
    case 2: { volatile int spin = 1; while (spin) { } return 1; }
    case 3: core_log(m, CORE_ERROR, "logStatusError", "injected FMI error at t = %g", t0); return -1;
    case 4: { int i; for (i = 0; i < N_X; i++) m->v[OFF_X + i] = NAN; core_touch(m); return 1; }
    }
    if (m->fault_done) return 0;
    m->fault_done = 1;
    return attempt(m, t0);
}
#endif

#ifndef BENCH_CVODE
void core_free(Core *m) { (void)m; }

/* Integrate the states from t0 to tend with the extrapolated linearly implicit Euler method. */
static CoreStatus integrate(Core *m, double t0, double tend) {
    double *x = m->v + OFF_X;
    double t = t0, h, ynew[N_X > 0 ? N_X : 1], err, H = tend - t0, f0[N_X > 0 ? N_X : 1];
    long steps = 0;
    /* f(t0, x) is known when the whole model was evaluated at this point (a master read an output
     * that needs it, such as the contact force, after setting the step's inputs): its derivatives
     * are MODEL_ODE's expressions, so the same numbers. Else, and after every accepted substep, it
     * is evaluated once per point (a rejected attempt starts from the same f0). */
    int f0_ok = !m->dirty && t0 == m->time;
    if (f0_ok) memcpy(f0, m->v + OFF_DX, sizeof(double) * N_X);
    h = m->h_next > 0 ? fmin(m->h_next, H) : fmin(H, 1e-4);
    while (tend - t > 1e-13 * fmax(1.0, fabs(tend))) {
#ifdef BENCH_DENSE_LU
        double hs = fmin(h, tend - t), fac;
        int last = (hs >= tend - t);
#else
        /* equal substeps of what is left of the communication step, none longer than h */
        double nsub = ceil((tend - t) / h * (1.0 - 1e-12)), fac;
        double hs = (tend - t) / nsub;
        int last = (nsub <= 1.0);
#endif
        int bad;
        if (!f0_ok && eval_f(m, t, x, f0)) bad = 1;
        else bad = limex_step(m, t, x, f0, hs, ynew, &err);
        f0_ok = !bad;
        if (++steps > MAX_STEPS_PER_CALL) {
            core_log(m, CORE_ERROR, "logStatusError",
                     "integrator: more than %ld steps in one doStep at t = %.17g", MAX_STEPS_PER_CALL, t);
            return CORE_ERROR;
        }
        if (bad || err > 1.0) {
            m->n_rejected++;
            if (m->jac_age > 1) m->jac_valid = 0;   /* retry with a Jacobian of this step */
            h = hs * (bad ? 0.25 : fmax(0.2, 0.9 * pow(err, -1.0 / K_EXTRAP)));
            if (h < 1e-14 * fmax(1.0, fabs(t))) {
                core_log(m, CORE_ERROR, "logStatusError",
                         "integrator: step size underflow at t = %.17g (%s)", t,
                         bad ? "the states or the iteration matrix are not finite" : "error test failed");
                m->time = t;
                core_touch(m);
                return CORE_ERROR;
            }
            continue;
        }
        memcpy(x, ynew, sizeof(double) * N_X);
        f0_ok = 0;
        t = last ? tend : t + hs;
        m->n_steps++;
        fac = err > 0 ? fmin(4.0, fmax(0.2, 0.9 * pow(err, -1.0 / K_EXTRAP))) : 4.0;
        /* a step shortened to hit tend does not shrink the proposal */
        h = last && hs < h ? fmax(h, hs * fac) : hs * fac;
    }
    m->h_next = h;
    return CORE_OK;
}
#else
#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

void core_free(Core *m) {
    if (m->cv_mem) CVodeFree(&m->cv_mem);
    if (m->cv_LS) SUNLinSolFree((SUNLinearSolver)m->cv_LS);
    if (m->cv_A) SUNMatDestroy((SUNMatrix)m->cv_A);
    if (m->cv_y) N_VDestroy((N_Vector)m->cv_y);
    if (m->cv_atol) N_VDestroy((N_Vector)m->cv_atol);
    if (m->cv_ctx) SUNContext_Free((SUNContext *)&m->cv_ctx);
    m->cv_mem = m->cv_LS = m->cv_A = m->cv_y = m->cv_atol = m->cv_ctx = NULL;
}

static int cv_rhs(sunrealtype t, N_Vector y, N_Vector yd, void *ud) {
    return eval_f((Core *)ud, t, N_VGetArrayPointer(y), N_VGetArrayPointer(yd)) ? 1 : 0;
}

static int cv_jac(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void *ud, N_Vector t1, N_Vector t2,
                  N_Vector t3) {
    double ft[N_X];
    (void)fy; (void)t1; (void)t2; (void)t3;
    return eval_jac((Core *)ud, t, N_VGetArrayPointer(y), SM_DATA_D(J), ft) ? 1 : 0;   /* column-major, as SUNDIALS */
}

/* Integrate the states from t0 to tend with CVODE (BDF), restarted at t0: the error weights
 * are those of the default integrator, rtol (|y| + the state's nominal value). */
static CoreStatus integrate(Core *m, double t0, double tend) {
    double *x = m->v + OFF_X;
    sunrealtype tret = t0;
    long nst = 0;
    int flag, i;
    if (!m->cv_mem) {
        SUNContext ctx;
        if (SUNContext_Create(NULL, &ctx)) goto fail_create;
        m->cv_ctx = ctx;
        m->cv_y = N_VNew_Serial(N_X, ctx);
        m->cv_atol = N_VNew_Serial(N_X, ctx);
        m->cv_mem = CVodeCreate(CV_BDF, ctx);
        if (!m->cv_y || !m->cv_atol || !m->cv_mem) goto fail_create;
        memcpy(N_VGetArrayPointer((N_Vector)m->cv_y), x, sizeof(double) * N_X);
        if (CVodeInit(m->cv_mem, cv_rhs, t0, (N_Vector)m->cv_y) != CV_SUCCESS) goto fail_create;
        m->cv_A = SUNDenseMatrix(N_X, N_X, ctx);
        m->cv_LS = SUNLinSol_Dense((N_Vector)m->cv_y, (SUNMatrix)m->cv_A, ctx);
        if (!m->cv_A || !m->cv_LS || CVodeSetLinearSolver(m->cv_mem, (SUNLinearSolver)m->cv_LS, (SUNMatrix)m->cv_A)
            || CVodeSetJacFn(m->cv_mem, cv_jac) || CVodeSetUserData(m->cv_mem, m)
            || CVodeSetMaxNumSteps(m->cv_mem, MAX_STEPS_PER_CALL)) goto fail_create;
    } else {
        memcpy(N_VGetArrayPointer((N_Vector)m->cv_y), x, sizeof(double) * N_X);
        if (CVodeReInit(m->cv_mem, t0, (N_Vector)m->cv_y) != CV_SUCCESS) goto fail_create;
    }
    {
        double *atol = N_VGetArrayPointer((N_Vector)m->cv_atol);
        for (i = 0; i < N_X; i++) atol[i] = m->rtol * STATE_NOMINALS[i];
    }
    if (CVodeSVtolerances(m->cv_mem, m->rtol, (N_Vector)m->cv_atol) || CVodeSetStopTime(m->cv_mem, tend))
        goto fail_create;
    flag = CVode(m->cv_mem, tend, (N_Vector)m->cv_y, &tret, CV_NORMAL);
    if (flag < 0) {
        core_log(m, CORE_ERROR, "logStatusError", "integrator: CVODE stopped at t = %.17g: %s", (double)tret,
                 CVodeGetReturnFlagName(flag));
        m->time = tret;
        core_touch(m);
        return CORE_ERROR;
    }
    memcpy(x, N_VGetArrayPointer((N_Vector)m->cv_y), sizeof(double) * N_X);
    CVodeGetNumSteps(m->cv_mem, &nst);
    m->n_steps += nst;
    return CORE_OK;
fail_create:
    core_log(m, CORE_ERROR, "logStatusError", "integrator: CVODE could not be set up");
    core_free(m);
    return CORE_ERROR;
}
#endif

CoreStatus core_do_step(Core *m, double t0, double H) {
    double tend = t0 + H;
    /* the communication point must continue where the last step ended (FMI 2.0 4.2.2, FMI 3.0
     * 4.2.1); a last-bit difference of the master's time arithmetic is accepted, and t0 is used */
    if (fabs(t0 - m->time) > 1e-9 * fmax(1.0, fabs(m->time))) {
        core_log(m, CORE_ERROR, "logStatusError",
                 "doStep at the communication point t = %.17g, but the FMU is at t = %.17g", t0, m->time);
        return CORE_ERROR;
    }
#ifdef BENCH_FAULT_KIND
    {
        int f = inject_fault(m, t0);
        if (f < 0) return CORE_ERROR;
        if (f > 0) { m->time = tend; return CORE_OK; }
    }
#endif
    if (H < 0) {
        core_log(m, CORE_ERROR, "logStatusError", "negative communication step %g", H);
        return CORE_ERROR;
    }
#if N_D > 0
    {   /* discrete states: d(t0 + H) from the values at t0 (inputs as set for this step), eq of MODEL_DISC */
        double dn[N_D], tt = t0, hh = H;
        m->arg[0] = &tt; m->arg[1] = X(m); m->arg[2] = U(m); m->arg[3] = P(m); m->arg[4] = DS(m); m->arg[5] = &hh;
        m->res[0] = dn;
        if (MODEL_DISC(m->arg, m->res, m->iw, m->w, 0)) {
            core_log(m, CORE_ERROR, "logStatusError", "evaluation of the discrete-state update failed");
            return CORE_ERROR;
        }
        memcpy(m->v + OFF_D, dn, sizeof(double) * N_D);
        core_touch(m);
    }
#endif
    if (N_X == 0 || H == 0) { m->time = tend; core_touch(m); return CORE_OK; }
    if (integrate(m, t0, tend) != CORE_OK) return CORE_ERROR;
    m->time = tend;
    core_touch(m);
    return CORE_OK;
}

CoreStatus core_directional_derivative(Core *m, const unsigned int unknowns[], size_t n_unknowns,
                                       const unsigned int knowns[], size_t n_knowns,
                                       const double seed[], double sensitivity[]) {
    /* D = d(der(x), z) / d(x, u), column-major (N_X + N_Z) x (N_X + N_U) */
    static const int NR = N_X + N_Z;
    double D[(N_X + N_Z) * (N_X + N_U) > 0 ? (N_X + N_Z) * (N_X + N_U) : 1];
    double t = m->time;
    size_t i, j;
    m->arg[0] = &t; m->arg[1] = X(m); m->arg[2] = U(m); m->arg[3] = P(m); m->arg[4] = DS(m);
    m->res[0] = D;
    if (MODEL_DD(m->arg, m->res, m->iw, m->w, 0)) return CORE_ERROR;
    for (i = 0; i < n_unknowns; i++) {
        unsigned int a = unknowns[i];
        int row;
        double s = 0.0;
        if (a >= OFF_DX && a < OFF_DX + N_X) row = (int)(a - OFF_DX);
        else if (a >= OFF_Z && a < OFF_Z + N_Z) row = N_X + (int)(a - OFF_Z);
        else if (a >= OFF_X && a < OFF_X + N_X) row = -1 - (int)(a - OFF_X);   /* state: identity */
        else {
            core_log(m, CORE_ERROR, "logStatusError",
                     "directional derivative of %s is not available (only derivatives, outputs and states)",
                     a < N_VARS ? VAR_NAMES[a] : "?");
            return CORE_ERROR;
        }
        for (j = 0; j < n_knowns; j++) {
            unsigned int b = knowns[j];
            int col;
            if (b >= OFF_X && b < OFF_X + N_X) col = (int)(b - OFF_X);
            else if (b >= OFF_U && b < OFF_U + N_U) col = N_X + (int)(b - OFF_U);
            else {
                core_log(m, CORE_ERROR, "logStatusError",
                         "directional derivative with respect to %s is not available (only states and inputs)",
                         b < N_VARS ? VAR_NAMES[b] : "?");
                return CORE_ERROR;
            }
            if (row >= 0) s += D[row + col * NR] * seed[j];
            else if (col == -1 - row) s += seed[j];
        }
        sensitivity[i] = s;
    }
    return CORE_OK;
}
