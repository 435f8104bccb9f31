/* Real-time stiffness estimator of chapter 9 (the two-stage scheme of runtime/stiffness_estimation.py):
 * a modified kinematic Kalman filter per encoder (9.6)-(9.8), a first-order flexibility-torque residual
 * per transmission (9.3), and an enhanced RLS (9.11), (9.26)-(9.28) fitting an odd polynomial in the
 * deflection phi_i = q - theta_i (9.14) or, for a serial VSA, the separable basis in (theta_c, phi)
 * (9.21)-(9.23). The second-order residual (9.4) is provided as a building block.
 *
 * Standalone C99, libm only, no dynamic memory: every size is bounded at compile time (below), so an
 * est_state can live in static storage or on the stack of a control task. Not thread safe per state
 * object; any number of states may be used concurrently. Do not compile with -ffast-math: the input
 * checks rely on isfinite().
 *
 * Typical use:
 *     est_config cfg;  est_state st;
 *     est_config_default(&cfg);            // the VSA-II values of Sect. 9.6
 *     cfg.n_channels = 3; cfg.counts[0] = cfg.counts[1] = cfg.counts[2] = 4096;
 *     cfg.n_transmissions = 2;
 *     cfg.motor[0] = 1; cfg.B[0] = 0.0073; cfg.D[0] = 0.0;
 *     cfg.motor[1] = 2; cfg.B[1] = 0.0073; cfg.D[1] = 0.0;
 *     int code = est_init(&st, &cfg);
 *     if (code) fprintf(stderr, "estimator: %s\n", est_strerror(code));
 *     every period: if (est_update(&st, z, tau, NULL) == EST_OK) sigma = est_stiffness(&st);
 *
 * Reliability: every size and index of a config is range-checked (without int overflow) before anything is
 * written; every update is all or nothing: its inputs are checked, its results are computed into temporaries,
 * and the state is committed only if all of them are finite (EST_ERR_NONFINITE_* names the block otherwise),
 * so one absurd reading (theta1 = -1e40) is refused instead of turning every later estimate into NaN.
 *
 * Conventions: channel 0 is the link position q; z holds one encoder position per channel [rad];
 * tau holds one motor torque per transmission, in transmission order [N m]; tau_e_sensor (or NULL)
 * one torque-sensor reading per transmission. With tau_e_sensor == NULL the RLS is fed the residual
 * (RESIDUAL mode), otherwise the sensor readings (SENSOR mode).
 */
#ifndef COMPLIANT_ESTIMATOR_H
#define COMPLIANT_ESTIMATOR_H

#ifdef __cplusplus
extern "C" {
#endif

#define EST_MAX_CHANNELS 4      /* encoder channels (link + motors) */
#define EST_MAX_TRANSMISSIONS 2 /* transmissions, each with a residual and (non-serial) an RLS */
#define EST_MAX_PARAMS 32       /* parameters of one RLS: n (odd polynomial) or n m (separable) */
#define EST_MAX_GROUP 64        /* rows of one shared pass of est_run_group (more go in further passes) */

/* status codes: 0 is success; est_strerror() gives the message with the valid range */
enum {
    EST_OK = 0,
    /* update / run, 1 .. 3 a non-finite input, 4 .. 8 finite inputs whose result is not finite (an absurd
     * reading such as 1e40 rad): the update is refused and nothing of the state is modified */
    EST_ERR_Z = 1,                  /* non-finite encoder reading (or deflection, regressor of est_rls_update) */
    EST_ERR_TAU = 2,                /* non-finite motor torque */
    EST_ERR_SENSOR = 3,             /* non-finite torque-sensor reading (or RLS measurement y) */
    EST_ERR_NONFINITE_FILTER = 4,   /* kinematic Kalman filter (9.6)-(9.8): position, velocity or covariance */
    EST_ERR_NONFINITE_RESIDUAL = 5, /* residual (9.3) or (9.4) */
    EST_ERR_NONFINITE_REGRESSOR = 6, /* regressor: a power of phi or theta_c (9.14), (9.23) */
    EST_ERR_NONFINITE_RLS = 7,      /* RLS (9.11), (9.26)-(9.28): a parameter, the covariance or the factor */
    EST_ERR_NONFINITE_OUTPUT = 8,   /* tau_e, the stiffness or a derivative (9.15)-(9.16), (9.22), (9.24) */
    EST_ERR_NONFINITE = EST_ERR_NONFINITE_FILTER, /* the former name of 4 */
    /* configuration (init) */
    EST_ERR_PERIOD = 10,
    EST_ERR_K_I,
    EST_ERR_N,
    EST_ERR_M,
    EST_ERR_PARAMS, /* n (or n m) > EST_MAX_PARAMS */
    EST_ERR_P0,
    EST_ERR_C,
    EST_ERR_FACTOR,
    EST_ERR_V_A,
    EST_ERR_V_MAX,
    EST_ERR_V_MIN,
    EST_ERR_V_ORDER, /* V_min > V_max */
    EST_ERR_ALPHA,
    EST_ERR_CHANNELS,
    EST_ERR_COUNTS,
    EST_ERR_TRANSMISSIONS,
    EST_ERR_MOTOR,
    EST_ERR_B,
    EST_ERR_D,
    EST_ERR_LINK,
    EST_ERR_THETA_C,
    EST_ERR_K_1,
    EST_ERR_K_2,
    EST_ERR_NULL,   /* a NULL pointer where an object or array is required */
    EST_ERR_SAMPLES, /* est_run: N < 0 */
    EST_ERR_GROUP    /* est_run_group: m < 0 */
};

const char *est_strerror(int status);

/* ------------------------------------------------------------------------------ building blocks */

/* One encoder channel of the modified kinematic Kalman filter (9.6)-(9.8): xi = (x, dx),
 * xi(k) = [[1, T], [0, 1]] xi(k-1) + mu, Q = V_a G G^T with G = (T^2/2, T), and the measurement variance
 * R = (V_max - V_min) / (1 + exp((|dx|/w_s - 1) alpha)) + V_min at the predicted speed, w_s = (2 pi/N)/T. */
typedef struct {
    double T, w_s, V_max, V_min, alpha, q11, q12, q22; /* parameters */
    double s_sat; /* from this exponent of (9.8) on, R rounds to V_min (exp skipped, same bits) */
    double x, v, p11, p12, p22;                        /* estimate and covariance */
} est_mkkf;

int est_mkkf_init(est_mkkf *f, double period, double counts_per_rev, double V_a, double V_max, double V_min,
                  double alpha);
void est_mkkf_reset(est_mkkf *f, double position, double velocity); /* P = diag(V_max, V_max/T^2) */
double est_mkkf_variance(const est_mkkf *f, double speed);          /* R of (9.8) */
/* one reading z; writes the filtered position and velocity (either pointer may be NULL). On EST_ERR_Z or
 * EST_ERR_NONFINITE_FILTER the filter and the outputs are left as they were (so for every update below). */
int est_mkkf_update(est_mkkf *f, double z, double *position, double *velocity);

/* First-order residual (9.3) on one motor, B theta'' + D theta' - tau_e = tau, r_e' = K_I (tau_e - r_e):
 * Tustin on K_I s / (s + K_I) of B dtheta + D theta - int tau; the integral by the trapezoid of the
 * previous and the current tau, or with hold != 0 of the tau passed now taken as held since the last
 * sample (exact under a zero-order hold). Starts at r_e = 0. */
typedef struct {
    double B, D, K_I, T, a, b;
    int hold, started;
    double integral, tau_prev, r_prev, value;
} est_residual1;

int est_residual1_init(est_residual1 *r, double B, double D, double K_I, double period, int hold);
void est_residual1_reset(est_residual1 *r);
int est_residual1_update(est_residual1 *r, double tau, double theta, double dtheta, double *value);

/* Second-order residual (9.4)-(9.5) from motor positions only: r = K_1/(s^2 + K_2 s + K_1)
 * [(B s^2 + D s) theta - tau], Tustin; starts at 0 with the motor at rest at its first position. */
typedef struct {
    double den[2], num_theta[3], num_tau[3];
    int started;
    double theta_h[2], tau_h[2], r_h[2], value;
} est_residual2;

int est_residual2_init(est_residual2 *r, double B, double D, double K_1, double K_2, double period);
void est_residual2_reset(est_residual2 *r);
int est_residual2_update(est_residual2 *r, double tau, double theta, double *value);

/* RLS (9.11) with the stability factor (9.26)-(9.28): a(k) = (c + c rho)/(1 + c rho), rho = F' P F;
 * c = 1 is plain RLS; use_factor != 0 fixes a(k) = factor (Fig. 9.10). P(0) = P0 I or a matrix. */
typedef struct {
    int n, use_factor;
    double c, factor, a;
    double alpha[EST_MAX_PARAMS];
    double P[EST_MAX_PARAMS * EST_MAX_PARAMS];  /* row-major n x n in the first n*n entries */
    double P0[EST_MAX_PARAMS * EST_MAX_PARAMS]; /* the initial P, for reset */
} est_rls;

int est_rls_init(est_rls *r, int n, double P0, double c, int use_factor, double factor);
/* P0: row-major n x n, symmetric (to 1e-9 relative) and positive definite (Cholesky) */
int est_rls_init_matrix(est_rls *r, int n, const double *P0, double c, int use_factor, double factor);
void est_rls_reset(est_rls *r);
/* F: n regressor entries; y: measurement. EST_ERR_Z (F), EST_ERR_SENSOR (y) or EST_ERR_NONFINITE_RLS (a
 * non-finite new alpha, P or a(k), e.g. F = 1e200) with alpha, P and a left exactly as they were. */
int est_rls_update(est_rls *r, const double *F, double y);

/* Bases. Odd polynomial (9.14): F = (phi, phi^3, ..., phi^(2n-1)); separable (9.23): F[i n + j] =
 * theta_c^i phi^(2j+1), i < m, j < n. derivatives -> out = (tau_e, sigma, dsigma/dphi, d2sigma/dphi2)
 * (9.15)-(9.16), (9.22), (9.24), (9.35)-(9.38). Powers are repeated products, phi^k = phi^(k-1) phi.
 * 0, or EST_ERR_N / EST_ERR_M / EST_ERR_PARAMS (n, n m <= EST_MAX_PARAMS) / EST_ERR_NULL, EST_ERR_Z (phi or
 * theta_c not finite), EST_ERR_NONFINITE_REGRESSOR / EST_ERR_NONFINITE_OUTPUT (a result overflows); on any
 * failure F / out is left untouched. */
int est_odd_regressor(int n, double phi, double *F);
int est_odd_derivatives(int n, const double *alpha, double phi, double out[4]);
int est_separable_regressor(int n, int m, double theta_c, double phi, double *F);
int est_separable_derivatives(int n, int m, const double *eta, double theta_c, double phi, double out[4]);

/* ------------------------------------------------------------------------------ the estimator */

typedef struct {
    double period;      /* T > 0 [s] */
    double K_I;         /* residual gain > 0 [1/s] */
    int n;              /* odd powers phi, ..., phi^(2n-1); 1 <= n <= EST_MAX_PARAMS */
    int m;              /* serial: powers 1, theta_c, ..., theta_c^(m-1); 1 <= m, n m <= EST_MAX_PARAMS (checked
                           without overflow; also 1 .. EST_MAX_PARAMS when not serial, where it is unused) */
    double P0;          /* P(0) = P0 I, P0 > 0 */
    double c;           /* stability constant in (0, 1] (9.28) */
    int use_factor;     /* nonzero: constant stability factor `factor` in (0, 1] instead of (9.28) */
    double factor;
    double V_a, V_max, V_min, alpha; /* MKKF (9.6)-(9.8): > 0, V_min <= V_max */
    int hold;                        /* residual integral: 0 trapezoid (9.3), 1 zero-order hold */
    int n_channels;                  /* 2 .. EST_MAX_CHANNELS encoders; channel `link` is q */
    double counts[EST_MAX_CHANNELS]; /* counts per revolution of each encoder, >= 1 */
    int n_transmissions;             /* 1 .. EST_MAX_TRANSMISSIONS (serial: exactly 1) */
    int motor[EST_MAX_TRANSMISSIONS]; /* channel of the motor of transmission i: phi_i = q - theta_i */
    double B[EST_MAX_TRANSMISSIONS];  /* motor inertia > 0 [kg m^2] */
    double D[EST_MAX_TRANSMISSIONS];  /* motor damping >= 0 [N m s] */
    int link;                         /* channel of q: must be 0 */
    int serial;                       /* nonzero: serial VSA, separable basis in (theta_c, phi) */
    int theta_c;                      /* serial: channel of theta_c */
} est_config;

typedef struct {
    est_config cfg;
    int n_rls, size, started; /* size: parameters per RLS */
    est_mkkf kf[EST_MAX_CHANNELS];
    est_residual1 res[EST_MAX_TRANSMISSIONS];
    est_rls rls[EST_MAX_TRANSMISSIONS];
    double pos[EST_MAX_CHANNELS], vel[EST_MAX_CHANNELS], residual[EST_MAX_TRANSMISSIONS];
    /* pow(phi_i, e), e < 2n, and pow(theta_c, i), i < m, at the current positions (shared by the
     * regressor of the update and the derivatives of the getters) */
    double pw[EST_MAX_TRANSMISSIONS][2 * EST_MAX_PARAMS];
    double lc[EST_MAX_PARAMS];
    /* (tau_e, sigma, dsigma, d2sigma) per transmission and their sigma sum at the current estimate: computed
     * (and checked finite) by est_update, read by the getters */
    double trans[EST_MAX_TRANSMISSIONS][4];
    double sigma;
} est_state;

/* the VSA-II values of Sect. 9.6 (T = 1 ms, K_I = 300, n = 4, m = 3, P0 = 1e6, c = 1e-5, V_a = 10,
 * V_max = 1e-5, V_min = 1e-7, alpha = 6), no channels or transmissions yet */
void est_config_default(est_config *cfg);
int est_config_check(const est_config *cfg);
int est_init(est_state *st, const est_config *cfg); /* checks cfg, then reset */
/* the residuals and RLS restart; the filters restart at the next reading (x = z, dx = 0) */
void est_reset(est_state *st);
/* one sample; 0 or EST_ERR_* with the state left exactly as it was: every input is checked first, then the
 * new filter, residual, regressor, RLS and outputs are computed into temporaries and committed only if every
 * one is finite (EST_ERR_NONFINITE_*), so after EST_OK every getter below is finite. Uses about 4 kB of stack. */
int est_update(est_state *st, const double *z, const double *tau, const double *tau_e_sensor);

/* getters, from the current estimate */
int est_n_channels(const est_state *st);
int est_n_transmissions(const est_state *st); /* rows of est_transmission: serial 1 */
int est_n_params(const est_state *st);        /* parameters of one RLS */
double est_stiffness(const est_state *st);    /* sum over transmissions of sigma */
/* (tau_e, sigma, dsigma/dphi, d2sigma/dphi2) of transmission i at its current deflection */
int est_transmission(const est_state *st, int i, double out[4]);
double est_position(const est_state *st, int channel);
double est_velocity(const est_state *st, int channel);
double est_residual(const est_state *st, int transmission);
const double *est_parameters(const est_state *st, int rls); /* NULL for an invalid index */

/* Everything at once: out[0] stiffness, out[1 + 4 i + k] transmission i quantity k, then the n_channels
 * positions, the n_channels velocities, the n_transmissions residuals (est_output_size() doubles). */
int est_output_size(const est_state *st);
void est_outputs(const est_state *st, double *out);
/* est_update then est_outputs (out may be NULL); on failure out is left untouched */
int est_update_outputs(est_state *st, const double *z, const double *tau, const double *tau_e_sensor,
                       double *out);

/* The same with every array in one buffer, for bindings (one pointer per call, see runtime/c_estimator.py):
 * io[EST_IO_Z + j] the reading of channel j, io[EST_IO_TAU + i] the torque of transmission i,
 * io[EST_IO_SENSOR + i] its torque-sensor reading (est_update_packed_sensor only); after a successful
 * update io[EST_IO_OUT ...] holds est_outputs(). io: EST_IO_SIZE doubles. All EST_MAX_CHANNELS tau slots
 * must be finite (a binding copies every model torque there, as the Python estimator checks them all). */
#define EST_IO_Z 0
#define EST_IO_TAU EST_MAX_CHANNELS
#define EST_IO_SENSOR (2 * EST_MAX_CHANNELS)
#define EST_IO_OUT (2 * EST_MAX_CHANNELS + EST_MAX_TRANSMISSIONS)
#define EST_IO_SIZE (EST_IO_OUT + 1 + 5 * EST_MAX_TRANSMISSIONS + 2 * EST_MAX_CHANNELS)
int est_update_packed(est_state *st, double *io);
int est_update_packed_sensor(est_state *st, double *io);

/* N samples in one call. Z: N x n_channels, TAU: N x n_transmissions, TAU_E: N x n_transmissions or NULL
 * (row-major). Per sample k: stiffness[k]; where not NULL, trans[k][n_tr][4], states[k][2 n_channels]
 * (positions then velocities) and residuals[k][n_tr]. Stops at the first failing sample (a non-finite input
 * or result, as est_update): returns its status, *done = its index = the number of samples processed, the
 * rows before it written, its row and later ones untouched, the state as after sample *done - 1. N < 0:
 * EST_ERR_SAMPLES. */
int est_run(est_state *st, long N, const double *Z, const double *TAU, const double *TAU_E, double *stiffness,
            double *trans, double *states, double *residuals, long *done);

/* est_run(res, N, Z, TAU, NULL, stiffness_res, ...) and est_run(sen, N, Z, TAU, TAU_E, stiffness_sen, ...)
 * (RESIDUAL and SENSOR mode over one record) in one pass, with the same results, statuses (status[0], [1])
 * and done counts (done[0], [1]) as those two calls: where the two estimators have the same channels,
 * transmissions and basis and bitwise the same filter and residual states (as two estimators of one
 * configuration after the same readings), the filters, residuals and regressors (9.3), (9.6)-(9.8),
 * (9.14)/(9.23) are computed once per sample for both, up to the first sample where either fails, from where
 * (and otherwise from the start) the two runs go on one after the other. Returns status[0], else status[1]. */
int est_run_pair(est_state *res, est_state *sen, long N, const double *Z, const double *TAU, const double *TAU_E,
                 double *stiffness_res, double *stiffness_sen, int status[2], long done[2]);

/* m rows of est_run_pair over one encoder record Z (N x n_channels), row r with its own torques TAU + r N ntr
 * and torque-sensor readings TAU_E + r N ntr (ntr = n_transmissions): stiffness + 2 N r (RESIDUAL) and
 * + 2 N r + N (SENSOR), status[2 r + mode], done[2 r + mode], the same as m est_run_pair calls. Where the 2 m
 * estimators are distinct, each pair shares its front as est_run_pair needs, and all have bitwise the same
 * filters and RLS covariances (rows of one configuration and encoder record that differ in their torques and
 * noise), the filters, regressors and RLS gains, functions of Z alone, are computed once per sample for all
 * rows, up to the first failure, from where (and otherwise from the start) each row goes on by est_run_pair.
 * m >= 0 (else EST_ERR_GROUP, nothing written), in passes of EST_MAX_GROUP rows. Returns the first non-zero
 * row status, else 0. */
int est_run_group(est_state *const *res, est_state *const *sen, int m, long N, const double *Z, const double *TAU,
                  const double *TAU_E, double *stiffness, int *status, long *done);

/* sizeof of the structs, for bindings that allocate them as opaque buffers */
long est_sizeof(int which); /* 0 est_state, 1 est_config, 2 est_mkkf, 3 est_residual1, 4 est_residual2,
                               5 est_rls, 6 EST_IO_OUT, 7 EST_IO_SIZE (doubles) */

#ifdef __cplusplus
}
#endif

#endif
