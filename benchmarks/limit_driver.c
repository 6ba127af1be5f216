/* The cost floor of a co-simulation step: the FMU's own doStep driven from C, inputs
 * replayed from a precomputed table, no Python in the loop. Built by bench_cosim.py.
 * usage: limit_driver <fmu.so> <guid> <inputs.bin> <n_steps> <h> <tolerance> <n_in> <vr_in...> [<start.bin>]
 * start.bin: (value reference, value) pairs of doubles, set before initialisation (a run's start values)
 * LIMIT_TRACK, LIMIT_READS (environment, comma-separated value references): the plant's side of the
 * closed loop, read as harness/toolchain/runtime/closed_loop.c reads them: the tracked signals after the
 * inputs are set, the measurements after the doStep */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String cat,
                   fmi2String msg, ...) {
    (void)env; (void)cat;
    if (status > fmi2Warning) fprintf(stderr, "[%s] %s\n", name, msg);
}

/* "1,2,3" into vr (at most max), the count; 0 for NULL or "" */
static size_t vr_list(const char *s, fmi2ValueReference *vr, size_t max) {
    size_t n = 0;
    char *end;
    while (s && *s && n < max) {
        vr[n++] = (fmi2ValueReference)strtoul(s, &end, 10);
        s = *end == ',' ? end + 1 : end;
        if (end == s && *s) break;
    }
    return n;
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 8) { fprintf(stderr, "usage\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    long n = atol(argv[4]);
    double h = atof(argv[5]), tol = atof(argv[6]);
    int nin = atoi(argv[7]), i;
    fmi2ValueReference vr[16];
    for (i = 0; i < nin; i++) vr[i] = (fmi2ValueReference)atoi(argv[8 + i]);
    double *u = malloc(sizeof(double) * n * nin);
    FILE *f = fopen(argv[3], "rb");
    if (!f || fread(u, sizeof(double), (size_t)(n * nin), f) != (size_t)(n * nin)) { fprintf(stderr, "inputs\n"); return 2; }
    fclose(f);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("limit", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
    if (!c) return 3;
    if (argc > 8 + nin) {                 /* start values, as the harness sets them: before setupExperiment */
        FILE *fs = fopen(argv[8 + nin], "rb");
        double pair[2];
        if (!fs) { fprintf(stderr, "start values\n"); return 2; }
        while (fread(pair, sizeof(double), 2, fs) == 2) {
            fmi2ValueReference r = (fmi2ValueReference)pair[0];
            if (fmi2SetReal(c, &r, 1, &pair[1]) > fmi2Warning) { fprintf(stderr, "start value %u\n", r); return 2; }
        }
        fclose(fs);
    }
    fmi2SetupExperiment(c, fmi2True, tol, 0.0, fmi2False, 0.0);
    fmi2EnterInitializationMode(c);
    fmi2ExitInitializationMode(c);
    fmi2ValueReference tvr[64], rvr[64];
    double got[64];
    size_t nt = vr_list(getenv("LIMIT_TRACK"), tvr, 64), nr = vr_list(getenv("LIMIT_READS"), rvr, 64);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < n; k++) {
        fmi2SetReal(c, vr, (size_t)nin, u + k * nin);
        if (nt && fmi2GetReal(c, tvr, nt, got) > fmi2Warning) return 4;
        if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) { fprintf(stderr, "doStep failed at %ld\n", k); return 4; }
        if (nr && fmi2GetReal(c, rvr, nr, got) > fmi2Warning) return 4;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.9f\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
    fmi2FreeInstance(c);
    return 0;
}
