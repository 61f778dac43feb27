/*
 * NdlcController: the paper's constrained neural-disturbance learning controller, eqs
 * (5)-(22) (controller/ndlc.py, with every discretization option of NdlcParams: tau_c_filter,
 * sgn_width, leakage, adaptation_update, torque_lowpass, relay_layer). tau and the diagnostics are direct
 * feedthrough of the inputs; doStep advances the weights (22), delta_hat (21), the network's
 * tau_c input and the torque low-pass with the values of the compute at t_k. With
 * adaptation_update = "interpolated" the update of (21), (22) over a sample needs s at its
 * end: the compute at t_k+1 evaluates it (into w_new, dh_new, the state unchanged, so that a
 * compute can be repeated) and the next doStep commits it.
 */
#include <math.h>
#include <string.h>

#include "rcs_models.h"

#define INSIDE (1.0 - 1e-9)

/* controller/constraint.py transform, transform_rate */
static double transform(double e, double e_lo, double e_hi)
{
    double b = e < 0.0 ? e_lo : e_hi;
    if (e <= e_lo || e >= e_hi) return e < 0.0 ? -HUGE_VAL : HUGE_VAL;
    return b * e / (b - e);
}

static double transform_rate(double e, double de, double e_lo, double e_hi, double dqd)
{
    double b = e < 0.0 ? e_lo : e_hi;
    double d = b - e;
    return (b * b * de + e * e * dqd) / (d * d);
}

/* adaptation_update = "interpolated": (21), (22) over the last sample [t_k, t_k+1] with s
 * linear from s_prev to s1 (mean s, the exact mean of sgn(s)) and xi averaged likewise, into
 * a->w_new and c->dh_new; the state is left as it is (the advance commits them). */
static void interpolated_update(rcs_ndlc* c, const rcs_ndlc_arrays* a, const double s1[3])
{
    const size_t nodes = c->net.nodes;
    const double h = c->h_prev;
    for (int i = 0; i < 3; ++i) {
        const double width = c->width[i];
        double u = c->s_prev[i], v = s1[i];
        double sb = 0.5 * (u + v);
        double mg;
        if (width > 0.0) mg = tanh(sb / width);
        else if (u != v) mg = (fabs(v) - fabs(u)) / (v - u);
        else mg = (double)((u > 0.0) - (u < 0.0));
        double aa = h * (c->eta1[i] * sb * sb / (1.0 + sb * sb) + c->eta2[i]);
        double cc = h * (c->eps[i] * sb + c->bk3[i] * mg);
        const double* xi0 = a->xi_prev + (size_t)i * nodes;
        const double* xi1 = a->xi + (size_t)i * nodes;
        const double* w = a->weights + (size_t)i * nodes;
        double* wn = a->w_new + (size_t)i * nodes;
        double dh = c->delta_hat[i];
        if (c->implicit_leakage) {
            for (size_t j = 0; j < nodes; ++j) {
                double xb = 0.5 * (xi0[j] + xi1[j]);
                wn[j] = (w[j] - cc * xb) / (1.0 + aa * xb * xb);
            }
            c->dh_new[i] = (dh - h * (c->eps[i] / c->beta[i] * sb + c->k3[i] * mg))
                           / (1.0 + h * c->alpha[i]);
        } else {
            for (size_t j = 0; j < nodes; ++j) {
                double xb = 0.5 * (xi0[j] + xi1[j]);
                wn[j] = w[j] - xb * (aa * xb * w[j] + cc);
            }
            c->dh_new[i] =
                dh + h * (-c->alpha[i] * dh - c->eps[i] / c->beta[i] * sb - c->k3[i] * mg);
        }
    }
}

void rcs_ndlc_compute(rcs_ndlc* c, const rcs_ndlc_arrays* a, const double q[3],
                      const double dq[3], const double qd[3], const double dqd[3],
                      const double ddqd[3], double tau[3])
{
    const size_t nodes = c->net.nodes;
    for (int i = 0; i < 3; ++i) {
        double x[3] = {q[i], dq[i], c->tau_c_prev[i]};
        rcs_rbf_regressors(&c->net, a->centres, x, a->g, a->xi + (size_t)i * nodes);
    }
    double e[3], de[3], e_lo[3], e_hi[3];
    for (int i = 0; i < 3; ++i) {
        e[i] = q[i] - qd[i];
        de[i] = dq[i] - dqd[i];
        e_lo[i] = c->q_min[i] - qd[i];
        e_hi[i] = c->q_max[i] - qd[i];
        double lo = e_lo[i] * INSIDE, hi = e_hi[i] * INSIDE;
        c->limit_active[i] = 0.0;
        if (!(lo < e[i] && e[i] < hi)) {
            /* min(max(e, lo), hi) as Python evaluates it */
            double m = lo > e[i] ? lo : e[i];
            e[i] = hi < m ? hi : m;
            c->limit_active[i] = 1.0;
        }
        c->sigma[i] = transform(e[i], e_lo[i], e_hi[i]);   /* (8) */
        c->s[i] = de[i] + c->k0[i] * c->sigma[i];          /* (9) */
    }
    const double* weights = a->weights;
    const double* dh = c->delta_hat;
    c->updated = c->interpolated && c->pending;
    if (c->updated) {
        interpolated_update(c, a, c->s);
        weights = a->w_new;
        dh = c->dh_new;
    }
    for (int i = 0; i < 3; ++i)
        c->v_hat[i] = rcs_dot(weights + (size_t)i * nodes, a->xi + (size_t)i * nodes, nodes);
    for (int i = 0; i < 3; ++i) {
        const double width = c->width[i];
        double si = c->s[i];
        double tau_mod = c->v_hat[i] + ddqd[i]
                         - c->k0[i] * transform_rate(e[i], de[i], e_lo[i], e_hi[i], dqd[i]);
        double tau_dri = -c->k1[i] * si * (c->p[i] + si * si);                     /* (14) */
        double sgn = width > 0.0 ? tanh(si / width) : (double)((si > 0.0) - (si < 0.0));
        double cont = tau_mod + tau_dri + dh[i];
        tau[i] = c->mbar[i] * (cont - c->k2[i] * sgn); /* (11) with (12), (14), (20) */
        c->tau_c[i] = c->mbar[i] * cont;
        c->sg[i] = sgn;
        c->dh_used[i] = dh[i];
    }
    if (c->lowpass_gain > 0.0) {
        /* torque_lowpass: tau_k = tau_(k-1) + g (tau_law,k - tau_(k-1)) */
        const double g = c->lowpass_gain;
        for (int i = 0; i < 3; ++i) tau[i] = c->tau_out[i] + g * (tau[i] - c->tau_out[i]);
    }
    for (int i = 0; i < 3; ++i) c->tau_applied[i] = tau[i];
}

/* The held update of (21), (22): s, sgn(s) and xi of t_k over [t_k, t_k + h]. */
static void held_update(rcs_ndlc* c, const rcs_ndlc_arrays* arr, double h)
{
    const size_t nodes = c->net.nodes;
    for (int i = 0; i < 3; ++i) {
        double s = c->s[i], sg = c->sg[i];
        /* (22): W' = -(a xi^2) W - c xi with s and xi held over the step, h folded in */
        double a = h * (c->eta1[i] * s * s / (1.0 + s * s) + c->eta2[i]);
        double cc = h * (c->eps[i] * s + c->bk3[i] * sg);
        double* w = arr->weights + (size_t)i * nodes;
        const double* xi = arr->xi + (size_t)i * nodes;
        double dh = c->delta_hat[i];
        if (c->implicit_leakage) {
            for (size_t j = 0; j < nodes; ++j) {
                double t = xi[j] * xi[j] * a + 1.0;
                w[j] = (w[j] - cc * xi[j]) / t;
            }
            /* (21), leakage -alpha delta_hat by backward Euler */
            c->delta_hat[i] = (dh - h * (c->eps[i] / c->beta[i] * s + c->k3[i] * sg))
                              / (1.0 + h * c->alpha[i]);
        } else {
            for (size_t j = 0; j < nodes; ++j) w[j] -= (xi[j] * w[j] * a + cc) * xi[j];
            /* (21) by explicit Euler */
            c->delta_hat[i] =
                dh + h * (-c->alpha[i] * dh - c->eps[i] / c->beta[i] * s - c->k3[i] * sg);
        }
    }
}

void rcs_ndlc_advance(rcs_ndlc* c, const rcs_ndlc_arrays* arr, double h)
{
    const size_t nodes = c->net.nodes;
    for (int i = 0; i < 3; ++i) c->tau_out[i] = c->tau_applied[i];
    if (c->relay_layer > 0.0)
        for (int i = 0; i < 3; ++i) c->width[i] = c->relay_layer * h * c->relay_rate[i];
    if (c->interpolated) {
        /* commit the update of the sample that just ended; this one's waits for s(t_k+1) */
        if (c->updated) {
            memcpy(arr->weights, arr->w_new, 3 * nodes * sizeof(double));
            for (int i = 0; i < 3; ++i) c->delta_hat[i] = c->dh_new[i];
        }
        memcpy(arr->xi_prev, arr->xi, 3 * nodes * sizeof(double));
        for (int i = 0; i < 3; ++i) c->s_prev[i] = c->s[i];
        c->h_prev = h;
        c->pending = 1;
    } else {
        held_update(c, arr, h);
    }
    /* the network's tau_c input: first-order low-pass, exact for a held input */
    if (c->tau_c_filter > 0.0) {
        if (h != c->gain_h) {
            c->gain_h = h;
            c->gain = -expm1(-h / c->tau_c_filter);
        }
        double g = c->gain;
        for (int i = 0; i < 3; ++i) {
            double f = c->tau_c_prev[i];
            c->tau_c_prev[i] = f + g * (c->tau_c[i] - f);
        }
    } else {
        for (int i = 0; i < 3; ++i) c->tau_c_prev[i] = c->tau_c[i];
    }
}

#ifndef RCS_MATH_ONLY
#include "NdlcController_vars.h"
#include "rcs_fmu.h"

#define MAX_CENTRES 64 /* 262144 nodes per joint */

/* the model block: rcs_ndlc, then centres (3n), g (3n), weights (3 nodes), xi (3 nodes),
 * and with adaptation_update = "interpolated" xi_prev (3 nodes), w_new (3 nodes) */
static void arrays(rcs_instance* inst, rcs_ndlc_arrays* a)
{
    rcs_ndlc* c = (rcs_ndlc*)inst->m;
    double* base = (double*)((char*)inst->m + sizeof(rcs_ndlc));
    size_t n = (size_t)c->net.n;
    a->centres = base;
    a->g = base + 3 * n;
    a->weights = base + 6 * n;
    a->xi = a->weights + 3 * c->net.nodes;
    a->xi_prev = c->interpolated ? a->xi + 3 * c->net.nodes : NULL;
    a->w_new = c->interpolated ? a->xi + 6 * c->net.nodes : NULL;
}

static int build(rcs_instance* inst)
{
    const double* r = inst->r;
    if (r[VR_tau_c_filter] < 0.0 || r[VR_sgn_width] < 0.0) {
        rcs_log(inst, fmi2Error, "invalid parameters: tau_c_filter and sgn_width must be >= 0");
        return -1;
    }
    if (r[VR_torque_lowpass] < 0.0) {
        rcs_log(inst, fmi2Error, "invalid parameters: torque_lowpass=%.17g: must be >= 0 "
                "(samples; 0 = off)", r[VR_torque_lowpass]);
        return -1;
    }
    if (r[VR_relay_layer] < 0.0) {
        rcs_log(inst, fmi2Error, "invalid parameters: relay_layer=%.17g: must be >= 0 "
                "(s; 0 = off)", r[VR_relay_layer]);
        return -1;
    }
    if (r[VR_relay_layer] > 0.0 && r[VR_sgn_width] > 0.0) {
        rcs_log(inst, fmi2Error, "invalid parameters: sgn_width and relay_layer both set a "
                "boundary layer of sgn(s); set one of them to 0");
        return -1;
    }
    for (int i = 0; i < 3; ++i) {
        if (r[VR_p + i] < 1.0) {
            rcs_log(inst, fmi2Error, "invalid parameters: p[%d]=%.17g: (14) needs p_i >= 1",
                    i + 1, r[VR_p + i]);
            return -1;
        }
        if (r[VR_q_min + i] >= 0.0 || r[VR_q_max + i] <= 0.0) {
            rcs_log(inst, fmi2Error, "invalid parameters: joint limits must satisfy q_min < 0 < "
                    "q_max");
            return -1;
        }
    }
    int n = inst->iv[VR_rbf_centres];
    if (n < 2 || n > MAX_CENTRES) {
        rcs_log(inst, fmi2Error, "invalid parameters: rbf_centres=%d: need 2 to %d centres per "
                "input", n, MAX_CENTRES);
        return -1;
    }
    double ranges[3] = {r[VR_rbf_q_range], r[VR_rbf_dq_range], r[VR_rbf_tau_range]};
    rcs_rbf net;
    double scratch[3 * MAX_CENTRES];
    if (rcs_rbf_setup(&net, scratch, n, ranges, r[VR_rbf_width_factor]) != 0) {
        rcs_log(inst, fmi2Error, "invalid parameters: RBF centre ranges must be positive and "
                "rbf_width_factor positive");
        return -1;
    }
    int interpolated = inst->iv[VR_adaptation_update] == CHOICE_adaptation_update_interpolated;
    size_t doubles = 6 * (size_t)n + (interpolated ? 12 : 6) * net.nodes;
    rcs_ndlc* c = (rcs_ndlc*)rcs_model_alloc(inst, sizeof(rcs_ndlc) + doubles * sizeof(double));
    if (c == NULL) return -1;
    c->net = net;
    for (int i = 0; i < 3; ++i) {
        c->mbar[i] = r[VR_mbar + i];
        c->k0[i] = r[VR_k0 + i];
        c->k1[i] = r[VR_k1 + i];
        c->p[i] = r[VR_p + i];
        c->k2[i] = r[VR_k2 + i];
        c->k3[i] = r[VR_k3 + i];
        c->eta1[i] = r[VR_eta1 + i];
        c->eta2[i] = r[VR_eta2 + i];
        c->eps[i] = r[VR_eps + i];
        c->beta[i] = r[VR_beta + i];
        c->alpha[i] = r[VR_alpha + i];
        c->q_min[i] = r[VR_q_min + i];
        c->q_max[i] = r[VR_q_max + i];
        c->bk3[i] = c->beta[i] * c->k3[i];
    }
    c->tau_c_filter = r[VR_tau_c_filter];
    c->sgn_width = r[VR_sgn_width];
    c->relay_layer = r[VR_relay_layer];
    for (int i = 0; i < 3; ++i) c->width[i] = c->sgn_width;
    c->implicit_leakage = inst->iv[VR_leakage] == CHOICE_leakage_implicit;
    c->interpolated = interpolated;
    double lowpass = r[VR_torque_lowpass];
    c->lowpass_gain = lowpass > 0.0 ? -expm1(-1.0 / lowpass) : 0.0;
    rcs_ndlc_arrays a;
    arrays(inst, &a);
    memcpy(a.centres, scratch, 3 * (size_t)n * sizeof(double));
    /* |xi|^2 at the grid centre (controller/ndlc.py: the largest inside the grid), summed in
     * order as there; a.xi is scratch until the first compute */
    const double x0[3] = {0.0, 0.0, 0.0};
    rcs_rbf_regressors(&c->net, a.centres, x0, a.g, a.xi);
    double xi2 = 0.0;
    for (size_t j = 0; j < net.nodes; ++j) xi2 += a.xi[j] * a.xi[j];
    for (int i = 0; i < 3; ++i) c->relay_rate[i] = c->k3[i] * (1.0 + c->beta[i] * xi2);
    return 0;
}

static int compute(rcs_instance* inst, int group)
{
    (void)group; /* the diagnostics are those of the compute behind the torque */
    rcs_ndlc* c = (rcs_ndlc*)inst->m;
    rcs_ndlc_arrays a;
    arrays(inst, &a);
    double* r = inst->r;
    rcs_ndlc_compute(c, &a, r + VR_q, r + VR_dq, r + VR_qd, r + VR_dqd, r + VR_ddqd,
                     r + VR_tau);
    for (int i = 0; i < 3; ++i) {
        r[VR_s + i] = c->s[i];
        r[VR_v_hat + i] = c->v_hat[i];
        r[VR_delta_hat + i] = c->dh_used[i];
        r[VR_sigma + i] = c->sigma[i];
        r[VR_tau_c + i] = c->tau_c[i];
    }
    for (int g = 0; g < RCS_N_GROUPS; ++g) rcs_mark_valid(inst, g);
    return 0;
}

static int step(rcs_instance* inst, double t, double h)
{
    (void)t;
    rcs_ndlc_arrays a;
    arrays(inst, &a);
    rcs_ndlc_advance((rcs_ndlc*)inst->m, &a, h);
    return 0;
}

const rcs_model RCS_MODEL = {
    RCS_MODEL_ID, RCS_GUID, RCS_VERSION, RCS_N_VARS, RCS_VARS, RCS_N_GROUPS, GROUP_tau,
    build, compute, step,
};
#endif
