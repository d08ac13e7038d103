/*
 * Checks of the exported controller that need C: two controllers in one process, the error
 * contract (status code, tau = 0, state unchanged), the noise argument and the control delay. Built by tests/integration/test_export.py
 * against an exported package:
 *   controller_checks PARAMS.txt SAMPLES.csv
 * Prints one line per check ("ok ..." or "FAIL ...") and exits 0 when all pass.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "example_samples.h"
#include "nullimpact_controller.h"

#define MAX_ROWS 4000

static double rows[MAX_ROWS][NI_COLUMNS];
static double tau_a[MAX_ROWS][NI_N_JOINTS], tau_b[MAX_ROWS][NI_N_JOINTS];
static int failures = 0;

static void check(int ok, const char *what)
{
    printf("%s %s\n", ok ? "ok" : "FAIL", what);
    failures += !ok;
}

static int step_row(ni_state *s, const ni_params *p, const double *r, double *tau)
{
    return ni_step(s, p, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, r + NI_COL_NOISE, tau);
}

static int is_zero(const double *tau)
{
    int i;
    for (i = 0; i < NI_N_JOINTS; ++i) {
        if (tau[i] != 0.0) {
            return 0;
        }
    }
    return 1;
}

/* Step one row with input `r` and expect `status`, tau = 0 and an unchanged state. */
static void expect_error(ni_state *s, const ni_params *p, const double *r, int status, const char *what)
{
    ni_state before = *s;
    double tau[NI_N_JOINTS];
    int i, got;
    for (i = 0; i < NI_N_JOINTS; ++i) {
        tau[i] = 123.0;
    }
    got = step_row(s, p, r, tau);
    if (got != status) {
        printf("(status %d, expected %d) ", got, status);
    }
    check(got == status && is_zero(tau) && memcmp(before.u, s->u, sizeof s->u) == 0
              && before.impacted == s->impacted && before.index == s->index && before.samples == s->samples
              && memcmp(before.mem_, s->mem_, sizeof s->mem_) == 0,
          what);
}

int main(int argc, char **argv)
{
    ni_params pa, pb, bad, pc;
    ni_state a, b, fresh, c, d;
    double r[NI_COLUMNS], tau[NI_N_JOINTS], tau_d[NI_N_JOINTS], computed[4][NI_N_JOINTS];
    int n, k, i, same = 1, differ = 0, ok_a = 1, delayed = 1;
    if (argc != 3 || ni_read_params(argv[1], &pa) != 0 || (n = ni_read_samples(argv[2], rows, MAX_ROWS)) < 2) {
        fprintf(stderr, "usage: %s PARAMS.txt SAMPLES.csv (at least 2 samples)\n", argv[0]);
        return 2;
    }
    /* B: another strategy and rate, same robot */
    pb = pa;
    pb.kappa = 0.5 * pa.kappa;
    pb.strategy = NI_STRATEGY_VELOCITY;

    /* each alone */
    ni_init(&a, &pa, rows[0] + 1);
    for (k = 0; k < n; ++k) {
        ok_a &= step_row(&a, &pa, rows[k], tau_a[k]) == NI_OK;
    }
    ni_init(&b, &pb, rows[0] + 1);
    for (k = 0; k < n; ++k) {
        step_row(&b, &pb, rows[k], tau_b[k]);
    }
    check(ok_a && a.impacted, "controller A alone runs every sample and sees the impact");
    for (k = 0; k < n; ++k) { /* the first sample with |f| > threshold, found here independently */
        double f2 = 0.0;
        for (i = 0; i < NI_TASK_DIM; ++i) {
            f2 += rows[k][1 + 2 * NI_N_JOINTS + i] * rows[k][1 + 2 * NI_N_JOINTS + i];
        }
        if (sqrt(f2) > pa.impact_threshold) {
            break;
        }
    }
    check(k < n && a.t_first_impact == rows[k][0], "t_first_impact is the first sample with |f| > impact_threshold");
    check(a.samples == n, "state.samples counts the accepted steps");
    /* interleaved, on fresh states: the same bits as alone */
    ni_init(&a, &pa, rows[0] + 1);
    ni_init(&b, &pb, rows[0] + 1);
    for (k = 0; k < n; ++k) {
        step_row(&a, &pa, rows[k], tau);
        same &= memcmp(tau, tau_a[k], sizeof tau) == 0;
        step_row(&b, &pb, rows[k], tau);
        same &= memcmp(tau, tau_b[k], sizeof tau) == 0;
        for (i = 0; i < NI_N_JOINTS; ++i) {
            differ |= tau_a[k][i] != tau_b[k][i];
        }
    }
    check(differ, "controllers A and B are configured differently (their torques differ)");
    check(same, "interleaved A and B give bit-identical torques to A alone and B alone");

    /* error contract, on a state mid-run (A after all samples) */
    memcpy(r, rows[n / 2], sizeof r);
    r[1] = NAN;
    expect_error(&a, &pa, r, NI_ERR_NONFINITE_INPUT, "NaN in q: NI_ERR_NONFINITE_INPUT, tau = 0, state kept");
    memcpy(r, rows[n / 2], sizeof r);
    r[1 + NI_N_JOINTS] = INFINITY;
    expect_error(&a, &pa, r, NI_ERR_NONFINITE_INPUT, "inf in qd: NI_ERR_NONFINITE_INPUT, tau = 0, state kept");
    memcpy(r, rows[n / 2], sizeof r);
    r[1 + 2 * NI_N_JOINTS] = NAN;
    expect_error(&a, &pa, r, NI_ERR_NONFINITE_INPUT, "NaN in f_sensed: NI_ERR_NONFINITE_INPUT, tau = 0, state kept");
    memcpy(r, rows[n / 2], sizeof r);
    r[0] = NAN;
    expect_error(&a, &pa, r, NI_ERR_NONFINITE_INPUT, "NaN t: NI_ERR_NONFINITE_INPUT, tau = 0, state kept");
    /* J_a = the first two columns: det J_a = (joint 2) x (tip - joint 2), zero when the tip
     * lies on the line of link 1, e.g. the stretched arm q_2 = q_3 = 0 (planar arms) */
    memcpy(r, rows[n / 2], sizeof r);
    for (i = 2; i <= NI_N_JOINTS; ++i) {
        r[i] = 0.0;
    }
    expect_error(&a, &pa, r, NI_ERR_ILL_CONDITIONED, "stretched arm (J_a singular): NI_ERR_ILL_CONDITIONED, tau = 0");
    r[2] = 1e-5; /* cond(J_a) ~ 1/q_2: finite, far above max_condition */
    expect_error(&a, &pa, r, NI_ERR_ILL_CONDITIONED, "q_2 = 1e-5, rest stretched (cond ~ 1e5): NI_ERR_ILL_CONDITIONED, tau = 0");
    memcpy(r, rows[n / 2], sizeof r);
    bad = pa;
    bad.kp[0] = NAN;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "NaN gain: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    for (i = 0; i < NI_TASK_DIM; ++i) {
        bad.direction[i] *= 1.5;
    }
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "non-unit direction: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.null_flow = NI_N_NULL_FLOWS;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "unknown null_flow code: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.max_condition = NAN;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "NaN max_condition: NI_ERR_BAD_PARAMS, tau = 0");
    memcpy(r, rows[n / 2], sizeof r);
    r[NI_COL_NOISE] = NAN;
    expect_error(&a, &pa, r, NI_ERR_NONFINITE_INPUT, "NaN noise: NI_ERR_NONFINITE_INPUT, tau = 0, state kept");
    memcpy(r, rows[n / 2], sizeof r);
    bad = pa;
    bad.cutoff_hz = 0.5 / pa.dt;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "cutoff at the Nyquist frequency: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.cutoff_hz = -1.0;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "negative cutoff: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.sense_delay = NI_MAX_DELAY + 1;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "sense_delay past NI_MAX_DELAY: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.control_delay = -1;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "negative control_delay: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.noise_std = -0.1;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "negative noise_std: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.resolution = NAN;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "NaN resolution: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.bias[0] = INFINITY;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "infinite bias: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.speed_cap = 2;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "speed_cap not 0 or 1: NI_ERR_BAD_PARAMS, tau = 0");
    bad = pa;
    bad.trust_force = 0.5 * pa.impact_threshold;
    expect_error(&a, &bad, r, NI_ERR_BAD_PARAMS, "trust_force below impact_threshold: NI_ERR_BAD_PARAMS, tau = 0");
    check(step_row(&a, &pa, rows[n / 2], tau) == NI_OK, "a good sample after the errors is accepted again");

    /* noise NULL is noise zero, bit for bit; with noise_std > 0 the samples change the force read */
    pc = pa;
    pc.noise_std = 1.5;
    ni_init(&c, &pc, rows[0] + 1);
    ni_init(&d, &pc, rows[0] + 1);
    memcpy(r, rows[0], sizeof r);
    for (i = 0; i < NI_TASK_DIM; ++i) {
        r[NI_COL_NOISE + i] = 0.0;
    }
    same = ni_step(&c, &pc, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, NULL, tau) == NI_OK
           && ni_step(&d, &pc, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, r + NI_COL_NOISE, tau_d) == NI_OK
           && memcmp(tau, tau_d, sizeof tau) == 0 && memcmp(c.mem_, d.mem_, sizeof c.mem_) == 0;
    check(same, "noise NULL steps as zero noise, bit for bit");
    r[NI_COL_NOISE] = 1.0;
    ni_step(&c, &pc, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, NULL, tau);
    ni_step(&d, &pc, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, r + NI_COL_NOISE, tau_d);
    check(fabs(d.force_read[0] - c.force_read[0] - pc.noise_std) <= 1e-12 * (1.0 + fabs(c.force_read[0])),
          "a noise sample of 1 moves the force read by noise_std (no filter, no delay)");

    /* the filter starts settled on the bias: with f = 0 and no noise it reads the bias */
    pc = pa;
    pc.cutoff_hz = 50.0;
    for (i = 0; i < NI_TASK_DIM; ++i) {
        pc.bias[i] = 0.25 * (i + 1);
    }
    pc.impact_threshold = pc.trust_force = 10.0;
    ni_init(&c, &pc, rows[0] + 1);
    memcpy(r, rows[0], sizeof r);
    for (i = 0; i < NI_TASK_DIM; ++i) {
        r[NI_COL_F + i] = 0.0;
    }
    same = ni_step(&c, &pc, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, NULL, tau) == NI_OK;
    for (i = 0; i < NI_TASK_DIM; ++i) {
        same &= fabs(c.force_read[i] - pc.bias[i]) <= 1e-14;
    }
    check(same, "ni_init settles the low-pass on the bias (no step at the first sample)");

    /* control_delay 2: tau_out of sample k is the law's torque of sample max(k - 2, 0) */
    pc = pa;
    pc.control_delay = 2;
    ni_init(&c, &pc, rows[0] + 1);
    for (k = 0; k < 4 && k < n; ++k) {
        delayed &= step_row(&c, &pc, rows[k], tau) == NI_OK;
        memcpy(computed[k], c.tau_computed, sizeof computed[k]);
        delayed &= memcmp(tau, computed[k < 2 ? 0 : k - 2], sizeof tau) == 0;
    }
    delayed &= memcmp(computed[0], computed[3], sizeof tau) != 0;
    check(delayed, "control_delay 2: tau_out is tau_computed of two samples before (of the first before that)");
    memset(&fresh, 0, sizeof fresh);
    expect_error(&fresh, &pa, rows[0], NI_ERR_NOT_INITIALIZED, "uninitialised state: NI_ERR_NOT_INITIALIZED, tau = 0");
    memcpy(r, rows[0], sizeof r);
    r[1] += 0.1; /* moves the tool point by centimetres */
    check(ni_init(&fresh, &pa, r + 1) == NI_ERR_START_MISMATCH, "ni_init away from start: NI_ERR_START_MISMATCH");
    check(ni_step(&a, &pa, 0.0, rows[0] + 1, rows[0] + 1, NULL, NULL, tau) == NI_ERR_NULL_POINTER && is_zero(tau),
          "NULL f_sensed: NI_ERR_NULL_POINTER, tau = 0");
    return failures != 0;
}
