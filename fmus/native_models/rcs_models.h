/*
 * The math of the five robocosim models in C, with the operation order of the Python reference
 * (plant/, controller/) so that results agree to rounding. No global mutable state: every
 * function works on the structs it is given. Compiled with -ffp-contract=off (no fused
 * multiply-add), as Python evaluates every product and sum on its own.
 */
#ifndef RCS_MODELS_H
#define RCS_MODELS_H

#include <stddef.h>

/* ---- grid RBF (controller/rbf.py): 3 inputs, n centres per input, n^3 nodes ---- */
typedef struct {
    int n;             /* centres per input */
    size_t nodes;      /* n^3 */
    double nh[3];      /* -0.5 / width^2 per input */
} rcs_rbf;

/* centres: 3*n doubles (input d, centre a at d*n + a). Returns 0, or -1 for bad arguments. */
int rcs_rbf_setup(rcs_rbf* net, double* centres, int n, const double ranges[3],
                  double width_factor);
/* xi (nodes doubles) for input x[3]; g is scratch of 3*n doubles. Node a0 + n a1 + n^2 a2. */
void rcs_rbf_regressors(const rcs_rbf* net, const double* centres, const double x[3], double* g,
                        double* xi);
double rcs_dot(const double* a, const double* b, size_t n);

/* ---- plant (plant/dynamics.py, plant/integrator.py) ---- */
typedef struct {
    double l1, l2, l3, m2, m3, m4, a1, a2, a3, g0;
    int printed_coriolis;
    /* make_state_derivative constants */
    double gk2, gk3, gk23, m2l1l1, m22c, m4l2l3, m4l3l3;
    /* make_lumped_term constants */
    double m3l2l2, l2l2_l3l3, two_l2l3, l2l3, l3l3, m33, ng0, ga, gb, gc;
} rcs_plant_consts;

/* lengths, masses, friction: 3 each; gravity_physical/coriolis_consistent: 0 = "printed". */
void rcs_plant_setup(rcs_plant_consts* k, const double lengths[3], const double masses[3],
                     double g0, const double friction[3], int gravity_physical,
                     int coriolis_consistent);
int rcs_substep_count(double h, double max_step);
void rcs_plant_step(const rcs_plant_consts* k, double x[6], double h, double max_step,
                    const double tau[3], const double tau_d[3]);
void rcs_plant_lumped(const rcs_plant_consts* k, const double x[6], const double tau[3],
                      const double tau_d[3], const double mbar[3], double v[3]);

/* ---- sine source (controller/signals.py) ---- */
typedef struct {
    double w[3], phase[3], offset[3], a[3], b[3], c[3];
} rcs_sine;

void rcs_sine_setup(rcs_sine* s, const double amplitude[3], const double frequency[3],
                    const double phase[3], const double offset[3]);
void rcs_sine_eval(const rcs_sine* s, double t, double y[3], double dy[3], double ddy[3]);

/* ---- PID (controller/pid.py) ---- */
typedef struct {
    double kp[3], ki[3], kd[3];
    double integral[3];
    double e[3]; /* cache of the last compute */
} rcs_pid;

void rcs_pid_compute(rcs_pid* c, const double q[3], const double dq[3], const double qd[3],
                     const double dqd[3], double tau[3]);
void rcs_pid_advance(rcs_pid* c, double h);

/* ---- LND (controller/lnd.py) ---- */
typedef struct {
    double mbar[3], kc0[3], kc1[3], kc2[3], gamma[3], mu[3];
    rcs_rbf net;
    double lowpass_gain; /* torque_lowpass c > 0: 1 - exp(-1/c); 0: off */
    /* state */
    double theta[3];
    double tau_out[3]; /* the torque applied over the last sample (the low-pass's state) */
    /* cache of the last compute and diagnostics: tau is the law's, applied the output */
    double z[3], dr[3], phi[3], tau[3], applied[3], nn[3];
} rcs_lnd;

/* arrays (sizes from net): centres 3n, g 3n, weights 3*nodes, psi 3*nodes */
typedef struct {
    double* centres;
    double* g;
    double* weights;
    double* psi;
} rcs_lnd_arrays;

void rcs_lnd_compute(rcs_lnd* c, const rcs_lnd_arrays* a, const double q[3], const double dq[3],
                     const double qd[3], const double dqd[3], const double ddqd[3],
                     double tau[3]);
void rcs_lnd_advance(rcs_lnd* c, const rcs_lnd_arrays* a, double h);

/* ---- NDLC (controller/ndlc.py) ---- */
typedef struct {
    double mbar[3], k0[3], k1[3], p[3], k2[3], k3[3], eta1[3], eta2[3], eps[3], beta[3],
        alpha[3], q_min[3], q_max[3];
    double tau_c_filter, sgn_width;
    /* relay_layer > 0: the boundary layer of sgn(s) follows the last sample's length h,
     * width = relay_layer h relay_rate; relay_rate = k3 (1 + beta |xi|^2_max) */
    double relay_layer, relay_rate[3];
    int implicit_leakage;
    int interpolated;    /* adaptation_update = "interpolated" */
    double lowpass_gain; /* torque_lowpass c > 0: 1 - exp(-1/c); 0: off */
    double bk3[3];
    rcs_rbf net;
    /* state */
    double delta_hat[3], tau_c_prev[3];
    double gain_h, gain;
    double width[3]; /* the boundary layer of sgn(s) per joint; 0 = sgn */
    double tau_out[3]; /* the torque applied over the last sample (the low-pass's state) */
    /* interpolated: the last sample's s and h (its xi in xi_prev), whose update of (21),
     * (22) waits for s(t_k+1); pending is 0 before the first sample */
    int pending;
    double s_prev[3], h_prev;
    /* cache of the last compute and diagnostics; updated: w_new and dh_new hold the
     * interpolated update that the compute used (committed by the advance) */
    int updated;
    double s[3], sg[3], sigma[3], tau_c[3], v_hat[3], dh_used[3], limit_active[3];
    double dh_new[3], tau_applied[3];
} rcs_ndlc;

/* xi_prev and w_new (3*nodes each) only with adaptation_update = "interpolated", else NULL */
typedef struct {
    double* centres;
    double* g;
    double* weights;
    double* xi;
    double* xi_prev;
    double* w_new;
} rcs_ndlc_arrays;

void rcs_ndlc_compute(rcs_ndlc* c, const rcs_ndlc_arrays* a, const double q[3],
                      const double dq[3], const double qd[3], const double dqd[3],
                      const double ddqd[3], double tau[3]);
void rcs_ndlc_advance(rcs_ndlc* c, const rcs_ndlc_arrays* a, double h);

#endif
