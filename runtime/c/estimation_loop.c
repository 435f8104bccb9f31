/* The sampled estimation loop of the chapter-9 scenarios (runtime.scenarios.estimation) in C:
 * el_plant: the plant under its excitation, x_{k+1} = rk4(x_k, u_k) with u_k held over the period (RK4
 *   substeps of the generated rk4, in calls of at most 16 substeps, as simulate(mode="sampled"));
 * el_runs: per row (a noise draw and an encoder resolution) the measurements along that motion, the encoders
 *   (floor to the last count, the zero moved by a shift) and the noisy commanded torques (9.29) and torque
 *   sensor (9.30), the noise drawn by the caller, then the C estimator (runtime/c/estimator.c) in RESIDUAL and
 *   SENSOR modes over the whole record, in one pass (est_run_group: the filters, regressors and RLS gains, the
 *   same for every row of one encoder resolution and both modes, computed once per sample; the residuals once
 *   per row).
 * The same operations in the same order as the Python loop (simulate, measure, CStiffnessEstimator.run), so
 * the two agree to rounding. The model and the estimator are reached through function pointers: nothing
 * here depends on one model. No allocation, no global state. */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef int (*el_rk4)(const double *x, const double *u, const double *step, const double *tau_ext,
                      const double *p, double *out);
typedef int (*el_est_run_group)(void *const *res, void *const *sen, int m, long N, const double *Z,
                                const double *TAU, const double *TAU_E, double *stiffness, int *status, long *done);

#define EL_MAX_NX 16

/* X[(n + 1) nx] from X[0]; U[n nu] the held inputs; step = (h, substeps). Returns 0, or the status of the
 * failing rk4 with *failed its period (X rows after it untouched). */
int el_plant(void *rk4_fn, int nx, int nu, long n, const double *U, double h, int substeps, const double *p,
             double *X, long *failed) {
    el_rk4 rk4 = (el_rk4)rk4_fn;
    double x[EL_MAX_NX], xn[EL_MAX_NX], zero = 0.0;
    if (!rk4 || nx < 1 || nx > EL_MAX_NX || nu < 1 || n < 0 || substeps < 1 || !(h > 0)) return -100;
    for (int i = 0; i < nx; i++) x[i] = X[i];
    *failed = -1;
    for (long k = 0; k < n; k++) {
        for (int s = 0; s < substeps; s += 16) {
            double st[2] = {h, (double)(substeps - s < 16 ? substeps - s : 16)};
            int status = rk4(x, U + k * nu, st, &zero, p, xn);
            if (status) {
                *failed = k;
                return status;
            }
            for (int i = 0; i < nx; i++) x[i] = xn[i];
        }
        for (int i = 0; i < nx; i++) X[(k + 1) * nx + i] = x[i];
    }
    return 0;
}

/* `rows` records along one motion: X[N nx] (positions in the first nch = nx / 2 columns), U[N nu], flex[N ntr]
 * the true flexibility torques; per row res + nch i (0: read exactly), shift + nch i (the encoder zero),
 * tau_noise + N nu i, sensor_noise + N ntr i, and the estimators residual[i], sensor[i] (est_state pointers,
 * freshly initialised). Work arrays Z[N nch], TAU[rows N ntr], TE[rows N ntr]. Consecutive rows with the same
 * encoders (res and shift) read one Z and go to est_run_group together. Out:
 * stiffness + 2 N i (RESIDUAL, then SENSOR), status[2 i + mode], done[2 i + mode] (the samples done before a
 * failure). Returns the number of failed rows, or -1 for sizes out of range (nothing run). */
long el_runs(void *est_run_group_fn, long rows, long N, int nx, int nu, int ntr, const double *X, const double *U,
             const double *flex, const double *res, const double *shift, const double *tau_noise,
             const double *sensor_noise, void **residual, void **sensor, double *Z, double *TAU, double *TE,
             double *stiffness, int *status, long *done) {
    el_est_run_group est_run_group = (el_est_run_group)est_run_group_fn;
    int nch = nx / 2;
    if (!est_run_group || rows < 0 || N < 0 || nx < 2 || nx > EL_MAX_NX || nu < 1 || ntr < 1 || ntr > nu) return -1;
    long failed = 0;
    for (long i0 = 0, m; i0 < rows; i0 += m) {
        const double *r = res + nch * i0, *s = shift + nch * i0;
        for (m = 1; i0 + m < rows; m++)
            if (memcmp(r, res + nch * (i0 + m), nch * sizeof *r) || memcmp(s, shift + nch * (i0 + m), nch * sizeof *s))
                break;
        for (long k = 0; k < N; k++)
            for (int j = 0; j < nch; j++) {
                double y = X[k * nx + j] + s[j];
                if (r[j] > 0) y = floor(y / r[j]) * r[j];
                Z[k * nch + j] = y - s[j];
            }
        for (long i = i0; i < i0 + m; i++) {
            const double *tn = tau_noise + N * nu * i, *sn = sensor_noise + N * ntr * i;
            double *tau = TAU + N * ntr * i, *te = TE + N * ntr * i;
            for (long k = 0; k < N; k++)
                for (int j = 0; j < ntr; j++) {
                    tau[k * ntr + j] = U[k * nu + j] + tn[k * nu + j];
                    te[k * ntr + j] = flex[k * ntr + j] + sn[k * ntr + j];
                }
        }
        est_run_group(residual + i0, sensor + i0, (int)m, N, Z, TAU + N * ntr * i0, TE + N * ntr * i0,
                      stiffness + 2 * N * i0, status + 2 * i0, done + 2 * i0);
        for (long i = i0; i < i0 + m; i++) failed += status[2 * i] || status[2 * i + 1];
    }
    return failed;
}
