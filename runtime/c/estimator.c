/* Real-time stiffness estimator of chapter 9; see estimator.h. The arithmetic follows
 * runtime/estimation.py operation by operation (same association, the powers as repeated products), so
 * that the two agree to rounding. */
#include "estimator.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* no fused multiply-add: keep the rounding of the Python reference */
#endif

#define EST_PI 3.14159265358979323846

#if defined(__GNUC__) || defined(__clang__)
#define ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define ALWAYS_INLINE inline
#endif

static void copy(const double *from, int count, double *to) {
    for (int i = 0; i < count; i++) to[i] = from[i];
}

static int pos_finite(double v) { return isfinite(v) && v > 0; }

static int all_finite(const double *v, int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

const char *est_strerror(int status) {
    switch (status) {
    case EST_OK: return "ok";
    case EST_ERR_Z: return "non-finite encoder reading (the estimator state is left as it was)";
    case EST_ERR_TAU: return "non-finite motor torque (the estimator state is left as it was)";
    case EST_ERR_SENSOR: return "non-finite torque-sensor reading (the estimator state is left as it was)";
    case EST_ERR_NONFINITE_FILTER:
        return "finite inputs gave a non-finite Kalman-filter position, velocity or covariance (9.6)-(9.8) (the "
               "estimator state is left as it was): a reading is far outside the range the settings are made for";
    case EST_ERR_NONFINITE_RESIDUAL:
        return "finite inputs gave a non-finite residual (9.3)/(9.4) (the estimator state is left as it was): a "
               "reading or torque is far outside the range the settings are made for";
    case EST_ERR_NONFINITE_REGRESSOR:
        return "finite inputs gave a non-finite regressor, a power of the deflection or theta_c (9.14)/(9.23) (the "
               "estimator state is left as it was): a reading is far outside the range the settings are made for";
    case EST_ERR_NONFINITE_RLS:
        return "finite inputs gave a non-finite RLS parameter, covariance or stability factor (9.11), (9.26)-(9.28) "
               "(the estimator state is left as it was): the regressor or measurement is far too large";
    case EST_ERR_NONFINITE_OUTPUT:
        return "finite inputs gave a non-finite tau_e, stiffness or stiffness derivative (9.15)-(9.16), (9.22) (the "
               "estimator state is left as it was): a reading is far outside the range the settings are made for";
    case EST_ERR_PERIOD: return "period must be a finite number > 0 [s]";
    case EST_ERR_K_I: return "K_I must be > 0 and finite (the residual is the filter K_I/(s + K_I) of tau_e)";
    case EST_ERR_N: return "order n must be >= 1 (and n <= 32, EST_MAX_PARAMS)";
    case EST_ERR_M:
        return "order m must be >= 1 (and n m <= 32, EST_MAX_PARAMS; serial VSA: powers 1, theta_c, ..., "
               "theta_c^(m-1))";
    case EST_ERR_PARAMS: return "too many RLS parameters: n (n m for a serial VSA) must be <= 32 (EST_MAX_PARAMS)";
    case EST_ERR_P0: return "P(0) must be positive definite: P0 must be a finite number > 0 (e.g. 1e6 for 1e6 I)";
    case EST_ERR_C: return "c must be in (0, 1] (1 = plain RLS)";
    case EST_ERR_FACTOR: return "a constant stability factor must be in (0, 1]";
    case EST_ERR_V_A: return "V_a must be a finite number > 0";
    case EST_ERR_V_MAX: return "V_max must be a finite number > 0";
    case EST_ERR_V_MIN: return "V_min must be a finite number > 0";
    case EST_ERR_V_ORDER: return "V_min must not exceed V_max";
    case EST_ERR_ALPHA: return "alpha must be a finite number > 0";
    case EST_ERR_CHANNELS: return "the number of encoder channels must be in 2 .. 4 (EST_MAX_CHANNELS)";
    case EST_ERR_COUNTS: return "counts per revolution must be finite and >= 1 on every channel";
    case EST_ERR_TRANSMISSIONS:
        return "the number of transmissions must be in 1 .. 2 (EST_MAX_TRANSMISSIONS), exactly 1 for a serial VSA";
    case EST_ERR_MOTOR: return "the motor channel of a transmission must be in 1 .. n_channels - 1 (0 is the link)";
    case EST_ERR_B: return "motor inertia B must be a finite number > 0";
    case EST_ERR_D: return "motor damping D must be finite and >= 0";
    case EST_ERR_LINK: return "the link channel (q) must be channel 0";
    case EST_ERR_THETA_C:
        return "the theta_c channel must be in 1 .. n_channels - 1 and differ from the transmission's motor";
    case EST_ERR_K_1: return "K_1 must be a finite number > 0";
    case EST_ERR_K_2: return "K_2 must be a finite number > 0";
    case EST_ERR_NULL: return "a required pointer is NULL";
    case EST_ERR_SAMPLES: return "the number of samples N must be >= 0";
    case EST_ERR_GROUP: return "the number of rows m of est_run_group must be >= 0";
    default: return "unknown estimator status";
    }
}

/* ------------------------------------------------------------------------------- MKKF (9.6)-(9.8) */

int est_mkkf_init(est_mkkf *f, double period, double counts_per_rev, double V_a, double V_max, double V_min,
                  double alpha) {
    if (!f) return EST_ERR_NULL;
    if (!pos_finite(period)) return EST_ERR_PERIOD;
    if (!(isfinite(counts_per_rev) && counts_per_rev >= 1)) return EST_ERR_COUNTS;
    if (!pos_finite(V_a)) return EST_ERR_V_A;
    if (!pos_finite(V_max)) return EST_ERR_V_MAX;
    if (!pos_finite(V_min)) return EST_ERR_V_MIN;
    if (V_min > V_max) return EST_ERR_V_ORDER;
    if (!pos_finite(alpha)) return EST_ERR_ALPHA;
    double T = period;
    f->T = T;
    f->V_max = V_max;
    f->V_min = V_min;
    f->alpha = alpha;
    f->w_s = 2 * EST_PI / counts_per_rev / T; /* one count per sample */
    f->q11 = V_a * pow(T, 4) / 4;           /* Q = V_a G G^T, G = (T^2/2, T) */
    f->q12 = V_a * pow(T, 3) / 2;
    f->q22 = V_a * pow(T, 2);
    /* R = d/(1 + e) + V_min rounds to V_min once d/(1 + e) < ulp(V_min)/2; from s_sat on it is below ulp/(4 e),
     * whatever the rounding of exp. Past the clamp at 700 of mkkf_variance the bound would not hold: never. */
    double ulp = nextafter(V_min, INFINITY) - V_min, s_sat = log(4 * (V_max - V_min) / ulp) + 1;
    f->s_sat = s_sat <= 700.0 ? s_sat : INFINITY;
    est_mkkf_reset(f, 0.0, 0.0);
    return EST_OK;
}

void est_mkkf_reset(est_mkkf *f, double position, double velocity) {
    f->x = position;
    f->v = velocity;
    f->p11 = f->V_max;
    f->p12 = 0.0;
    f->p22 = f->V_max / pow(f->T, 2);
}

/* static: an exported function is not inlined in a -fPIC library (it could be interposed) */
static ALWAYS_INLINE double mkkf_variance(const est_mkkf *f, double speed) {
    double s = (fabs(speed) / f->w_s - 1.0) * f->alpha; /* (9.8) */
    if (s > f->s_sat) return f->V_min;
    double e = exp(s < 700.0 ? s : 700.0);
    return (f->V_max - f->V_min) / (1.0 + e) + f->V_min;
}

double est_mkkf_variance(const est_mkkf *f, double speed) { return mkkf_variance(f, speed); }

/* one predict + correct from (x, v, p11, p12, p22) = s[0..4] into s (no checks) */
static ALWAYS_INLINE void mkkf_step(const est_mkkf *f, double *s, double z) {
    double T = f->T;
    double x = s[0] + T * s[1], v = s[1];
    double p11 = s[2] + 2 * T * s[3] + T * T * s[4] + f->q11;
    double p12 = s[3] + T * s[4] + f->q12;
    double p22 = s[4] + f->q22;
    double den = p11 + mkkf_variance(f, v);
    double k1 = p11 / den, k2 = p12 / den;
    double e = z - x;
    s[0] = x + k1 * e;
    s[1] = v + k2 * e;
    s[2] = (1 - k1) * p11;
    s[3] = (1 - k1) * p12;
    s[4] = p22 - k2 * p12;
}

int est_mkkf_update(est_mkkf *f, double z, double *position, double *velocity) {
    if (!f) return EST_ERR_NULL;
    if (!isfinite(z)) return EST_ERR_Z;
    double s[5] = {f->x, f->v, f->p11, f->p12, f->p22};
    mkkf_step(f, s, z);
    if (!all_finite(s, 5)) return EST_ERR_NONFINITE_FILTER;
    f->x = s[0], f->v = s[1], f->p11 = s[2], f->p12 = s[3], f->p22 = s[4];
    if (position) *position = f->x;
    if (velocity) *velocity = f->v;
    return EST_OK;
}

/* ----------------------------------------------------------------------- first-order residual (9.3) */

int est_residual1_init(est_residual1 *r, double B, double D, double K_I, double period, int hold) {
    if (!r) return EST_ERR_NULL;
    if (!pos_finite(B)) return EST_ERR_B;
    if (!pos_finite(period)) return EST_ERR_PERIOD;
    if (!pos_finite(K_I)) return EST_ERR_K_I;
    if (!(isfinite(D) && D >= 0)) return EST_ERR_D;
    r->B = B, r->D = D, r->K_I = K_I, r->T = period, r->hold = hold != 0;
    double den = 2 + period * K_I; /* Tustin on K_I s/(s + K_I) */
    r->a = (2 - period * K_I) / den;
    r->b = 2 / den;
    est_residual1_reset(r);
    return EST_OK;
}

void est_residual1_reset(est_residual1 *r) {
    r->started = 0;
    r->integral = r->tau_prev = r->r_prev = r->value = 0.0;
}

/* the new (integral, r, value) from the inputs, without touching r */
static void residual1_step(const est_residual1 *r, double tau, double theta, double dtheta, double *out) {
    double integral = r->integral, value = r->value;
    if (r->started) integral += (r->hold ? tau : (tau + r->tau_prev) / 2) * r->T;
    double rk = r->K_I * (r->B * dtheta + r->D * theta - integral);
    if (r->started) value = r->a * value + r->b * (rk - r->r_prev);
    out[0] = integral, out[1] = rk, out[2] = value;
}

static void residual1_commit(est_residual1 *r, double tau, const double *s) {
    r->integral = s[0], r->r_prev = s[1], r->value = s[2], r->tau_prev = tau, r->started = 1;
}

int est_residual1_update(est_residual1 *r, double tau, double theta, double dtheta, double *value) {
    if (!r) return EST_ERR_NULL;
    if (!(isfinite(theta) && isfinite(dtheta))) return EST_ERR_Z;
    if (!isfinite(tau)) return EST_ERR_TAU;
    double s[3];
    residual1_step(r, tau, theta, dtheta, s);
    if (!all_finite(s, 3)) return EST_ERR_NONFINITE_RESIDUAL;
    residual1_commit(r, tau, s);
    if (value) *value = r->value;
    return EST_OK;
}

/* --------------------------------------------------------------------- second-order residual (9.4) */

int est_residual2_init(est_residual2 *r, double B, double D, double K_1, double K_2, double period) {
    if (!r) return EST_ERR_NULL;
    if (!pos_finite(B)) return EST_ERR_B;
    if (!pos_finite(period)) return EST_ERR_PERIOD;
    if (!pos_finite(K_1)) return EST_ERR_K_1;
    if (!pos_finite(K_2)) return EST_ERR_K_2;
    if (!(isfinite(D) && D >= 0)) return EST_ERR_D;
    double c = 2 / period; /* Tustin: s = c (1 - z^-1)/(1 + z^-1) */
    double a0 = c * c + K_2 * c + K_1;
    r->den[0] = (-2 * c * c + 2 * K_1) / a0;
    r->den[1] = (c * c - K_2 * c + K_1) / a0;
    r->num_theta[0] = K_1 * (B * c * c + D * c) / a0;
    r->num_theta[1] = K_1 * (-2 * B * c * c) / a0;
    r->num_theta[2] = K_1 * (B * c * c - D * c) / a0;
    r->num_tau[0] = -K_1 * 1.0 / a0;
    r->num_tau[1] = -K_1 * 2.0 / a0;
    r->num_tau[2] = -K_1 * 1.0 / a0;
    est_residual2_reset(r);
    return EST_OK;
}

void est_residual2_reset(est_residual2 *r) {
    r->started = 0;
    r->value = 0.0;
    r->theta_h[0] = r->theta_h[1] = r->tau_h[0] = r->tau_h[1] = r->r_h[0] = r->r_h[1] = 0.0;
}

int est_residual2_update(est_residual2 *r, double tau, double theta, double *value) {
    if (!r) return EST_ERR_NULL;
    if (!isfinite(theta)) return EST_ERR_Z;
    if (!isfinite(tau)) return EST_ERR_TAU;
    const double *nt = r->num_theta, *nu = r->num_tau, *d = r->den;
    double th0 = r->theta_h[0], th1 = r->theta_h[1], ta0 = r->tau_h[0], ta1 = r->tau_h[1];
    double r0 = r->r_h[0], r1 = r->r_h[1];
    if (!r->started) th0 = th1 = theta, ta0 = ta1 = tau, r0 = r1 = 0.0; /* at rest at the first position */
    double rk = nt[0] * theta + nt[1] * th0 + nt[2] * th1 + nu[0] * tau + nu[1] * ta0 + nu[2] * ta1 - d[0] * r0
                - d[1] * r1;
    if (!isfinite(rk)) return EST_ERR_NONFINITE_RESIDUAL;
    r->theta_h[0] = theta, r->theta_h[1] = th0;
    r->tau_h[0] = tau, r->tau_h[1] = ta0;
    r->r_h[0] = rk, r->r_h[1] = r0;
    r->value = rk;
    r->started = 1;
    if (value) *value = rk;
    return EST_OK;
}

/* ---------------------------------------------------------------------- RLS (9.11), (9.26)-(9.28) */

static int rls_check(int n, double c, int use_factor, double factor) {
    if (n < 1) return EST_ERR_N;
    if (n > EST_MAX_PARAMS) return EST_ERR_PARAMS;
    if (!(isfinite(c) && c > 0 && c <= 1)) return EST_ERR_C;
    if (use_factor && !(isfinite(factor) && factor > 0 && factor <= 1)) return EST_ERR_FACTOR;
    return EST_OK;
}

static void rls_set(est_rls *r, int n, double c, int use_factor, double factor) {
    r->n = n, r->c = c, r->use_factor = use_factor != 0, r->factor = use_factor ? factor : 0.0;
}

int est_rls_init(est_rls *r, int n, double P0, double c, int use_factor, double factor) {
    if (!r) return EST_ERR_NULL;
    int status = rls_check(n, c, use_factor, factor);
    if (status) return status;
    if (!pos_finite(P0)) return EST_ERR_P0;
    rls_set(r, n, c, use_factor, factor);
    for (int i = 0; i < n * n; i++) r->P0[i] = 0.0;
    for (int i = 0; i < n; i++) r->P0[i * n + i] = P0;
    est_rls_reset(r);
    return EST_OK;
}

int est_rls_init_matrix(est_rls *r, int n, const double *P0, double c, int use_factor, double factor) {
    if (!r || !P0) return EST_ERR_NULL;
    int status = rls_check(n, c, use_factor, factor);
    if (status) return status;
    if (!all_finite(P0, n * n)) return EST_ERR_P0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < i; j++)
            if (fabs(P0[i * n + j] - P0[j * n + i]) > 1e-9 * (fabs(P0[i * n + i]) + fabs(P0[j * n + j])))
                return EST_ERR_P0;
    double L[EST_MAX_PARAMS * EST_MAX_PARAMS]; /* Cholesky: positive definite iff every pivot > 0 */
    for (int j = 0; j < n; j++) {
        double d = P0[j * n + j];
        for (int k = 0; k < j; k++) d -= L[j * n + k] * L[j * n + k];
        if (!(d > 0)) return EST_ERR_P0;
        L[j * n + j] = sqrt(d);
        for (int i = j + 1; i < n; i++) {
            double s = P0[i * n + j];
            for (int k = 0; k < j; k++) s -= L[i * n + k] * L[j * n + k];
            L[i * n + j] = s / L[j * n + j];
        }
    }
    rls_set(r, n, c, use_factor, factor);
    for (int i = 0; i < n * n; i++) r->P0[i] = P0[i];
    est_rls_reset(r);
    return EST_OK;
}

void est_rls_reset(est_rls *r) {
    int n = r->n;
    for (int i = 0; i < n; i++) r->alpha[i] = 0.0;
    for (int i = 0; i < n * n; i++) r->P[i] = r->P0[i];
    r->a = 1.0;
}

/* One RLS update, computed before it is committed, in two parts: the gain, which depends on P and the
 * regressor only (so two RLS with the same P fed the same regressors share it: est_run_pair), and the new
 * parameters, which depend on the measurement too. */
typedef struct {
    double PF[EST_MAX_PARAMS], K[EST_MAX_PARAMS], a; /* P F, the gain K = P F / (1 + F' P F), a(k) (9.28) */
} rls_gain;

/* entry (i, j) of the new P = P - a K PF', symmetrized; the same value in rls_gain_n and rls_commit_n (not
 * stored between them: n^2 doubles would take 8 kB of stack per RLS) */
static ALWAYS_INLINE double rls_p(const double *P, const rls_gain *g, int i, int j, int n) {
    double pij = P[i * n + j] - g->a * (g->K[i] * g->PF[j]);
    double pji = P[j * n + i] - g->a * (g->K[j] * g->PF[i]);
    return (pij + pji) / 2;
}

/* the gain into g, r untouched: 1 if a and every entry of the new P are finite */
static ALWAYS_INLINE int rls_gain_n(const est_rls *r, const double *F, rls_gain *g, int n) {
    const double *P = r->P;
    double *PF = g->PF, *K = g->K;
    for (int i = 0; i < n; i++) {
        double s = 0.0;
        for (int j = 0; j < n; j++) s += P[i * n + j] * F[j];
        PF[i] = s;
    }
    double rho = 0.0;
    for (int i = 0; i < n; i++) rho += F[i] * PF[i];
    double den = 1.0 + rho;
    for (int i = 0; i < n; i++) K[i] = PF[i] / den;
    g->a = r->use_factor ? r->factor : (r->c + r->c * rho) / (1.0 + r->c * rho); /* (9.28) */
    int finite = isfinite(g->a) != 0;
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) finite &= isfinite(rls_p(P, g, i, j, n)) != 0;
    return finite;
}

/* the new parameters alpha + a K (y - F' alpha) (9.11) into alpha: 1 if finite */
static ALWAYS_INLINE int rls_alpha_n(const est_rls *r, const double *F, double y, const rls_gain *g, double *alpha,
                                     int n) {
    int finite = 1;
    const double *al = r->alpha;
    double Fa = 0.0;
    for (int i = 0; i < n; i++) Fa += F[i] * al[i];
    double eps = y - Fa;
    for (int i = 0; i < n; i++) {
        alpha[i] = al[i] + g->a * g->K[i] * eps;
        finite &= isfinite(alpha[i]) != 0;
    }
    return finite;
}

static ALWAYS_INLINE void rls_commit_n(est_rls *r, const rls_gain *g, const double *alpha, int n) {
    for (int i = 0; i < n; i++) /* in place: entry (i, j), j >= i, reads only entries not yet written */
        for (int j = i; j < n; j++) r->P[i * n + j] = r->P[j * n + i] = rls_p(r->P, g, i, j, n);
    copy(alpha, n, r->alpha);
    r->a = g->a;
}

/* 1 if a and b compute the same gain from the same regressor: the same settings and bitwise the same P */
static int same_gain(const est_rls *a, const est_rls *b) {
    return a->n == b->n && a->use_factor == b->use_factor && a->c == b->c && a->factor == b->factor &&
           memcmp(a->P, b->P, (size_t)a->n * (size_t)a->n * sizeof a->P[0]) == 0;
}

int est_rls_update(est_rls *r, const double *F, double y) {
    if (!r || !F) return EST_ERR_NULL;
    if (!all_finite(F, r->n)) return EST_ERR_Z;
    if (!isfinite(y)) return EST_ERR_SENSOR;
    rls_gain g;
    double alpha[EST_MAX_PARAMS];
    if (!(rls_gain_n(r, F, &g, r->n) & rls_alpha_n(r, F, y, &g, alpha, r->n))) return EST_ERR_NONFINITE_RLS;
    rls_commit_n(r, &g, alpha, r->n);
    return EST_OK;
}

/* ------------------------------------------------------------------------------------------ bases */

/* pw[e] = x^e, e < count, as the products pw[e - 1] x (runtime.estimation.powers): within e - 1 roundings
 * of x^e, and about 15 times cheaper than pow() */
static ALWAYS_INLINE void powers(double x, int count, double *pw) {
    if (count > 0) pw[0] = 1.0;
    for (int e = 1; e < count; e++) pw[e] = pw[e - 1] * x;
}

/* (tau_e, sigma, dsigma, d2sigma) of sum_h alpha_h phi^(2h+1), from pw[e] = phi^e, e < 2n */
static ALWAYS_INLINE void odd_derivatives_pw(int n, const double *alpha, const double *pw, double out[4]) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    for (int h = 0; h < n; h++) { /* d^k/dphi^k phi^p = p (p - 1) ... (p - k + 1) phi^(p - k), 0 for k > p */
        int p = 2 * h + 1;
        double a = alpha[h], c1 = (double)p, c2 = c1 * (double)(p - 1), c3 = c2 * (double)(p - 2);
        s0 += a * pw[p];
        s1 += a * (c1 * pw[p - 1]);
        s2 += a * (p > 1 ? c2 * pw[p - 2] : 0.0);
        s3 += a * (p > 1 ? c3 * pw[p - 3] : 0.0);
    }
    out[0] = s0, out[1] = s1, out[2] = s2, out[3] = s3;
}

/* the sizes n, m of a basis: n m is never formed before n <= EST_MAX_PARAMS / m (no int overflow) */
static int sizes_check(int n, int m) {
    if (n < 1) return EST_ERR_N;
    if (m < 1) return EST_ERR_M;
    if (n > EST_MAX_PARAMS / m) return EST_ERR_PARAMS;
    return EST_OK;
}

static int basis_check(int n, int m, const void *in, const void *out, double theta_c, double phi) {
    if (!in || !out) return EST_ERR_NULL;
    int status = sizes_check(n, m);
    if (status) return status;
    if (!(isfinite(theta_c) && isfinite(phi))) return EST_ERR_Z;
    return EST_OK;
}

int est_odd_regressor(int n, double phi, double *F) {
    int status = basis_check(n, 1, F, F, 0.0, phi);
    if (status) return status;
    double f[EST_MAX_PARAMS], pw[2 * EST_MAX_PARAMS];
    powers(phi, 2 * n, pw);
    for (int h = 0; h < n; h++) f[h] = pw[2 * h + 1];
    if (!all_finite(f, n)) return EST_ERR_NONFINITE_REGRESSOR;
    copy(f, n, F);
    return EST_OK;
}

int est_odd_derivatives(int n, const double *alpha, double phi, double out[4]) {
    int status = basis_check(n, 1, alpha, out, 0.0, phi);
    if (status) return status;
    double pw[2 * EST_MAX_PARAMS], o[4];
    powers(phi, 2 * n, pw);
    odd_derivatives_pw(n, alpha, pw, o);
    if (!all_finite(o, 4)) return EST_ERR_NONFINITE_OUTPUT;
    copy(o, 4, out);
    return EST_OK;
}

int est_separable_regressor(int n, int m, double theta_c, double phi, double *F) {
    int status = basis_check(n, m, F, F, theta_c, phi);
    if (status) return status;
    double f[EST_MAX_PARAMS], pw[2 * EST_MAX_PARAMS], lc[EST_MAX_PARAMS];
    powers(phi, 2 * n, pw);
    powers(theta_c, m, lc);
    for (int i = 0; i < m; i++)
        for (int j = 0; j < n; j++) f[i * n + j] = lc[i] * pw[2 * j + 1];
    if (!all_finite(f, n * m)) return EST_ERR_NONFINITE_REGRESSOR;
    copy(f, n * m, F);
    return EST_OK;
}

/* alpha_j = sum_i theta_c^i eta_{i,j} (9.22), then the odd derivatives */
static void separable_derivatives_pw(int n, int m, const double *eta, const double *lc, const double *pw,
                                     double out[4]) {
    double alpha[EST_MAX_PARAMS];
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < m; i++) s += lc[i] * eta[i * n + j];
        alpha[j] = s;
    }
    odd_derivatives_pw(n, alpha, pw, out);
}

int est_separable_derivatives(int n, int m, const double *eta, double theta_c, double phi, double out[4]) {
    int status = basis_check(n, m, eta, out, theta_c, phi);
    if (status) return status;
    double pw[2 * EST_MAX_PARAMS], lc[EST_MAX_PARAMS], o[4];
    powers(phi, 2 * n, pw);
    powers(theta_c, m, lc);
    separable_derivatives_pw(n, m, eta, lc, pw, o);
    if (!all_finite(o, 4)) return EST_ERR_NONFINITE_OUTPUT;
    copy(o, 4, out);
    return EST_OK;
}

/* ----------------------------------------------------------------------------------- the estimator */

void est_config_default(est_config *cfg) {
    est_config z = {0};
    *cfg = z;
    cfg->period = 1e-3;
    cfg->K_I = 300.0;
    cfg->n = 4;
    cfg->m = 3;
    cfg->P0 = 1e6;
    cfg->c = 1e-5;
    cfg->factor = 1.0;
    cfg->V_a = 10.0;
    cfg->V_max = 1e-5;
    cfg->V_min = 1e-7;
    cfg->alpha = 6.0;
}

int est_config_check(const est_config *cfg) {
    if (!cfg) return EST_ERR_NULL;
    if (!pos_finite(cfg->period)) return EST_ERR_PERIOD;
    if (!pos_finite(cfg->K_I)) return EST_ERR_K_I;
    /* every size and index is range-checked before it is used, and n m only as n <= MAX / m (no overflow);
     * m also when it is unused (not serial): a value outside 1 .. EST_MAX_PARAMS is a setup error there too */
    int status = sizes_check(cfg->n, cfg->serial ? cfg->m : 1);
    if (status) return status;
    if (cfg->m < 1) return EST_ERR_M;
    if (cfg->m > EST_MAX_PARAMS) return EST_ERR_PARAMS;
    if (!pos_finite(cfg->P0)) return EST_ERR_P0;
    if (!(isfinite(cfg->c) && cfg->c > 0 && cfg->c <= 1)) return EST_ERR_C;
    if (cfg->use_factor && !(isfinite(cfg->factor) && cfg->factor > 0 && cfg->factor <= 1)) return EST_ERR_FACTOR;
    if (!pos_finite(cfg->V_a)) return EST_ERR_V_A;
    if (!pos_finite(cfg->V_max)) return EST_ERR_V_MAX;
    if (!pos_finite(cfg->V_min)) return EST_ERR_V_MIN;
    if (cfg->V_min > cfg->V_max) return EST_ERR_V_ORDER;
    if (!pos_finite(cfg->alpha)) return EST_ERR_ALPHA;
    int nch = cfg->n_channels, ntr = cfg->n_transmissions;
    if (nch < 2 || nch > EST_MAX_CHANNELS) return EST_ERR_CHANNELS;
    for (int i = 0; i < nch; i++)
        if (!(isfinite(cfg->counts[i]) && cfg->counts[i] >= 1)) return EST_ERR_COUNTS;
    if (cfg->link != 0) return EST_ERR_LINK;
    if (ntr < 1 || ntr > EST_MAX_TRANSMISSIONS || (cfg->serial && ntr != 1)) return EST_ERR_TRANSMISSIONS;
    for (int i = 0; i < ntr; i++) {
        if (cfg->motor[i] < 1 || cfg->motor[i] >= nch) return EST_ERR_MOTOR;
        if (!pos_finite(cfg->B[i])) return EST_ERR_B;
        if (!(isfinite(cfg->D[i]) && cfg->D[i] >= 0)) return EST_ERR_D;
    }
    if (cfg->serial && (cfg->theta_c < 1 || cfg->theta_c >= nch || cfg->theta_c == cfg->motor[0]))
        return EST_ERR_THETA_C;
    return EST_OK;
}

/* the power tables at the current positions */
static void refresh_powers(est_state *st) {
    const est_config *c = &st->cfg;
    for (int i = 0; i < c->n_transmissions; i++) powers(st->pos[0] - st->pos[c->motor[i]], 2 * c->n, st->pw[i]);
    if (c->serial) powers(st->pos[c->theta_c], c->m, st->lc);
}

/* The update's helpers take n (odd powers, cfg.n) and size (parameters of one RLS) as arguments: est_update
 * and est_run_pair inline them twice, once with the constants n = size = 4 (not serial, the chapter-9 VSA-II
 * setting: the loops unroll, a quarter fewer instructions) and once with the configuration's values. */

/* (tau_e, sigma, dsigma, d2sigma) of each transmission into trans and their sigma sum, from the parameters and
 * power tables given; 1 if all finite */
static ALWAYS_INLINE int outputs_from(const est_state *st, const double *const alpha[EST_MAX_TRANSMISSIONS],
                                      const double *lc, const double (*pw)[2 * EST_MAX_PARAMS], double (*trans)[4],
                                      double *sigma, int n) {
    const est_config *c = &st->cfg;
    double s = 0.0;
    for (int i = 0; i < c->n_transmissions; i++) {
        if (c->serial)
            separable_derivatives_pw(n, c->m, alpha[0], lc, pw[i], trans[i]);
        else
            odd_derivatives_pw(n, alpha[i], pw[i], trans[i]);
        if (!all_finite(trans[i], 4)) return 0;
        s += trans[i][1];
    }
    *sigma = s;
    return isfinite(s);
}

static void refresh_outputs(est_state *st) {
    const double *alpha[EST_MAX_TRANSMISSIONS] = {st->rls[0].alpha, st->rls[1].alpha};
    outputs_from(st, alpha, st->lc, (const double (*)[2 * EST_MAX_PARAMS])st->pw, st->trans, &st->sigma, st->cfg.n);
}

int est_init(est_state *st, const est_config *cfg) {
    if (!st) return EST_ERR_NULL;
    int status = est_config_check(cfg);
    if (status) return status;
    st->cfg = *cfg;
    const est_config *c = &st->cfg;
    for (int i = 0; i < c->n_channels; i++) {
        status = est_mkkf_init(&st->kf[i], c->period, c->counts[i], c->V_a, c->V_max, c->V_min, c->alpha);
        if (status) return status;
        st->pos[i] = st->vel[i] = 0.0;
    }
    for (int i = 0; i < c->n_transmissions; i++) {
        status = est_residual1_init(&st->res[i], c->B[i], c->D[i], c->K_I, c->period, c->hold);
        if (status) return status;
        st->residual[i] = 0.0;
    }
    st->n_rls = c->serial ? 1 : c->n_transmissions;
    st->size = c->serial ? c->n * c->m : c->n;
    for (int i = 0; i < st->n_rls; i++) {
        status = est_rls_init(&st->rls[i], st->size, c->P0, c->c, c->use_factor, c->factor);
        if (status) return status;
    }
    refresh_powers(st);
    est_reset(st);
    return EST_OK;
}

void est_reset(est_state *st) {
    st->started = 0;
    for (int i = 0; i < st->cfg.n_transmissions; i++) est_residual1_reset(&st->res[i]);
    for (int i = 0; i < st->n_rls; i++) est_rls_reset(&st->rls[i]);
    refresh_outputs(st);
}

/* The part of an update that depends only on the readings and the filter and residual states (9.3),
 * (9.6)-(9.8), (9.14)/(9.23): the same for two estimators of one configuration fed the same readings
 * (est_run_pair computes it once for both). */
typedef struct {
    double kf[EST_MAX_CHANNELS][5], res[EST_MAX_TRANSMISSIONS][3];
    double pw[EST_MAX_TRANSMISSIONS][2 * EST_MAX_PARAMS], lc[EST_MAX_PARAMS], F[EST_MAX_TRANSMISSIONS][EST_MAX_PARAMS];
} update_front;

/* the RLS on the residual or the sensor (9.11), (9.26)-(9.28), (9.31) and the outputs (9.15)-(9.16), (9.22) */
typedef struct {
    rls_gain gain[EST_MAX_TRANSMISSIONS];
    double alpha[EST_MAX_TRANSMISSIONS][EST_MAX_PARAMS], trans[EST_MAX_TRANSMISSIONS][4], sigma;
} update_back;

static int inputs_check(const est_config *c, const double *z, const double *tau, const double *tau_e_sensor) {
    if (!all_finite(z, c->n_channels)) return EST_ERR_Z;
    if (!all_finite(tau, c->n_transmissions)) return EST_ERR_TAU;
    if (tau_e_sensor && !all_finite(tau_e_sensor, c->n_transmissions)) return EST_ERR_SENSOR;
    return EST_OK;
}

/* the new filters into fr, checked finite: a finite but absurd reading (say 1e40 rad) is refused here */
static ALWAYS_INLINE int filters_step(const est_state *st, const double *z, update_front *fr) {
    for (int i = 0; i < st->cfg.n_channels; i++) {
        const est_mkkf *f = &st->kf[i];
        double *s = fr->kf[i];
        if (st->started) {
            s[0] = f->x, s[1] = f->v, s[2] = f->p11, s[3] = f->p12, s[4] = f->p22;
        } else { /* the first reading starts the filter: x = z, dx = 0 */
            s[0] = z[i], s[1] = 0.0, s[2] = f->V_max, s[3] = 0.0, s[4] = f->V_max / pow(f->T, 2);
        }
        mkkf_step(f, s, z[i]);
        if (!all_finite(s, 5)) return EST_ERR_NONFINITE_FILTER;
    }
    return EST_OK;
}

/* the new residuals from the torques and the new filters in fr */
static ALWAYS_INLINE int residuals_step(const est_state *st, const double *tau, update_front *fr) {
    const est_config *c = &st->cfg;
    for (int i = 0; i < c->n_transmissions; i++) {
        residual1_step(&st->res[i], tau[i], fr->kf[c->motor[i]][0], fr->kf[c->motor[i]][1], fr->res[i]);
        if (!all_finite(fr->res[i], 3)) return EST_ERR_NONFINITE_RESIDUAL;
    }
    return EST_OK;
}

/* the power tables and the regressor from the new filters in fr */
static ALWAYS_INLINE int regressor_step(const est_state *st, update_front *fr, int n, int size) {
    const est_config *c = &st->cfg;
    int ntr = c->n_transmissions;
    for (int i = 0; i < ntr; i++) {
        powers(fr->kf[0][0] - fr->kf[c->motor[i]][0], 2 * n, fr->pw[i]);
        if (!all_finite(fr->pw[i], 2 * n)) return EST_ERR_NONFINITE_REGRESSOR;
    }
    if (c->serial) {
        powers(fr->kf[c->theta_c][0], c->m, fr->lc);
        if (!all_finite(fr->lc, c->m)) return EST_ERR_NONFINITE_REGRESSOR;
        for (int i = 0; i < c->m; i++)
            for (int j = 0; j < n; j++) fr->F[0][i * n + j] = fr->lc[i] * fr->pw[0][2 * j + 1]; /* (9.23) */
    } else {
        for (int i = 0; i < ntr; i++)
            for (int j = 0; j < n; j++) fr->F[i][j] = fr->pw[i][2 * j + 1]; /* (9.14) */
    }
    for (int i = 0; i < st->n_rls; i++)
        if (!all_finite(fr->F[i], size)) return EST_ERR_NONFINITE_REGRESSOR;
    return EST_OK;
}

/* the new filters, residuals, power tables and regressor into fr, each checked finite, in that order */
static ALWAYS_INLINE int front_step(const est_state *st, const double *z, const double *tau, update_front *fr, int n,
                                    int size) {
    int status = filters_step(st, z, fr);
    if (!status) status = residuals_step(st, tau, fr);
    if (!status) status = regressor_step(st, fr, n, size);
    return status;
}

/* gain: the gains of the RLS covariances this estimator shares with others (est_run_group), or NULL: computed
 * here into bk->gain */
static ALWAYS_INLINE int back_step(const est_state *st, const update_front *fr, const double *tau_e_sensor,
                                   const rls_gain *gain, update_back *bk, int n, int size) {
    for (int i = 0; i < st->n_rls; i++) {
        const est_rls *r = &st->rls[i];
        int ok = gain ? 1 : rls_gain_n(r, fr->F[i], &bk->gain[i], size);
        ok &= rls_alpha_n(r, fr->F[i], tau_e_sensor ? tau_e_sensor[i] : fr->res[i][2], gain ? &gain[i] : &bk->gain[i],
                          bk->alpha[i], size);
        if (!ok) return EST_ERR_NONFINITE_RLS;
    }
    const double *alpha[EST_MAX_TRANSMISSIONS] = {bk->alpha[0], bk->alpha[1]};
    if (!outputs_from(st, alpha, fr->lc, fr->pw, bk->trans, &bk->sigma, n)) return EST_ERR_NONFINITE_OUTPUT;
    return EST_OK;
}

static ALWAYS_INLINE void commit(est_state *st, const update_front *fr, const double *tau, const rls_gain *gain,
                                 const update_back *bk, int n, int size) {
    const est_config *c = &st->cfg;
    for (int i = 0; i < c->n_channels; i++) {
        est_mkkf *f = &st->kf[i];
        const double *s = fr->kf[i];
        f->x = s[0], f->v = s[1], f->p11 = s[2], f->p12 = s[3], f->p22 = s[4];
        st->pos[i] = s[0], st->vel[i] = s[1];
    }
    for (int i = 0; i < c->n_transmissions; i++) {
        residual1_commit(&st->res[i], tau[i], fr->res[i]);
        st->residual[i] = fr->res[i][2];
        copy(fr->pw[i], 2 * n, st->pw[i]);
        copy(bk->trans[i], 4, st->trans[i]);
    }
    if (c->serial) copy(fr->lc, c->m, st->lc);
    for (int i = 0; i < st->n_rls; i++) rls_commit_n(&st->rls[i], &gain[i], bk->alpha[i], size);
    st->sigma = bk->sigma;
    st->started = 1;
}

static ALWAYS_INLINE int update_n(est_state *st, const double *z, const double *tau, const double *tau_e_sensor,
                                  int n, int size) {
    update_front fr;
    update_back bk;
    int status = inputs_check(&st->cfg, z, tau, tau_e_sensor); /* every input, before anything changes */
    if (!status) status = front_step(st, z, tau, &fr, n, size);
    if (!status) status = back_step(st, &fr, tau_e_sensor, NULL, &bk, n, size);
    if (!status) commit(st, &fr, tau, bk.gain, &bk, n, size);
    return status;
}

static int common_case(const est_state *st) { return !st->cfg.serial && st->cfg.n == 4; }

static int update(est_state *st, const double *z, const double *tau, const double *tau_e_sensor) {
    if (!st || !z || !tau) return EST_ERR_NULL;
    return common_case(st) ? update_n(st, z, tau, tau_e_sensor, 4, 4)
                           : update_n(st, z, tau, tau_e_sensor, st->cfg.n, st->size);
}

int est_update(est_state *st, const double *z, const double *tau, const double *tau_e_sensor) {
    return update(st, z, tau, tau_e_sensor);
}

int est_n_channels(const est_state *st) { return st->cfg.n_channels; }
int est_n_transmissions(const est_state *st) { return st->cfg.n_transmissions; }
int est_n_params(const est_state *st) { return st->size; }

int est_transmission(const est_state *st, int i, double out[4]) {
    const est_config *c = &st->cfg;
    if (i < 0 || i >= c->n_transmissions) return EST_ERR_TRANSMISSIONS;
    copy(st->trans[i], 4, out);
    return EST_OK;
}

double est_stiffness(const est_state *st) { return st->sigma; }

double est_position(const est_state *st, int channel) {
    return channel >= 0 && channel < st->cfg.n_channels ? st->pos[channel] : NAN;
}
double est_velocity(const est_state *st, int channel) {
    return channel >= 0 && channel < st->cfg.n_channels ? st->vel[channel] : NAN;
}
double est_residual(const est_state *st, int transmission) {
    return transmission >= 0 && transmission < st->cfg.n_transmissions ? st->residual[transmission] : NAN;
}
const double *est_parameters(const est_state *st, int rls) {
    return rls >= 0 && rls < st->n_rls ? st->rls[rls].alpha : NULL;
}

int est_output_size(const est_state *st) { return 1 + 5 * st->cfg.n_transmissions + 2 * st->cfg.n_channels; }

void est_outputs(const est_state *st, double *out) {
    int ntr = st->cfg.n_transmissions, nch = st->cfg.n_channels;
    for (int i = 0; i < ntr; i++) copy(st->trans[i], 4, out + 1 + 4 * i);
    out[0] = st->sigma;
    double *o = out + 1 + 4 * ntr;
    for (int i = 0; i < nch; i++) o[i] = st->pos[i], o[nch + i] = st->vel[i];
    for (int i = 0; i < ntr; i++) o[2 * nch + i] = st->residual[i];
}

int est_update_outputs(est_state *st, const double *z, const double *tau, const double *tau_e_sensor,
                       double *out) {
    int status = est_update(st, z, tau, tau_e_sensor);
    if (status == EST_OK && out) est_outputs(st, out);
    return status;
}

/* every tau slot is checked (a binding copies all the model's torques there, unused slots stay 0) */
int est_update_packed(est_state *st, double *io) {
    if (!io) return EST_ERR_NULL;
    if (!all_finite(io + EST_IO_TAU, EST_MAX_CHANNELS)) return EST_ERR_TAU;
    return est_update_outputs(st, io + EST_IO_Z, io + EST_IO_TAU, NULL, io + EST_IO_OUT);
}

int est_update_packed_sensor(est_state *st, double *io) {
    if (!io) return EST_ERR_NULL;
    if (!all_finite(io + EST_IO_TAU, EST_MAX_CHANNELS)) return EST_ERR_TAU;
    return est_update_outputs(st, io + EST_IO_Z, io + EST_IO_TAU, io + EST_IO_SENSOR, io + EST_IO_OUT);
}

int est_run(est_state *st, long N, const double *Z, const double *TAU, const double *TAU_E, double *stiffness,
            double *trans, double *states, double *residuals, long *done) {
    if (done) *done = 0;
    if (!st || (N > 0 && (!Z || !TAU || !stiffness))) return EST_ERR_NULL;
    if (N < 0) return EST_ERR_SAMPLES;
    int nch = st->cfg.n_channels, ntr = st->cfg.n_transmissions;
    for (long k = 0; k < N; k++) {
        int status = update(st, Z + k * nch, TAU + k * ntr, TAU_E ? TAU_E + k * ntr : NULL);
        if (status) return status;
        stiffness[k] = st->sigma;
        if (trans)
            for (int i = 0; i < ntr; i++) copy(st->trans[i], 4, trans + (k * ntr + i) * 4);
        if (states)
            for (int i = 0; i < nch; i++) states[k * 2 * nch + i] = st->pos[i], states[k * 2 * nch + nch + i] = st->vel[i];
        if (residuals)
            for (int i = 0; i < ntr; i++) residuals[k * ntr + i] = st->residual[i];
        if (done) *done = k + 1;
    }
    return EST_OK;
}

/* 1 if a and b would compute the same filters, regressors and RLS gains from the same readings: the same
 * channels, transmissions and basis, and bitwise the same filters and RLS covariances */
static int same_filters(const est_state *a, const est_state *b) {
    const est_config *ca = &a->cfg, *cb = &b->cfg;
    if (ca->n_channels != cb->n_channels || ca->n_transmissions != cb->n_transmissions || ca->n != cb->n ||
        ca->serial != cb->serial || a->started != b->started) /* n_rls and size follow from these and m */
        return 0;
    if (ca->serial && (ca->m != cb->m || ca->theta_c != cb->theta_c)) return 0;
    for (int i = 0; i < ca->n_transmissions; i++)
        if (ca->motor[i] != cb->motor[i]) return 0;
    for (int i = 0; i < a->n_rls; i++)
        if (!same_gain(&a->rls[i], &b->rls[i])) return 0;
    return memcmp(a->kf, b->kf, (size_t)ca->n_channels * sizeof a->kf[0]) == 0;
}

/* ... and the same residuals from the same torques (a RESIDUAL and a SENSOR estimator fed the same record) */
static int same_front(const est_state *a, const est_state *b) {
    if (!same_filters(a, b)) return 0;
    for (int i = 0; i < a->cfg.n_transmissions; i++)
        if (memcmp(&a->res[i], &b->res[i], sizeof a->res[i])) return 0;
    return 1;
}

/* 1 if the m pairs can share one pass: 2 m distinct estimators, each pair the same front, every pair the
 * filters and covariances of the first */
static int group_ok(est_state *const *res, est_state *const *sen, int m) {
    for (int r = 0; r < m; r++) {
        if (!res[r] || !sen[r] || !same_front(res[r], sen[r]) || (r && !same_filters(res[0], res[r]))) return 0;
        for (int q = 0; q <= r; q++)
            if (res[q] == sen[r] || sen[q] == res[r] || (q < r && (res[q] == res[r] || sen[q] == sen[r]))) return 0;
    }
    return 1;
}

/* The shared pass: per sample the filters, regressors and RLS gains once (from res[0]; every estimator holds
 * the same), then per row its residuals, the RLS updates of its two estimators and their commits. Stops at the
 * first row and sample where anything fails; kd[r]: the samples row r has done (the rows before the failing
 * one are a sample ahead). */
static ALWAYS_INLINE void group_n(est_state *const *res, est_state *const *sen, int m, long N, const double *Z,
                                  const double *const *TAU, const double *const *TAU_E, double *const *out_res,
                                  double *const *out_sen, long *kd, int n, int size) {
    const est_state *lead = res[0];
    int nch = lead->cfg.n_channels, ntr = lead->cfg.n_transmissions;
    update_front fr;
    update_back br, bs;
    rls_gain gain[EST_MAX_TRANSMISSIONS];
    for (int r = 0; r < m; r++) kd[r] = 0;
    for (long k = 0; k < N; k++) {
        const double *z = Z + k * nch;
        if (!all_finite(z, nch) || filters_step(lead, z, &fr) || regressor_step(lead, &fr, n, size)) return;
        for (int i = 0; i < lead->n_rls; i++)
            if (!rls_gain_n(&lead->rls[i], fr.F[i], &gain[i], size)) return;
        for (int r = 0; r < m; r++) {
            const double *tau = TAU[r] + k * ntr, *te = TAU_E[r] + k * ntr;
            if (!all_finite(tau, ntr) || !all_finite(te, ntr) || residuals_step(res[r], tau, &fr) ||
                back_step(res[r], &fr, NULL, gain, &br, n, size) || back_step(sen[r], &fr, te, gain, &bs, n, size))
                return;
            commit(res[r], &fr, tau, gain, &br, n, size);
            commit(sen[r], &fr, tau, gain, &bs, n, size);
            out_res[r][k] = res[r]->sigma;
            out_sen[r][k] = sen[r]->sigma;
            kd[r] = k + 1;
        }
    }
}

static void group(est_state *const *res, est_state *const *sen, int m, long N, const double *Z,
                  const double *const *TAU, const double *const *TAU_E, double *const *out_res, double *const *out_sen,
                  long *kd) {
    if (common_case(res[0]))
        group_n(res, sen, m, N, Z, TAU, TAU_E, out_res, out_sen, kd, 4, 4);
    else
        group_n(res, sen, m, N, Z, TAU, TAU_E, out_res, out_sen, kd, res[0]->cfg.n, res[0]->size);
}

int est_run_pair(est_state *res, est_state *sen, long N, const double *Z, const double *TAU, const double *TAU_E,
                 double *stiffness_res, double *stiffness_sen, int status[2], long done[2]) {
    if (!status || !done) return EST_ERR_NULL;
    long k = 0;
    if (N > 0 && Z && TAU && TAU_E && stiffness_res && stiffness_sen && group_ok(&res, &sen, 1))
        group(&res, &sen, 1, N, Z, &TAU, &TAU_E, &stiffness_res, &stiffness_sen, &k);
    int nch = res ? res->cfg.n_channels : 0, ntr = res ? res->cfg.n_transmissions : 0;
    status[0] = est_run(res, N - k, k ? Z + k * nch : Z, k ? TAU + k * ntr : TAU, NULL,
                        stiffness_res ? stiffness_res + k : NULL, NULL, NULL, NULL, &done[0]);
    status[1] = est_run(sen, N - k, k ? Z + k * nch : Z, k ? TAU + k * ntr : TAU, k ? TAU_E + k * ntr : TAU_E,
                        stiffness_sen ? stiffness_sen + k : NULL, NULL, NULL, NULL, &done[1]);
    done[0] += k, done[1] += k;
    return status[0] ? status[0] : status[1];
}

int est_run_group(est_state *const *res, est_state *const *sen, int m, long N, const double *Z, const double *TAU,
                  const double *TAU_E, double *stiffness, int *status, long *done) {
    if (!status || !done || (m > 0 && (!res || !sen))) return EST_ERR_NULL;
    if (m < 0) return EST_ERR_GROUP;
    int ntr = m && res[0] ? res[0]->cfg.n_transmissions : 0, nch = m && res[0] ? res[0]->cfg.n_channels : 0;
    if (m > EST_MAX_GROUP) { /* in passes of EST_MAX_GROUP rows */
        int first = EST_OK;
        for (int r0 = 0; r0 < m; r0 += EST_MAX_GROUP) {
            long off = (long)r0 * N;
            int st = est_run_group(res + r0, sen + r0, m - r0 < EST_MAX_GROUP ? m - r0 : EST_MAX_GROUP, N, Z,
                                   TAU ? TAU + off * ntr : NULL, TAU_E ? TAU_E + off * ntr : NULL,
                                   stiffness ? stiffness + 2 * off : NULL, status + 2 * r0, done + 2 * r0);
            if (!first) first = st;
        }
        return first;
    }
    const double *tau[EST_MAX_GROUP], *te[EST_MAX_GROUP];
    double *out_res[EST_MAX_GROUP], *out_sen[EST_MAX_GROUP];
    long kd[EST_MAX_GROUP] = {0};
    if (m > 0 && N > 0 && Z && TAU && TAU_E && stiffness && group_ok(res, sen, m)) {
        for (int r = 0; r < m; r++) {
            tau[r] = TAU + r * N * ntr, te[r] = TAU_E + r * N * ntr;
            out_res[r] = stiffness + 2 * N * r, out_sen[r] = stiffness + 2 * N * r + N;
        }
        group(res, sen, m, N, Z, tau, te, out_res, out_sen, kd);
    }
    int first = EST_OK;
    for (int r = 0; r < m; r++) { /* every row from where the shared pass left it: all of it if none ran */
        long k = kd[r];
        int st = est_run_pair(res[r], sen[r], N - k, Z ? Z + k * nch : NULL,
                              TAU ? TAU + (r * N + k) * ntr : NULL, TAU_E ? TAU_E + (r * N + k) * ntr : NULL,
                              stiffness ? stiffness + 2 * N * r + k : NULL,
                              stiffness ? stiffness + 2 * N * r + N + k : NULL, status + 2 * r, done + 2 * r);
        done[2 * r] += k, done[2 * r + 1] += k;
        if (!first) first = st;
    }
    return first;
}

long est_sizeof(int which) {
    switch (which) {
    case 0: return (long)sizeof(est_state);
    case 1: return (long)sizeof(est_config);
    case 2: return (long)sizeof(est_mkkf);
    case 3: return (long)sizeof(est_residual1);
    case 4: return (long)sizeof(est_residual2);
    case 5: return (long)sizeof(est_rls);
    case 6: return EST_IO_OUT;
    case 7: return EST_IO_SIZE;
    default: return -1;
    }
}
