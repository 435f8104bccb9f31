/* The sampled collision loop of runtime.collision (thesis ch. 8) in C, for `rows` runs at once: per control
 * period k, the encoders (floor to the last count, the velocities from a critically damped alpha-beta filter
 * started at the true state), the discrete momentum residual r_k = K_I (p(y_k) - rho_k) (8.2, 8.5), the
 * detection |r_k| > threshold, the tracking law or, after a detection with react, the reflex law (8.7) with the
 * C^2 stiffness drop (VSAs), the residual advanced by residual_update, then the plant: RK4 substeps with the
 * obstacle's contact torque held over each substep (a unilateral Hunt-Crossley spring-damper on the link).
 * The same operations in the same order as the Python loop (simulate(mode="sampled") with Sensors and a
 * CollisionReaction), so the two agree to rounding. The model is reached through the generated functions'
 * pointers (rk4, fbl_tracking, residual_update, momentum of any 1-dof model with a tracking controller):
 * nothing here depends on one model. No allocation, no global state: rows may run in several threads. */
#include <math.h>
#include <stddef.h>

#define CL_MAX_NX 16
#define CL_MAX_NU 8
#define CL_MAX_NREF 16

typedef int (*cl_rk4)(const double *x, const double *u, const double *step, const double *tau_ext,
                      const double *p, double *out);
typedef int (*cl_track)(const double *x, const double *ref, const double *gains, const double *p, double *out);
typedef int (*cl_residual)(const double *x, const double *u, const double *obs, const double *p, double *out);
typedef int (*cl_momentum)(const double *x, const double *p, double *out);

/* mirrored by runtime/collision.py (_LoopConfig); cl_sizeof() lets it check the layout */
typedef struct {
    void *rk4, *track, *residual, *momentum;
    int nx, nu, nref, ngains, np;
    int substeps;   /* RK4 steps per period */
    int velocity;   /* 1: alpha-beta velocities of the quantized positions; 0: the true velocities */
    int react;      /* 1: reflex law (8.7) after the detection */
    int drop;       /* 1: the stiffness reference drops to stiffness_low (a VSA: ref[5..7]) */
    long n;         /* control periods; n + 1 samples */
    double period, K_I, k_R, stiffness_low, drop_time, alpha, beta;
} cl_config;

enum { CL_OK = 0, CL_ERR_CONFIG = 1, CL_FAIL_TRACK = 1, CL_FAIL_RK4 = 2, CL_FAIL_MOMENTUM = 3,
       CL_FAIL_RESIDUAL = 4, CL_FAIL_TAU_EXT = 5 };

long cl_sizeof(void) { return (long)sizeof(cl_config); }

/* smooth_drop of runtime.collision: (value, first, second derivative) of the C^2 quintic */
static void smooth_drop(double t, double t0, double start, double end, double duration, double *out) {
    double u = (t - t0) / duration;
    u = u > 0.0 ? u : 0.0;
    u = u < 1.0 ? u : 1.0;
    double s = 10 * pow(u, 3) - 15 * pow(u, 4) + 6 * pow(u, 5);
    double ds = 30 * pow(u, 2) - 60 * pow(u, 3) + 30 * pow(u, 4), dds = 60 * u - 180 * pow(u, 2) + 120 * pow(u, 3);
    double d = end - start;
    out[0] = start + d * s;
    out[1] = d * ds / duration;
    out[2] = d * dds / pow(duration, 2);
}

/* CompliantObstacle.torque (side +1): -max(0, delta (K + D dq)) in contact (delta = q - position > 0) */
static double contact(const double *ob, double q, double dq) {
    double delta = q - ob[0];
    double force = delta * (ob[1] + ob[2] * dq);
    force = force > 0.0 ? force : (isnan(force) ? force : 0.0);
    return delta > 0.0 ? -force : 0.0;
}

/* One run. x0[nx], p[np], res[nx / 2] (0: no encoder), obstacle[3] = (position, K, D), K <= 0: none.
 * X[(n + 1) nx], U[(n + 1) nu] (U[n]: the input at the last sample, NaN if the law fails there), R[n + 1];
 * *detected: the detection's sample, -1 if none; fail[2] = (sample, CL_FAIL_*) of a failure, whose status
 * (the generated function's, or -1 for a non-finite contact torque) is returned. */
static int run_one(const cl_config *c, const double *times, const double *table, const double *gains,
                   const double *reflex, const double *pc, const double *x0, const double *p, const double *res,
                   const double *obstacle, double threshold, double *X, double *U, double *R, long *detected,
                   long *fail) {
    cl_rk4 rk4 = (cl_rk4)c->rk4;
    cl_track track = (cl_track)c->track;
    cl_residual residual = (cl_residual)c->residual;
    cl_momentum momentum = (cl_momentum)c->momentum;
    int nx = c->nx, nu = c->nu, nref = c->nref, nq = nx / 2, status;
    double x[CL_MAX_NX], xn[CL_MAX_NX], y[CL_MAX_NX], u[CL_MAX_NU], ref[CL_MAX_NREF], pos[CL_MAX_NX],
        vel[CL_MAX_NX], obs[3], out[2], m, r, sigma0 = 0.0, zero = 0.0;
    double h = c->period / c->substeps, one[2] = {h, 1.0}, bt = c->beta / c->period;
    int obstacle_on = obstacle[1] > 0.0;
    long det = -1;
    for (int i = 0; i < nx; i++) x[i] = X[i] = x0[i];
    for (long k = 0; k <= c->n; k++) {
        for (int j = 0; j < nu; j++) U[k * nu + j] = NAN;
        R[k] = NAN;
    }
    fail[0] = fail[1] = 0;
    *detected = -1;
    /* CollisionReaction.reset: rho_0 = p(x_0) of the true initial state, with the controller's parameters */
    if ((status = momentum(x0, pc, &m)) != 0) {
        fail[1] = CL_FAIL_MOMENTUM;
        return status;
    }
    obs[0] = m, obs[1] = c->K_I, obs[2] = c->period;
    for (long k = 0; k <= c->n; k++) {
        double t = times[k];
        /* Sensors: quantized positions, alpha-beta velocities */
        for (int i = 0; i < nx; i++) y[i] = x[i];
        for (int i = 0; i < nq; i++)
            if (res[i] > 0) y[i] = floor(y[i] / res[i]) * res[i];
        if (c->velocity)
            for (int i = 0; i < nq; i++) {
                if (!(res[i] > 0)) continue;
                if (k == 0) pos[i] = y[i], vel[i] = x[nq + i];
                double pred = pos[i] + c->period * vel[i], innov = y[i] - pred;
                pos[i] = pred + c->alpha * innov;
                vel[i] = vel[i] + bt * innov;
                y[nq + i] = vel[i];
            }
        /* CollisionReaction.__call__ */
        if ((status = momentum(y, pc, &m)) != 0) {
            fail[0] = k, fail[1] = CL_FAIL_MOMENTUM;
            return k == c->n ? 0 : status;
        }
        r = c->K_I * (m - obs[0]);
        if (det < 0 && fabs(r) > threshold) {
            det = k;
            *detected = k;
            if (c->drop) sigma0 = table[k * nref + 5];
        }
        if (c->react && det >= 0) {
            for (int j = 0; j < nref; j++) ref[j] = 0.0;
            ref[4] = c->k_R * r;
            if (c->drop) smooth_drop(t, times[det], sigma0, c->stiffness_low, c->drop_time, ref + 5);
            status = track(y, ref, reflex, pc, u);
        } else {
            status = track(y, table + k * nref, gains, pc, u);
        }
        if (status != 0) {
            fail[0] = k, fail[1] = CL_FAIL_TRACK;
            return k == c->n ? 0 : status; /* the last sample's input is informative only */
        }
        if ((status = residual(y, u, obs, pc, out)) != 0) {
            fail[0] = k, fail[1] = CL_FAIL_RESIDUAL;
            return k == c->n ? 0 : status;
        }
        obs[0] = out[1];
        R[k] = r;
        for (int j = 0; j < nu; j++) U[k * nu + j] = u[j];
        if (k == c->n) break;
        /* the plant over the period, u held */
        if (obstacle_on) {
            for (int s = 0; s < c->substeps; s++) {
                double te = contact(obstacle, x[0], x[nq]);
                if (!isfinite(te)) {
                    fail[0] = k, fail[1] = CL_FAIL_TAU_EXT;
                    return -1;
                }
                if ((status = rk4(x, u, one, &te, p, xn)) != 0) {
                    fail[0] = k, fail[1] = CL_FAIL_RK4;
                    return status;
                }
                for (int i = 0; i < nx; i++) x[i] = xn[i];
            }
        } else {
            for (int s = 0; s < c->substeps; s += 16) {
                double st[2] = {h, (double)(c->substeps - s < 16 ? c->substeps - s : 16)};
                if ((status = rk4(x, u, st, &zero, p, xn)) != 0) {
                    fail[0] = k, fail[1] = CL_FAIL_RK4;
                    return status;
                }
                for (int i = 0; i < nx; i++) x[i] = xn[i];
            }
        }
        for (int i = 0; i < nx; i++) X[(k + 1) * nx + i] = x[i];
    }
    return CL_OK;
}

/* `rows` runs sharing the config, times[n + 1], table[(n + 1) nref], gains, reflex gains and pc[np]; row i
 * from x0 + nx i, p + np i, res + nx/2 i, obstacle + 3 i, threshold[i] into X + (n + 1) nx i, U + (n + 1) nu i,
 * R + (n + 1) i, detected[i], fail + 2 i and status[i]. Returns the number of failed rows, or -1 for a config
 * out of the sizes above (nothing written). */
long cl_runs(const cl_config *c, long rows, const double *times, const double *table, const double *gains,
             const double *reflex, const double *pc, const double *x0, const double *p, const double *res,
             const double *obstacle, const double *threshold, double *X, double *U, double *R, long *detected,
             long *fail, int *status) {
    if (!c || !c->rk4 || !c->track || !c->residual || !c->momentum || c->nx < 2 || c->nx > CL_MAX_NX ||
        c->nx % 2 || c->nu < 1 || c->nu > CL_MAX_NU || c->nref < 5 || c->nref > CL_MAX_NREF ||
        (c->drop && c->nref < 8) || c->substeps < 1 || c->n < 1 || rows < 0 || !(c->period > 0))
        return -1;
    long failed = 0;
    int nx = c->nx, nu = c->nu, nq = nx / 2;
    for (long i = 0; i < rows; i++) {
        status[i] = run_one(c, times, table, gains, reflex, pc, x0 + nx * i, p + c->np * i, res + nq * i,
                            obstacle + 3 * i, threshold[i], X + (c->n + 1) * nx * i, U + (c->n + 1) * nu * i,
                            R + (c->n + 1) * i, detected + i, fail + 2 * i);
        failed += status[i] != 0;
    }
    return failed;
}
