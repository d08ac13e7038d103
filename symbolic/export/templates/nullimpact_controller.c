/*
 * nullimpact exported controller: the hand-written part (parameter checks, the controller's
 * memory, status codes) around the generated kernels of ni_kernels.c. Depends on libm only.
 */
#include "nullimpact_controller.h"

#include <math.h>

#include "ni_kernels.h"

#define NI_MAGIC 0x6e1d1a7cu
#define NI_PI 3.14159265358979323846 /* the double nearest pi, as Python's math.pi */

static int all_finite(const double *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

static int all_positive(const double *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!(x[i] > 0.0) || !isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

static int is_unit(const double *x)
{
    double s = 0.0;
    int i;
    for (i = 0; i < NI_TASK_DIM; ++i) {
        s += x[i] * x[i];
    }
    return isfinite(s) && fabs(sqrt(s) - 1.0) <= 1e-6;
}

static void copy(double *dst, const double *src, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        dst[i] = src[i];
    }
}

static void zero(double *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        x[i] = 0.0;
    }
}

static int non_negative(double x)
{
    return x >= 0.0 && isfinite(x);
}

/* (b0, b1, a1) of y = b0 x + b1 x' + a1 y': Tustin's first-order low-pass prewarped to the
 * cutoff (gain 1/sqrt(2) there), K = tan(pi f_c dt), b0 = b1 = K/(1+K), a1 = (1-K)/(1+K);
 * (1, 0, 0) for a cutoff of 0. The same operations as nullimpact's tustin_lowpass (sensors.py),
 * so a replay gets the simulator's coefficients bit for bit. */
static void tustin_lowpass(double cutoff_hz, double dt, double *coef)
{
    double k;
    if (cutoff_hz <= 0.0) {
        coef[0] = 1.0;
        coef[1] = 0.0;
        coef[2] = 0.0;
        return;
    }
    k = tan(NI_PI * cutoff_hz * dt);
    coef[0] = k / (1.0 + k);
    coef[1] = k / (1.0 + k);
    coef[2] = (1.0 - k) / (1.0 + k);
}

/* Validate params and pack them into the kernel's parameter vector. */
static int pack_params(double *par, const ni_params *p)
{
    if (!is_unit(p->direction) || !all_finite(p->start, NI_TASK_DIM) || !all_positive(&p->speed, 1)
        || !all_positive(&p->ramp_time, 1) || !all_positive(p->kp, NI_TASK_DIM)
        || !all_positive(p->kd, NI_TASK_DIM) || !all_positive(&p->kn, 1)
        || !(p->kappa >= 0.0) || !isfinite(p->kappa) || !all_positive(&p->impact_threshold, 1)
        || !all_positive(&p->dt, 1) || !(p->max_condition > 1.0)
        || p->strategy < NI_STRATEGY_NONE || p->strategy > NI_STRATEGY_VELOCITY_FORCE
        || p->null_flow < 0 || p->null_flow >= NI_N_NULL_FLOWS
        || (p->strategy == NI_STRATEGY_NORMAL && !is_unit(p->wall_normal))) {
        return NI_ERR_BAD_PARAMS;
    }
    /* the force path: NaN fails every comparison */
    if (!(p->trust_force >= p->impact_threshold) || !isfinite(p->trust_force) || !non_negative(p->noise_std)
        || !all_finite(p->bias, NI_TASK_DIM) || !non_negative(p->cutoff_hz) || !(p->cutoff_hz * p->dt < 0.5)
        || !non_negative(p->resolution) || p->sense_delay < 0 || p->sense_delay > NI_MAX_DELAY
        || p->control_delay < 0 || p->control_delay > NI_MAX_DELAY || (p->speed_cap != 0 && p->speed_cap != 1)) {
        return NI_ERR_BAD_PARAMS;
    }
    /* the speed limit */
    if ((p->speed_limit != 0 && p->speed_limit != 1) || !non_negative(p->limit_force) || !isfinite(p->limit_force)
        || !all_positive(&p->limit_stiffness, 1) || !non_negative(p->limit_inv_mass) || !isfinite(p->limit_inv_mass)
        || !(p->cone > 0.0 && p->cone < 0.5 * NI_PI) || !all_positive(&p->limit_accel, 1)
        || !all_positive(&p->limit_jerk, 1)) {
        return NI_ERR_BAD_PARAMS;
    }
    copy(par + NI_PAR_START, p->start, NI_TASK_DIM);
    copy(par + NI_PAR_DIRECTION, p->direction, NI_TASK_DIM);
    par[NI_PAR_SPEED] = p->speed;
    par[NI_PAR_RAMP_TIME] = p->ramp_time;
    copy(par + NI_PAR_KP, p->kp, NI_TASK_DIM);
    copy(par + NI_PAR_KD, p->kd, NI_TASK_DIM);
    par[NI_PAR_KN] = p->kn;
    par[NI_PAR_KAPPA] = p->strategy == NI_STRATEGY_NONE ? 0.0 : p->kappa;
    par[NI_PAR_THRESHOLD] = p->impact_threshold;
    par[NI_PAR_FORCE_SWITCH] = p->strategy == NI_STRATEGY_VELOCITY_FORCE ? 1.0 : 0.0;
    par[NI_PAR_DT] = p->dt;
    par[NI_PAR_TRUST_FORCE] = p->trust_force;
    par[NI_PAR_NOISE_STD] = p->noise_std;
    copy(par + NI_PAR_BIAS, p->bias, NI_TASK_DIM);
    tustin_lowpass(p->cutoff_hz, p->dt, par + NI_PAR_LOWPASS);
    par[NI_PAR_RESOLUTION] = p->resolution;
    par[NI_PAR_SENSE_DELAY] = (double) p->sense_delay;
    par[NI_PAR_CONTROL_DELAY] = (double) p->control_delay;
    par[NI_PAR_SPEED_CAP] = (double) p->speed_cap;
    par[NI_PAR_SPEED_LIMIT] = (double) p->speed_limit;
    par[NI_PAR_LIMIT_FORCE] = p->limit_force;
    par[NI_PAR_LIMIT_STIFFNESS] = p->limit_stiffness;
    par[NI_PAR_LIMIT_INV_MASS] = p->limit_inv_mass;
    par[NI_PAR_CONE] = p->cone;
    par[NI_PAR_LIMIT_ACCEL] = p->limit_accel;
    par[NI_PAR_LIMIT_JERK] = p->limit_jerk;
    return NI_OK;
}

/* The public copies of the memory and of the diagnostics. */
static void publish(ni_state *s)
{
    copy(s->u, s->mem_ + NI_MEM_U, NI_TASK_DIM);
    s->impacted = s->mem_[NI_MEM_IMPACTED] > 0.5;
    s->path_speed = s->mem_[NI_MEM_PATH + 1];
    s->index = s->diag_[NI_DIAG_INDEX];
    s->cond_ja = s->diag_[NI_DIAG_COND_JA];
    s->cond_linv = s->diag_[NI_DIAG_COND_LINV];
    s->force_norm = s->diag_[NI_DIAG_FORCE_NORM];
    copy(s->force_read, s->diag_ + NI_DIAG_FORCE_READ, NI_TASK_DIM);
    copy(s->tau_computed, s->diag_ + NI_DIAG_TAU_LAW, NI_N_JOINTS);
}

int ni_forward_kinematics(ni_state *state, const double q[NI_N_JOINTS], double p_out[NI_TASK_DIM])
{
    if (!state || !q || !p_out) {
        return NI_ERR_NULL_POINTER;
    }
    zero(p_out, NI_TASK_DIM);
    if (!all_finite(q, NI_N_JOINTS)) {
        return NI_ERR_NONFINITE_INPUT;
    }
    state->arg_[0] = q;
    state->res_[0] = p_out;
    if (ni_k_fk(state->arg_, state->res_, state->iw_, state->w_, 0) != 0 || !all_finite(p_out, NI_TASK_DIM)) {
        zero(p_out, NI_TASK_DIM);
        return NI_ERR_NONFINITE_OUTPUT;
    }
    return NI_OK;
}

int ni_init(ni_state *state, const ni_params *params, const double q0[NI_N_JOINTS])
{
    double p0[NI_TASK_DIM];
    double gap = 0.0;
    int i, status;
    if (!state || !params || !q0) {
        return NI_ERR_NULL_POINTER;
    }
    state->magic = 0u;
    status = pack_params(state->par_, params);
    if (status != NI_OK) {
        return status;
    }
    status = ni_forward_kinematics(state, q0, p0);
    if (status != NI_OK) {
        return status;
    }
    for (i = 0; i < NI_TASK_DIM; ++i) {
        gap += (p0[i] - params->start[i]) * (p0[i] - params->start[i]);
    }
    if (!(sqrt(gap) <= NI_START_TOLERANCE)) {
        return NI_ERR_START_MISMATCH;
    }
    /* the memory of nullimpact's initial_memory: the filter settled on the bias, empty lines */
    zero(state->mem_, NI_MEM_SIZE);
    copy(state->mem_ + NI_MEM_U, params->strategy == NI_STRATEGY_NORMAL ? params->wall_normal : params->direction,
         NI_TASK_DIM);
    copy(state->mem_ + NI_MEM_SENSOR_IN, params->bias, NI_TASK_DIM);
    copy(state->mem_ + NI_MEM_SENSOR_OUT, params->bias, NI_TASK_DIM);
    zero(state->diag_, NI_DIAG_SIZE);
    zero(state->zeros_, NI_TASK_DIM);
    publish(state);
    state->t_first_impact = -1.0;
    state->samples = 0;
    state->magic = NI_MAGIC;
    return NI_OK;
}

int ni_step(ni_state *state, const ni_params *params, double t, const double q[NI_N_JOINTS],
            const double qd[NI_N_JOINTS], const double f_sensed[NI_TASK_DIM],
            const double noise[NI_TASK_DIM], double tau_out[NI_N_JOINTS])
{
    int status;
    if (!tau_out) {
        return NI_ERR_NULL_POINTER;
    }
    zero(tau_out, NI_N_JOINTS);
    if (!state || !params || !q || !qd || !f_sensed) {
        return NI_ERR_NULL_POINTER;
    }
    if (state->magic != NI_MAGIC) {
        return NI_ERR_NOT_INITIALIZED;
    }
    status = pack_params(state->par_, params);
    if (status != NI_OK) {
        return status;
    }
    if (!noise) {
        noise = state->zeros_;
    }
    if (!isfinite(t) || !all_finite(q, NI_N_JOINTS) || !all_finite(qd, NI_N_JOINTS)
        || !all_finite(f_sensed, NI_TASK_DIM) || !all_finite(noise, NI_TASK_DIM)) {
        return NI_ERR_NONFINITE_INPUT;
    }
    state->arg_[0] = q;
    state->arg_[1] = qd;
    state->arg_[2] = &t;
    state->arg_[3] = f_sensed;
    state->arg_[4] = noise;
    state->arg_[5] = state->mem_;
    state->arg_[6] = state->par_;
    state->res_[0] = state->tau_;
    state->res_[1] = state->mem_next_;
    state->res_[2] = state->diag_;
    if (ni_k_step(state->arg_, state->res_, state->iw_, state->w_, params->null_flow) != 0) {
        return NI_ERR_NONFINITE_OUTPUT;
    }
    /* NaN fails both comparisons, so a NaN condition number is ill-conditioned too */
    if (!(state->diag_[NI_DIAG_COND_JA] <= params->max_condition)
        || !(state->diag_[NI_DIAG_COND_LINV] <= params->max_condition)) {
        return NI_ERR_ILL_CONDITIONED;
    }
    if (!all_finite(state->tau_, NI_N_JOINTS) || !all_finite(state->mem_next_, NI_MEM_SIZE)
        || !all_finite(state->diag_, NI_DIAG_SIZE)) {
        return NI_ERR_NONFINITE_OUTPUT;
    }
    if (!state->impacted && state->mem_next_[NI_MEM_IMPACTED] > 0.5) {
        state->t_first_impact = t;
    }
    copy(state->mem_, state->mem_next_, NI_MEM_SIZE);
    publish(state);
    ++state->samples;
    copy(tau_out, state->tau_, NI_N_JOINTS);
    return NI_OK;
}

const char *ni_status_string(int status)
{
    switch (status) {
    case NI_OK: return "ok";
    case NI_ERR_NULL_POINTER: return "a required pointer argument is NULL";
    case NI_ERR_BAD_PARAMS: return "a parameter is non-finite or out of range";
    case NI_ERR_NOT_INITIALIZED: return "the state was not initialized by ni_init";
    case NI_ERR_NONFINITE_INPUT: return "t, q, qd, f_sensed or noise is not finite";
    case NI_ERR_ILL_CONDITIONED: return "cond(J_a) or cond(J M^-1 J^T) exceeds max_condition";
    case NI_ERR_NONFINITE_OUTPUT: return "the control law produced a non-finite value";
    case NI_ERR_START_MISMATCH: return "p(q0) is not at params.start";
    default: return "unknown status";
    }
}
