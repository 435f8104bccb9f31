/* A 1 kHz real-time loop around the generated VSA-II controller (generated/vsa2/vsa2.h).
 *
 * Each period k (t = k T, T = 1 ms): read the state, evaluate the reference (6.16), form the new input
 * v by the linear law (6.15) on the linearizing coordinates z(x), call the feedback linearization
 * u = A(x)^-1 (v - b(x)) (6.9), and hold u over the period. Here the plant is simulated by the generated
 * RK4 step (4 substeps per period); on a robot, replace plant_step() by the encoder read and the
 * torque write of your drive, and time the loop with your RTOS.
 *
 * Build and run (from the repository root):
 *   cc -O2 -std=c99 -I generated/vsa2 examples/realtime_loop.c generated/vsa2/vsa2.c -lm -o realtime_loop
 *   ./realtime_loop
 * Output: the parameters, x0, a sample line every 100 ms (t, x, sigma, the 8 reference entries) and the
 * maximum tracking errors. Exit status 0, or the nonzero status of the generated function that failed.
 * No allocation, no state besides x: every generated function is reentrant.
 */
#include <math.h>
#include <stdio.h>

#include "vsa2.h"

/* Nominal parameters, in the order of the header (the PARAMS of generated/vsa2, SI units). */
static const char *const PARAM_NAMES[VSA2_NP] = {"R_over_L", "k", "M", "B", "D_theta", "D_q", "m", "d", "g0"};
static const double P[VSA2_NP] = {1.75, 0.5, 0.1, 0.0073, 0.0, 0.1, 0.2, 0.1, 9.81};

#define PERIOD 1e-3   /* [s] control period */
#define SUBSTEPS 4.0  /* RK4 substeps of the simulated plant per period */
#define DURATION 5.0  /* [s] */
#define PI 3.14159265358979323846

/* Gains of (6.15) for the poles (-1, -1, -10, -10) on q and (-10, -10) on sigma:
 * (s + 1)^2 (s + 10)^2 = s^4 + 22 s^3 + 141 s^2 + 220 s + 100, (s + 10)^2 = s^2 + 20 s + 100. */
static const double KQ[4] = {100.0, 220.0, 141.0, 22.0}; /* k_q0 .. k_q3 */
static const double KS[2] = {100.0, 20.0};                /* k_sigma0, k_sigma1 */

/* Reference (6.16): q_d = (pi/2) s with s = 1 / (1 + exp(10 - 4 t)); sigma_d = 3.5 / (1 + 0.5 dq_d).
 * ref = (q_d, dq_d, ddq_d, dddq_d, ddddq_d, sigma_d, dsigma_d, ddsigma_d); with ds/dt = b s (1 - s),
 * every derivative of s is a polynomial in s. */
static void reference(double t, double ref[8]) {
    const double a = 10.0, b = 4.0, amp = PI / 2, s_init = 3.5, c = 0.5;
    const double s = 1.0 / (1.0 + exp(a - b * t)), w = s * (1.0 - s);
    ref[0] = amp * s;
    ref[1] = amp * b * w;
    ref[2] = amp * b * b * w * (1.0 - 2.0 * s);
    ref[3] = amp * b * b * b * w * (1.0 - 6.0 * s + 6.0 * s * s);
    ref[4] = amp * b * b * b * b * w * (1.0 - 2.0 * s) * (1.0 - 12.0 * s + 12.0 * s * s);
    const double den = 1.0 + c * ref[1];
    ref[5] = s_init / den;
    ref[6] = -s_init * c * ref[2] / (den * den);
    ref[7] = s_init * c * (2.0 * c * ref[2] * ref[2] / (den * den * den) - ref[3] / (den * den));
}

/* Rest at q = 0 with the symmetric pre-load theta1 = -pre, theta2 = pre that gives stiffness sigma:
 * bisection on the generated stiffness, which grows with the pre-load up to the four-bar stop (4.1). */
static int preloaded_rest(double sigma, double x[VSA2_NX]) {
    double lo = 1e-3, hi = 2.0 * asin(1.0 / P[0]) - 1e-3, s;
    for (int i = 0; i < 200 && hi - lo > 1e-15; ++i) {
        const double mid = 0.5 * (lo + hi);
        const double xm[VSA2_NX] = {0.0, -mid, mid, 0.0, 0.0, 0.0};
        const int st = vsa2_stiffness(xm, P, &s);
        if (st) return st;
        if (s < sigma) lo = mid; else hi = mid;
    }
    const double pre = 0.5 * (lo + hi);
    const double x0[VSA2_NX] = {0.0, -pre, pre, 0.0, 0.0, 0.0};
    for (int i = 0; i < VSA2_NX; ++i) x[i] = x0[i];
    return 0;
}

/* The simulated plant: one period of the generated RK4 with u held and no external torque. */
static int plant_step(double x[VSA2_NX], const double u[VSA2_NU]) {
    const double step[2] = {PERIOD / SUBSTEPS, SUBSTEPS}, tau_ext = 0.0;
    double next[VSA2_NX];
    const int st = vsa2_rk4(x, u, step, &tau_ext, P, next);
    for (int i = 0; i < VSA2_NX; ++i) x[i] = next[i];
    return st;
}

static void print_sample(double t, const double x[VSA2_NX], double sigma, const double ref[8]) {
    printf("sample %.3f", t);
    for (int i = 0; i < VSA2_NX; ++i) printf(" %.17g", x[i]);
    printf(" %.17g", sigma);
    for (int i = 0; i < 8; ++i) printf(" %.17g", ref[i]);
    printf("\n");
}

int main(void) {
    double x[VSA2_NX], ref[8], z[VSA2_NX], v[VSA2_NU], u[VSA2_NU];
    double err_q = 0.0, err_sigma = 0.0;
    const long n = (long)(DURATION / PERIOD + 0.5);
    int st;

    for (int i = 0; i < VSA2_NP; ++i) printf("param %s %.17g\n", PARAM_NAMES[i], P[i]);
    reference(0.0, ref);
    if ((st = preloaded_rest(ref[5], x))) {
        fprintf(stderr, "stiffness failed with status %d\n", st);
        return st;
    }
    printf("x0");
    for (int i = 0; i < VSA2_NX; ++i) printf(" %.17g", x[i]);
    printf("\n");

    for (long k = 0; k <= n; ++k) {
        const double t = (double)k * PERIOD;
        reference(t, ref);
        /* z = (q, dq, ddq, dddq, sigma, dsigma) (6.1) */
        if ((st = vsa2_linearizing_coordinates(x, P, z))) {
            fprintf(stderr, "t = %.3f: linearizing_coordinates failed with status %d\n", t, st);
            return st;
        }
        if (fabs(z[0] - ref[0]) > err_q) err_q = fabs(z[0] - ref[0]);
        if (fabs(z[4] - ref[5]) > err_sigma) err_sigma = fabs(z[4] - ref[5]);
        if (k % 100 == 0) print_sample(t, x, z[4], ref);
        if (k == n) break;
        /* (6.15) */
        v[0] = ref[4] + KQ[3] * (ref[3] - z[3]) + KQ[2] * (ref[2] - z[2]) + KQ[1] * (ref[1] - z[1])
               + KQ[0] * (ref[0] - z[0]);
        v[1] = ref[7] + KS[1] * (ref[6] - z[5]) + KS[0] * (ref[5] - z[4]);
        /* (6.9): status 1 = A(x) singular; then hold a safe torque or stop the drive */
        if ((st = vsa2_fbl(x, v, P, u))) {
            fprintf(stderr, "t = %.3f: fbl failed with status %d\n", t, st);
            return st;
        }
        if ((st = plant_step(x, u))) {
            fprintf(stderr, "t = %.3f: rk4 failed with status %d\n", t, st);
            return st;
        }
    }
    printf("periods %ld\n", n);
    printf("max_error_q %.6e\n", err_q);
    printf("max_error_sigma %.6e\n", err_sigma);
    return 0;
}
