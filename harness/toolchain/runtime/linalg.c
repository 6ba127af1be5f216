/* See linalg.h. */
#include <math.h>

#include "linalg.h"

/* ---- dense LU with partial pivoting (column-major A, n x n) ---- */
int bench_lu_factor(double *A, int *piv, int n) {
    int i, j, k;
    for (k = 0; k < n; k++) {
        int p = k;
        double amax = fabs(A[k + k * n]);
        for (i = k + 1; i < n; i++)
            if (fabs(A[i + k * n]) > amax) { amax = fabs(A[i + k * n]); p = i; }
        piv[k] = p;
        if (amax == 0.0 || !isfinite(amax)) return -1;
        if (p != k)
            for (j = 0; j < n; j++) { double t = A[k + j * n]; A[k + j * n] = A[p + j * n]; A[p + j * n] = t; }
        for (i = k + 1; i < n; i++) A[i + k * n] /= A[k + k * n];
        for (j = k + 1; j < n; j++) {
            double akj = A[k + j * n];
            if (akj != 0.0)
                for (i = k + 1; i < n; i++) A[i + j * n] -= A[i + k * n] * akj;
        }
    }
    return 0;
}

void bench_lu_solve(const double *A, const int *piv, int n, double *b) {
    int i, k;
    /* all row interchanges first: lu_factor swapped whole rows, so the stored L belongs
     * to the fully permuted system (interleaving the swaps with the forward sweep is wrong
     * as soon as a later pivot moves a row) */
    for (k = 0; k < n; k++)
        if (piv[k] != k) { double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }
    for (k = 0; k < n; k++)
        for (i = k + 1; i < n; i++) b[i] -= A[i + k * n] * b[k];
    for (k = n - 1; k >= 0; k--) {
        b[k] /= A[k + k * n];
        for (i = 0; i < k; i++) b[i] -= A[i + k * n] * b[k];
    }
}
