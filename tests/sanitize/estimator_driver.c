/* Every public entry point of runtime/c/estimator.h with normal and adversarial inputs (NaN, inf, 1e300,
 * -1e40, zero period, huge and negative sizes, indices out of range, minimal and maximal configs), built with
 * -fsanitize=address,undefined by tests/sanitize/test_estimator_sanitizers.py. Checks the documented statuses
 * and that a refused call leaves its object byte-for-byte as it was; exit 0 only if every check holds (a
 * sanitizer report aborts the run on its own). */
#include "estimator.h"

#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

static int failures = 0;

#define CHECK(cond)                                                                 \
    do {                                                                            \
        if (!(cond)) {                                                              \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            failures++;                                                             \
        }                                                                           \
    } while (0)

/* a call that must fail with `status` and leave the `size` bytes at `obj` untouched */
#define REFUSED(obj, status, call)                                 \
    do {                                                           \
        static unsigned char saved_[sizeof(*(obj))];               \
        memcpy(saved_, (obj), sizeof(*(obj)));                     \
        int got_ = (call);                                         \
        if (got_ != (status))                                      \
            fprintf(stderr, "%s:%d: %s gave %d, expected %d\n", __FILE__, __LINE__, #call, got_, (status)); \
        CHECK(got_ == (status));                                   \
        CHECK(memcmp(saved_, (obj), sizeof(*(obj))) == 0);         \
    } while (0)

static const double HUGE_VALUES[] = {1e300, -1e40, 1e40, -1.7e308, 1e200};

static est_state st, st2; /* static: about 35 kB each */
static est_state pair_res, pair_sen, one_res, one_sen;

/* est_run_pair from st's state (its sensor twin `ahead` samples later) equals two est_run calls: outputs,
 * statuses, counts and final states (N <= 16) */
static void pair_equals_two_runs(long N, const double *Z, const double *TAU, const double *TE, int ahead) {
    double pr[2][16], one[2][16];
    int ps[2] = {-1, -1};
    long pd[2] = {-1, -1}, d0 = -1, d1 = -1;
    for (int k = 0; k < 16; k++) pr[0][k] = pr[1][k] = one[0][k] = one[1][k] = -7.0;
    memcpy(&pair_res, &st, sizeof st);
    memcpy(&pair_sen, &st, sizeof st);
    for (int k = 0; k < ahead; k++) est_update(&pair_sen, Z, TAU, TE);
    memcpy(&one_res, &pair_res, sizeof st);
    memcpy(&one_sen, &pair_sen, sizeof st);
    int s = est_run_pair(&pair_res, &pair_sen, N, Z, TAU, TE, pr[0], pr[1], ps, pd);
    int s0 = est_run(&one_res, N, Z, TAU, NULL, one[0], NULL, NULL, NULL, &d0);
    int s1 = est_run(&one_sen, N, Z, TAU, TE, one[1], NULL, NULL, NULL, &d1);
    CHECK(ps[0] == s0 && ps[1] == s1 && s == (s0 ? s0 : s1) && pd[0] == d0 && pd[1] == d1);
    CHECK(memcmp(pr, one, sizeof pr) == 0);
    CHECK(memcmp(&pair_res, &one_res, sizeof st) == 0 && memcmp(&pair_sen, &one_sen, sizeof st) == 0);
}

/* est_run_group of m rows from st's state (row r's torques and sensor readings TAU, TE + 1e-3 r) equals one
 * est_run_pair per row: outputs, statuses, counts and final states (N <= 16, m <= GROUP_ROWS) */
enum { GROUP_ROWS = EST_MAX_GROUP + 2 }; /* past one shared pass */
static est_state grp[2][GROUP_ROWS], ref[2][GROUP_ROWS];
static void group_equals_pairs(int m, long N, const double *Z, const double *TAU, const double *TE) {
    int ntr = st.cfg.n_transmissions, gs[2 * GROUP_ROWS], rs[2];
    long gd[2 * GROUP_ROWS], rd[2];
    static double T[GROUP_ROWS * 16 * EST_MAX_TRANSMISSIONS], S[GROUP_ROWS * 16 * EST_MAX_TRANSMISSIONS];
    static double out[GROUP_ROWS * 2 * 16], want[2][16];
    est_state *res[GROUP_ROWS], *sen[GROUP_ROWS];
    for (int r = 0; r < m; r++) {
        for (long k = 0; k < N * ntr; k++) T[r * N * ntr + k] = TAU[k] + 1e-3 * r, S[r * N * ntr + k] = TE[k] + 1e-3 * r;
        for (int i = 0; i < 2; i++) memcpy(&grp[i][r], &st, sizeof st), memcpy(&ref[i][r], &st, sizeof st);
        res[r] = &grp[0][r], sen[r] = &grp[1][r];
    }
    for (int k = 0; k < m * 2 * 16; k++) out[k] = -7.0;
    int s = est_run_group(res, sen, m, N, Z, T, S, out, gs, gd), first = EST_OK;
    for (int r = 0; r < m; r++) {
        for (int k = 0; k < 16; k++) want[0][k] = want[1][k] = -7.0;
        int sr = est_run_pair(&ref[0][r], &ref[1][r], N, Z, T + r * N * ntr, S + r * N * ntr, want[0], want[1], rs, rd);
        if (!first) first = sr;
        CHECK(gs[2 * r] == rs[0] && gs[2 * r + 1] == rs[1] && gd[2 * r] == rd[0] && gd[2 * r + 1] == rd[1]);
        CHECK(memcmp(out + 2 * N * r, want[0], N * sizeof(double)) == 0);
        CHECK(memcmp(out + 2 * N * r + N, want[1], N * sizeof(double)) == 0);
        CHECK(memcmp(&grp[0][r], &ref[0][r], sizeof st) == 0 && memcmp(&grp[1][r], &ref[1][r], sizeof st) == 0);
    }
    CHECK(s == first);
}

static void building_blocks(void) {
    est_mkkf f;
    CHECK(est_mkkf_init(NULL, 1e-3, 4096, 10, 1e-5, 1e-7, 6) == EST_ERR_NULL);
    CHECK(est_mkkf_init(&f, 0.0, 4096, 10, 1e-5, 1e-7, 6) == EST_ERR_PERIOD);
    CHECK(est_mkkf_init(&f, NAN, 4096, 10, 1e-5, 1e-7, 6) == EST_ERR_PERIOD);
    CHECK(est_mkkf_init(&f, 1e-3, 0.5, 10, 1e-5, 1e-7, 6) == EST_ERR_COUNTS);
    CHECK(est_mkkf_init(&f, 1e-3, INFINITY, 10, 1e-5, 1e-7, 6) == EST_ERR_COUNTS);
    CHECK(est_mkkf_init(&f, 1e-3, 4096, -1, 1e-5, 1e-7, 6) == EST_ERR_V_A);
    CHECK(est_mkkf_init(&f, 1e-3, 4096, 10, 1e-7, 1e-5, 6) == EST_ERR_V_ORDER);
    CHECK(est_mkkf_init(&f, 1e-3, 4096, 10, 1e-5, 1e-7, 6) == EST_OK);
    est_mkkf_reset(&f, 0.1, 0.0);
    CHECK(isfinite(est_mkkf_variance(&f, 0.0)) && isfinite(est_mkkf_variance(&f, INFINITY)));
    CHECK(isfinite(est_mkkf_variance(&f, NAN)) && isfinite(est_mkkf_variance(&f, -1e300)));
    double x = 0, v = 0;
    CHECK(est_mkkf_update(&f, 0.11, &x, &v) == EST_OK && isfinite(x) && isfinite(v));
    CHECK(est_mkkf_update(&f, 0.12, NULL, NULL) == EST_OK);
    REFUSED(&f, EST_ERR_Z, est_mkkf_update(&f, NAN, &x, &v));
    REFUSED(&f, EST_ERR_Z, est_mkkf_update(&f, -INFINITY, &x, &v));
    REFUSED(&f, EST_ERR_NONFINITE_FILTER, est_mkkf_update(&f, -1.7e308, &x, &v));
    CHECK(est_mkkf_update(NULL, 0.0, NULL, NULL) == EST_ERR_NULL);

    est_residual1 r1;
    CHECK(est_residual1_init(&r1, 0.0, 0.0, 300, 1e-3, 0) == EST_ERR_B);
    CHECK(est_residual1_init(&r1, 1.0, -1.0, 300, 1e-3, 0) == EST_ERR_D);
    CHECK(est_residual1_init(&r1, 1.0, 0.0, 0.0, 1e-3, 0) == EST_ERR_K_I);
    CHECK(est_residual1_init(&r1, 1.0, 0.0, 300, 0.0, 0) == EST_ERR_PERIOD);
    CHECK(est_residual1_init(NULL, 1.0, 0.0, 300, 1e-3, 0) == EST_ERR_NULL);
    for (int hold = 0; hold < 2; hold++) {
        CHECK(est_residual1_init(&r1, 1.0, 0.1, 300, 1e-3, hold) == EST_OK);
        CHECK(est_residual1_update(&r1, 0.1, 0.0, 0.0, &x) == EST_OK && isfinite(x));
        CHECK(est_residual1_update(&r1, 0.1, 0.01, 0.5, NULL) == EST_OK);
        REFUSED(&r1, EST_ERR_Z, est_residual1_update(&r1, 0.1, NAN, 0.0, &x));
        REFUSED(&r1, EST_ERR_TAU, est_residual1_update(&r1, INFINITY, 0.0, 0.0, &x));
        REFUSED(&r1, EST_ERR_NONFINITE_RESIDUAL, est_residual1_update(&r1, 0.1, 0.0, 1e307, &x));
        est_residual1_reset(&r1);
    }
    CHECK(est_residual1_update(NULL, 0, 0, 0, NULL) == EST_ERR_NULL);

    est_residual2 r2;
    CHECK(est_residual2_init(&r2, 1.0, 0.1, 0.0, 200, 1e-3) == EST_ERR_K_1);
    CHECK(est_residual2_init(&r2, 1.0, 0.1, 1e4, -1.0, 1e-3) == EST_ERR_K_2);
    CHECK(est_residual2_init(&r2, 1.0, 0.1, 1e4, 200, 0.0) == EST_ERR_PERIOD);
    CHECK(est_residual2_init(&r2, 1.0, 0.1, 1e4, 200, 1e-3) == EST_OK);
    CHECK(est_residual2_update(&r2, 0.1, 0.0, &x) == EST_OK && isfinite(x));
    REFUSED(&r2, EST_ERR_Z, est_residual2_update(&r2, 0.1, NAN, &x));
    REFUSED(&r2, EST_ERR_TAU, est_residual2_update(&r2, NAN, 0.0, &x));
    REFUSED(&r2, EST_ERR_NONFINITE_RESIDUAL, est_residual2_update(&r2, 0.1, 1.7e308, &x));
    est_residual2_reset(&r2);
    CHECK(est_residual2_update(NULL, 0, 0, NULL) == EST_ERR_NULL);

    static est_rls rls;
    CHECK(est_rls_init(&rls, 0, 1e6, 1.0, 0, 1.0) == EST_ERR_N);
    CHECK(est_rls_init(&rls, INT_MIN, 1e6, 1.0, 0, 1.0) == EST_ERR_N);
    CHECK(est_rls_init(&rls, EST_MAX_PARAMS + 1, 1e6, 1.0, 0, 1.0) == EST_ERR_PARAMS);
    CHECK(est_rls_init(&rls, INT_MAX, 1e6, 1.0, 0, 1.0) == EST_ERR_PARAMS);
    CHECK(est_rls_init(&rls, 4, 0.0, 1.0, 0, 1.0) == EST_ERR_P0);
    CHECK(est_rls_init(&rls, 4, 1e6, 0.0, 0, 1.0) == EST_ERR_C);
    CHECK(est_rls_init(&rls, 4, 1e6, 1.0, 1, 2.0) == EST_ERR_FACTOR);
    CHECK(est_rls_init(NULL, 4, 1e6, 1.0, 0, 1.0) == EST_ERR_NULL);
    double P0[16] = {2, 1, 0, 0, 1, 2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}, bad[16];
    memcpy(bad, P0, sizeof bad);
    bad[1] = 5; /* not symmetric */
    CHECK(est_rls_init_matrix(&rls, 4, bad, 1.0, 0, 1.0) == EST_ERR_P0);
    bad[1] = bad[4] = 5; /* symmetric, not positive definite */
    CHECK(est_rls_init_matrix(&rls, 4, bad, 1.0, 0, 1.0) == EST_ERR_P0);
    bad[0] = NAN;
    CHECK(est_rls_init_matrix(&rls, 4, bad, 1.0, 0, 1.0) == EST_ERR_P0);
    CHECK(est_rls_init_matrix(&rls, 4, NULL, 1.0, 0, 1.0) == EST_ERR_NULL);
    CHECK(est_rls_init_matrix(&rls, -4, P0, 1.0, 0, 1.0) == EST_ERR_N);
    CHECK(est_rls_init_matrix(&rls, 4, P0, 1e-5, 0, 1.0) == EST_OK);
    CHECK(est_rls_init(&rls, 4, 1e6, 1e-5, 0, 1.0) == EST_OK);
    double F[EST_MAX_PARAMS] = {0.1, 0.01, 0.001, 0.0001};
    for (int k = 0; k < 10; k++) CHECK(est_rls_update(&rls, F, 0.3) == EST_OK);
    double Fbig[4] = {1e200, 1e200, 1e200, 1e200}, Fnan[4] = {0.1, NAN, 0, 0};
    REFUSED(&rls, EST_ERR_NONFINITE_RLS, est_rls_update(&rls, Fbig, 1.0));
    REFUSED(&rls, EST_ERR_Z, est_rls_update(&rls, Fnan, 1.0));
    REFUSED(&rls, EST_ERR_SENSOR, est_rls_update(&rls, F, INFINITY));
    CHECK(est_rls_update(NULL, F, 1.0) == EST_ERR_NULL && est_rls_update(&rls, NULL, 1.0) == EST_ERR_NULL);
    est_rls_reset(&rls);
    CHECK(est_rls_init(&rls, 3, 1e6, 1.0, 1, 0.5) == EST_OK && est_rls_update(&rls, F, 0.2) == EST_OK);

    /* bases: sizes huge and negative (no int overflow in n m), NaN and huge arguments, outputs untouched */
    double out[4] = {7, 7, 7, 7}, G[EST_MAX_PARAMS], alpha[EST_MAX_PARAMS] = {1, 2, 3, 4};
    for (int i = 0; i < EST_MAX_PARAMS; i++) G[i] = 7;
    REFUSED(&G, EST_ERR_PARAMS, est_separable_regressor(4, (1 << 30) + 1, 1.0, 0.1, G));
    REFUSED(&G, EST_ERR_PARAMS, est_separable_regressor(INT_MAX, INT_MAX, 1.0, 0.1, G));
    REFUSED(&G, EST_ERR_M, est_separable_regressor(4, INT_MIN, 1.0, 0.1, G));
    REFUSED(&G, EST_ERR_N, est_separable_regressor(-4, -8, 1.0, 0.1, G));
    REFUSED(&G, EST_ERR_PARAMS, est_odd_regressor(INT_MAX, 0.1, G));
    REFUSED(&G, EST_ERR_Z, est_odd_regressor(4, NAN, G));
    REFUSED(&G, EST_ERR_Z, est_separable_regressor(4, 3, INFINITY, 0.1, G));
    REFUSED(&out, EST_ERR_PARAMS, est_separable_derivatives(4, (1 << 30) + 1, alpha, 1.0, 0.1, out));
    REFUSED(&out, EST_ERR_N, est_odd_derivatives(0, alpha, 0.1, out));
    REFUSED(&out, EST_ERR_Z, est_odd_derivatives(4, alpha, NAN, out));
    CHECK(est_odd_regressor(4, 0.1, NULL) == EST_ERR_NULL && est_odd_derivatives(4, NULL, 0.1, out) == EST_ERR_NULL);
    for (size_t i = 0; i < sizeof HUGE_VALUES / sizeof *HUGE_VALUES; i++) {
        double h = HUGE_VALUES[i];
        int s = est_odd_regressor(4, h, G);
        CHECK(s == EST_OK || s == EST_ERR_NONFINITE_REGRESSOR);
        s = est_separable_regressor(4, 3, h, h, G);
        CHECK(s == EST_OK || s == EST_ERR_NONFINITE_REGRESSOR);
        s = est_odd_derivatives(4, alpha, h, out);
        CHECK(s == EST_OK || s == EST_ERR_NONFINITE_OUTPUT);
        s = est_separable_derivatives(2, 2, alpha, h, 0.1, out);
        CHECK(s == EST_OK || s == EST_ERR_NONFINITE_OUTPUT);
    }
    CHECK(est_odd_regressor(EST_MAX_PARAMS, 0.5, G) == EST_OK && isfinite(G[EST_MAX_PARAMS - 1]));
    CHECK(est_separable_regressor(8, 4, 0.5, 0.2, G) == EST_OK && est_odd_derivatives(4, alpha, 0.1, out) == EST_OK);
    CHECK(est_separable_derivatives(8, 4, G, 0.5, 0.2, out) == EST_OK && isfinite(out[3]));
}

static void config(est_config *c, int serial) {
    est_config_default(c);
    c->serial = serial;
    c->n_channels = 3;
    c->counts[0] = c->counts[1] = c->counts[2] = 4096;
    c->n_transmissions = serial ? 1 : 2;
    c->motor[0] = 1, c->B[0] = 0.0073, c->D[0] = 0.0;
    c->motor[1] = 2, c->B[1] = 0.0073, c->D[1] = 0.001;
    c->theta_c = 2;
}

#define BAD_CONFIG(field, value, status) \
    do {                                 \
        config(&c, 1);                   \
        c.field = (value);               \
        REFUSED(&st, (status), est_init(&st, &c)); \
        CHECK(est_config_check(&c) == (status)); \
    } while (0)

static void configs(void) {
    est_config c;
    CHECK(est_config_check(NULL) == EST_ERR_NULL);
    config(&c, 0);
    CHECK(est_init(NULL, &c) == EST_ERR_NULL && est_init(&st, NULL) == EST_ERR_NULL);
    BAD_CONFIG(period, 0.0, EST_ERR_PERIOD);
    BAD_CONFIG(period, -1e-3, EST_ERR_PERIOD);
    BAD_CONFIG(period, NAN, EST_ERR_PERIOD);
    BAD_CONFIG(K_I, INFINITY, EST_ERR_K_I);
    BAD_CONFIG(n, 0, EST_ERR_N);
    BAD_CONFIG(n, INT_MIN, EST_ERR_N);
    BAD_CONFIG(n, INT_MAX, EST_ERR_PARAMS);
    BAD_CONFIG(m, (1 << 30) + 1, EST_ERR_PARAMS); /* 4 m wrapped to 4 in int: the SIGSEGV of issue 12 */
    BAD_CONFIG(m, INT_MAX, EST_ERR_PARAMS);
    BAD_CONFIG(m, -1, EST_ERR_M);
    BAD_CONFIG(m, INT_MIN, EST_ERR_M);
    BAD_CONFIG(P0, -1.0, EST_ERR_P0);
    BAD_CONFIG(c, 1.5, EST_ERR_C);
    BAD_CONFIG(V_min, 1.0, EST_ERR_V_ORDER);
    BAD_CONFIG(alpha, NAN, EST_ERR_ALPHA);
    BAD_CONFIG(n_channels, 1, EST_ERR_CHANNELS);
    BAD_CONFIG(n_channels, EST_MAX_CHANNELS + 1, EST_ERR_CHANNELS);
    BAD_CONFIG(n_channels, INT_MIN, EST_ERR_CHANNELS);
    BAD_CONFIG(n_channels, INT_MAX, EST_ERR_CHANNELS);
    BAD_CONFIG(counts[2], 0.0, EST_ERR_COUNTS);
    BAD_CONFIG(n_transmissions, 2, EST_ERR_TRANSMISSIONS); /* serial: exactly one */
    BAD_CONFIG(n_transmissions, -1, EST_ERR_TRANSMISSIONS);
    BAD_CONFIG(n_transmissions, INT_MAX, EST_ERR_TRANSMISSIONS);
    BAD_CONFIG(motor[0], 0, EST_ERR_MOTOR);
    BAD_CONFIG(motor[0], INT_MIN, EST_ERR_MOTOR);
    BAD_CONFIG(motor[0], INT_MAX, EST_ERR_MOTOR);
    BAD_CONFIG(B[0], 0.0, EST_ERR_B);
    BAD_CONFIG(D[0], NAN, EST_ERR_D);
    BAD_CONFIG(link, 1, EST_ERR_LINK);
    BAD_CONFIG(link, INT_MIN, EST_ERR_LINK);
    BAD_CONFIG(theta_c, 1, EST_ERR_THETA_C); /* the motor's channel */
    BAD_CONFIG(theta_c, INT_MAX, EST_ERR_THETA_C);
    BAD_CONFIG(theta_c, -1, EST_ERR_THETA_C);
    config(&c, 1);
    c.use_factor = 1; /* factor 1.0 of the defaults */
    CHECK(est_config_check(&c) == EST_OK);
    config(&c, 0);
    c.m = INT_MAX; /* unused when not serial, still range-checked */
    CHECK(est_config_check(&c) == EST_ERR_PARAMS);
    c.m = 0;
    CHECK(est_config_check(&c) == EST_ERR_M);
    c.m = 3, c.n_transmissions = 2, c.motor[1] = INT_MIN;
    CHECK(est_config_check(&c) == EST_ERR_MOTOR);
}

/* a few ordinary samples, then every adversarial reading: refused with the state kept, or taken finite */
static void exercise(const est_config *c) {
    CHECK(est_init(&st, c) == EST_OK);
    int nch = est_n_channels(&st), ntr = est_n_transmissions(&st);
    CHECK(nch == c->n_channels && ntr == c->n_transmissions && est_n_params(&st) >= 1);
    double z[EST_MAX_CHANNELS] = {0}, tau[EST_MAX_TRANSMISSIONS] = {0}, te[EST_MAX_TRANSMISSIONS] = {0};
    double out[1 + 5 * EST_MAX_TRANSMISSIONS + 2 * EST_MAX_CHANNELS];
    CHECK(est_output_size(&st) == 1 + 5 * ntr + 2 * nch);
    for (int k = 0; k < 50; k++) {
        double t = k * 1e-3;
        z[0] = 0.3 * sin(6.0 * t);
        for (int j = 1; j < nch; j++) z[j] = z[0] - 0.02 * j * cos(9.0 * t);
        for (int i = 0; i < ntr; i++) tau[i] = 0.4 * sin(5.0 * t + i), te[i] = 0.1 * i;
        CHECK(est_update_outputs(&st, z, tau, k % 2 ? te : NULL, out) == EST_OK);
        for (int i = 0; i < est_output_size(&st); i++) CHECK(isfinite(out[i]));
    }
    CHECK(isfinite(est_stiffness(&st)));
    double t4[4];
    CHECK(est_transmission(&st, 0, t4) == EST_OK && isfinite(t4[1]));
    CHECK(est_transmission(&st, -1, t4) == EST_ERR_TRANSMISSIONS && est_transmission(&st, ntr, t4) == EST_ERR_TRANSMISSIONS);
    CHECK(est_transmission(&st, INT_MAX, t4) == EST_ERR_TRANSMISSIONS);
    CHECK(isfinite(est_position(&st, 0)) && isnan(est_position(&st, -1)) && isnan(est_position(&st, INT_MAX)));
    CHECK(isfinite(est_velocity(&st, nch - 1)) && isnan(est_velocity(&st, nch)));
    CHECK(isfinite(est_residual(&st, 0)) && isnan(est_residual(&st, INT_MIN)));
    CHECK(est_parameters(&st, 0) != NULL && est_parameters(&st, -1) == NULL && est_parameters(&st, 2) == NULL);
    est_outputs(&st, out);
    /* adversarial samples */
    CHECK(est_update(NULL, z, tau, NULL) == EST_ERR_NULL);
    REFUSED(&st, EST_ERR_NULL, est_update(&st, NULL, tau, NULL));
    REFUSED(&st, EST_ERR_NULL, est_update(&st, z, NULL, NULL));
    for (int j = 0; j < nch; j++) {
        double zz[EST_MAX_CHANNELS];
        memcpy(zz, z, sizeof zz);
        zz[j] = NAN;
        REFUSED(&st, EST_ERR_Z, est_update(&st, zz, tau, NULL));
        zz[j] = -INFINITY;
        REFUSED(&st, EST_ERR_Z, est_update_outputs(&st, zz, tau, NULL, out));
        for (size_t h = 0; h < sizeof HUGE_VALUES / sizeof *HUGE_VALUES; h++) {
            zz[j] = HUGE_VALUES[h];
            memcpy(&st2, &st, sizeof st);
            int s = est_update(&st, zz, tau, NULL);
            CHECK(s == EST_OK || (s >= EST_ERR_NONFINITE_FILTER && s <= EST_ERR_NONFINITE_OUTPUT));
            if (s) CHECK(memcmp(&st2, &st, sizeof st) == 0);
            else CHECK(isfinite(est_stiffness(&st)));
            memcpy(&st, &st2, sizeof st); /* back to the ordinary state */
        }
    }
    double tt[EST_MAX_TRANSMISSIONS] = {0};
    tt[ntr - 1] = NAN;
    REFUSED(&st, EST_ERR_TAU, est_update(&st, z, tt, NULL));
    tt[ntr - 1] = 1e300;
    memcpy(&st2, &st, sizeof st);
    int s = est_update(&st, z, tt, NULL);
    CHECK(s == EST_OK || s == EST_ERR_NONFINITE_RESIDUAL || s == EST_ERR_NONFINITE_RLS || s == EST_ERR_NONFINITE_OUTPUT);
    memcpy(&st, &st2, sizeof st);
    te[0] = INFINITY;
    REFUSED(&st, EST_ERR_SENSOR, est_update(&st, z, tau, te));
    te[0] = 0.0;
    /* the packed buffer */
    double io[EST_IO_SIZE];
    for (int i = 0; i < EST_IO_SIZE; i++) io[i] = 0.0;
    for (int j = 0; j < nch; j++) io[EST_IO_Z + j] = z[j];
    CHECK(est_update_packed(&st, io) == EST_OK && isfinite(io[EST_IO_OUT]));
    CHECK(est_update_packed_sensor(&st, io) == EST_OK);
    io[EST_IO_TAU + EST_MAX_CHANNELS - 1] = NAN; /* an unused slot: still checked */
    REFUSED(&st, EST_ERR_TAU, est_update_packed(&st, io));
    io[EST_IO_TAU + EST_MAX_CHANNELS - 1] = 0.0;
    io[EST_IO_Z] = -1e40;
    memcpy(&st2, &st, sizeof st);
    s = est_update_packed(&st, io);
    CHECK(s != EST_OK ? memcmp(&st2, &st, sizeof st) == 0 : isfinite(io[EST_IO_OUT]));
    memcpy(&st, &st2, sizeof st);
    CHECK(est_update_packed(&st, NULL) == EST_ERR_NULL && est_update_packed_sensor(&st, NULL) == EST_ERR_NULL);
    /* the batch: stops at the bad sample, the rows before it written, the rest untouched */
    enum { N = 12 };
    double Z[N * EST_MAX_CHANNELS], TAU[N * EST_MAX_TRANSMISSIONS], TE[N * EST_MAX_TRANSMISSIONS];
    double stiff[N], trans[N * 4 * EST_MAX_TRANSMISSIONS], states[N * 2 * EST_MAX_CHANNELS], res[N * EST_MAX_TRANSMISSIONS];
    for (int k = 0; k < N; k++) {
        for (int j = 0; j < nch; j++) Z[k * nch + j] = z[j] + 1e-4 * k * j;
        for (int i = 0; i < ntr; i++) TAU[k * ntr + i] = tau[i], TE[k * ntr + i] = 0.05;
        stiff[k] = -7.0;
    }
    long done = -1;
    CHECK(est_run(&st, 4, Z, TAU, NULL, stiff, trans, states, res, &done) == EST_OK && done == 4);
    pair_equals_two_runs(N, Z, TAU, TE, 0);
    pair_equals_two_runs(N, Z, TAU, TE, 1); /* different states: run one after the other */
    TE[5 * ntr] = INFINITY;                 /* the sensor run alone fails at 5 */
    pair_equals_two_runs(N, Z, TAU, TE, 0);
    group_equals_pairs(3, N, Z, TAU, TE); /* every sensor run fails at 5, the residual runs go on */
    TE[5 * ntr] = 0.05;
    group_equals_pairs(3, N, Z, TAU, TE);
    group_equals_pairs(GROUP_ROWS, N, Z, TAU, TE);
    TAU[4 * ntr] = NAN; /* every row's torque is NaN at 4 */
    group_equals_pairs(3, N, Z, TAU, TE);
    TAU[4 * ntr] = tau[0];
    int ps[2];
    long pd[2];
    CHECK(est_run_pair(&st, &st2, 1, Z, TAU, TE, stiff, stiff, NULL, pd) == EST_ERR_NULL);
    CHECK(est_run_pair(&st, &st2, 1, Z, TAU, TE, stiff, stiff, ps, NULL) == EST_ERR_NULL);
    CHECK(est_run_pair(NULL, NULL, 1, Z, TAU, TE, stiff, stiff, ps, pd) == EST_ERR_NULL && ps[1] == EST_ERR_NULL);
    CHECK(est_run_pair(&st, &st2, -5, Z, TAU, TE, stiff, stiff, ps, pd) == EST_ERR_SAMPLES && ps[1] == EST_ERR_SAMPLES);
    CHECK(est_run_pair(&st, &st2, LONG_MAX, NULL, NULL, NULL, NULL, NULL, ps, pd) == EST_ERR_NULL);
    est_state *rows[2] = {&st, &st2};
    int gs[4];
    long gd[4];
    CHECK(est_run_group(rows, rows, 1, 1, Z, TAU, TE, stiff, NULL, gd) == EST_ERR_NULL);
    CHECK(est_run_group(NULL, NULL, 2, 1, Z, TAU, TE, stiff, gs, gd) == EST_ERR_NULL);
    CHECK(est_run_group(rows, rows, -1, 1, Z, TAU, TE, stiff, gs, gd) == EST_ERR_GROUP);
    CHECK(est_run_group(rows, rows, 0, 1, Z, TAU, TE, stiff, gs, gd) == EST_OK);
    CHECK(est_run_group(rows, rows + 1, 1, LONG_MAX, NULL, NULL, NULL, NULL, gs, gd) == EST_ERR_NULL);
    memcpy(&st2, &st, sizeof st);
    CHECK(est_run_pair(&st, &st, 3, Z, TAU, TE, stiff, stiff + 3, ps, pd) == EST_OK && pd[0] == 3 && pd[1] == 3);
    memcpy(&st, &st2, sizeof st);
    Z[7 * nch + nch - 1] = -1.7e308; /* the filter's velocity overflows on any channel */
    pair_equals_two_runs(N, Z, TAU, TE, 0);
    memcpy(&st2, &st, sizeof st);
    s = est_run(&st, N, Z, TAU, TE, stiff, NULL, NULL, NULL, &done);
    CHECK(s == EST_ERR_NONFINITE_FILTER && done == 7);
    CHECK(isfinite(stiff[6]) && stiff[7] == -7.0 && stiff[N - 1] == -7.0);
    Z[3 * nch] = NAN;
    CHECK(est_run(&st, N, Z, TAU, NULL, stiff, trans, states, res, &done) == EST_ERR_Z && done == 3);
    pair_equals_two_runs(N, Z, TAU, TE, 0);
    CHECK(est_run(&st, -5, Z, TAU, NULL, stiff, NULL, NULL, NULL, &done) == EST_ERR_SAMPLES && done == 0);
    CHECK(est_run(&st, LONG_MIN, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL) == EST_ERR_SAMPLES);
    CHECK(est_run(&st, 0, NULL, NULL, NULL, NULL, NULL, NULL, NULL, &done) == EST_OK && done == 0);
    CHECK(est_run(&st, LONG_MAX, NULL, TAU, NULL, stiff, NULL, NULL, NULL, &done) == EST_ERR_NULL);
    CHECK(est_run(NULL, 1, Z, TAU, NULL, stiff, NULL, NULL, NULL, &done) == EST_ERR_NULL);
    est_reset(&st);
    CHECK(est_update(&st, z, tau, NULL) == EST_OK && isfinite(est_stiffness(&st)));
}

int main(void) {
    for (int code = -3; code < 45; code++) CHECK(est_strerror(code) != NULL && est_strerror(code)[0] != '\0');
    for (int which = -2; which < 10; which++) CHECK(est_sizeof(which) == -1 || est_sizeof(which) > 0);
    CHECK(est_sizeof(0) == (long)sizeof(est_state));
    building_blocks();
    configs();
    est_config c;
    config(&c, 0); /* two transmissions, odd polynomial */
    exercise(&c);
    config(&c, 1); /* serial: the separable basis */
    exercise(&c);
    config(&c, 0); /* minimal: one link and one motor, n = 1 */
    c.n = 1, c.n_channels = 2, c.n_transmissions = 1;
    exercise(&c);
    config(&c, 1); /* minimal serial: n = m = 1 */
    c.n = c.m = 1;
    exercise(&c);
    config(&c, 0); /* maximal: every channel, n = EST_MAX_PARAMS, a constant factor */
    c.n = EST_MAX_PARAMS, c.n_channels = EST_MAX_CHANNELS, c.counts[3] = 1.0, c.use_factor = 1, c.factor = 0.5;
    exercise(&c);
    config(&c, 1); /* maximal serial: n m = EST_MAX_PARAMS, the zero-order hold */
    c.n = 8, c.m = 4, c.hold = 1, c.n_channels = EST_MAX_CHANNELS, c.counts[3] = 100.0;
    exercise(&c);
    if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
    else printf("estimator driver: all checks passed\n");
    return failures != 0;
}
