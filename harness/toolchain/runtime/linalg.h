/* Dense linear algebra of the FMU runtime, apart from the generated model so that it can be
 * compiled and tested on its own (tests/test_runtime_numerics.py checks it against numpy).
 *
 * bench_lu_factor: LU factorisation with partial pivoting, in place, of the column-major
 *   n x n matrix A (unit lower L below the diagonal, U on and above it); piv[k] is the row
 *   swapped with row k at step k. Returns 0, or -1 when a pivot is zero or not finite.
 * bench_lu_solve: solves A x = b in place with the factors and pivots of bench_lu_factor.
 */
#ifndef BENCH_LINALG_H
#define BENCH_LINALG_H

int bench_lu_factor(double *A, int *piv, int n);
void bench_lu_solve(const double *A, const int *piv, int n, double *b);

#endif
