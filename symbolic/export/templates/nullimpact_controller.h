/*
 * nullimpact exported controller: the KD-JSD impact-reduction control law of
 * "Impact Reduction for Unknown Environment Using Kinematic Redundancy" as plain C99.
 *
 * Hand-written API (shipped by nullimpact as a template; the robot-specific parts are the
 * generated ni_config.h and ni_kernels.c). No heap allocation, no global mutable state:
 * every controller lives in its own ni_state, so any number can run in one process.
 * See README.md for units and frames of every input and output.
 */
#ifndef NULLIMPACT_CONTROLLER_H
#define NULLIMPACT_CONTROLLER_H

#include "ni_config.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Return codes of ni_init and ni_step. On any code but NI_OK, tau_out is all zeros and the
 * state is left as it was (the caller may retry on the next sample). */
enum ni_status {
    NI_OK = 0,
    NI_ERR_NULL_POINTER = 1,      /* a required pointer argument is NULL */
    NI_ERR_BAD_PARAMS = 2,        /* a parameter is non-finite or out of range */
    NI_ERR_NOT_INITIALIZED = 3,   /* ni_step on a state that ni_init did not accept */
    NI_ERR_NONFINITE_INPUT = 4,   /* t, q, qd or f_sensed holds NaN or infinity */
    NI_ERR_ILL_CONDITIONED = 5,   /* cond(J_a) or cond(J M^-1 J^T) above params.max_condition */
    NI_ERR_NONFINITE_OUTPUT = 6,  /* the control law produced NaN or infinity */
    NI_ERR_START_MISMATCH = 7     /* ni_init: p(q0) is farther than NI_START_TOLERANCE from start */
};

/* Null-motion strategies (the runtime's `strategy`). */
enum ni_strategy {
    NI_STRATEGY_NONE = 0,           /* no null motion (kappa is not applied) */
    NI_STRATEGY_NORMAL = 1,         /* index along a known wall normal (eq. 11; an oracle) */
    NI_STRATEGY_VELOCITY = 2,       /* index along the commanded direction (eq. 17) */
    NI_STRATEGY_VELOCITY_FORCE = 3  /* eq. 17, then the sensed force direction (eq. 18) */
};

/* Largest distance (m) between p(q0) and params.start that ni_init accepts. */
#ifndef NI_START_TOLERANCE
#define NI_START_TOLERANCE 1e-3
#endif

typedef struct ni_params {
    double start[NI_TASK_DIM];     /* m: start of the straight-line path, base frame */
    double direction[NI_TASK_DIM]; /* unit commanded direction v, base frame */
    double speed;                  /* m/s: cruise speed along v */
    double ramp_time;              /* s: duration of the quintic speed blend from rest */
    double kp[NI_TASK_DIM];        /* 1/s^2: task stiffness (diagonal) */
    double kd[NI_TASK_DIM];        /* 1/s: task damping (diagonal) */
    double kn;                     /* 1/s: null-velocity gain */
    double kappa;                  /* gradient-projection rate of the index */
    int null_flow;                 /* null-space flow: NI_NULL_FLOW_* of ni_config.h (0 = paper) */
    double impact_threshold;       /* N: a sample with |f_sensed| above it is an impact */
    int strategy;                  /* enum ni_strategy */
    double wall_normal[NI_TASK_DIM]; /* unit; only read by NI_STRATEGY_NORMAL */
    double dt;                     /* s: control period (read by the null flows that use it) */
    double max_condition;          /* > 1: largest accepted cond(J_a), cond(J M^-1 J^T) */
} ni_params;

typedef struct ni_state {
    /* The controller's memory (read it freely; ni_step updates it). */
    double u[NI_TASK_DIM];  /* unit index direction u of m(q; u) = u^T J M^-1 J^T u */
    int impacted;           /* 1 from the first sample with |f_sensed| > impact_threshold on */
    double t_first_impact;  /* s: t of that sample (-1 before) */
    /* Diagnostics of the last accepted step. */
    double index;           /* m(q; u) */
    double cond_ja;         /* cond(J_a) */
    double cond_linv;       /* cond(J M^-1 J^T) */
    double force_norm;      /* |f_sensed| (N) */
    /* Private: kernel work arrays, fixed size (no heap). */
    unsigned magic;
    double par_[NI_PAR_SIZE];
    double mem_[NI_MEM_SIZE];
    double mem_next_[NI_MEM_SIZE];
    double diag_[NI_DIAG_SIZE];
    double tau_[NI_N_JOINTS];
    const double *arg_[NI_SZ_ARG];
    double *res_[NI_SZ_RES];
    int iw_[NI_SZ_IW];
    double w_[NI_SZ_W];
} ni_state;

/* Check params and q0 (n joint angles, rad) and reset the memory: u = v (the wall normal for
 * NI_STRATEGY_NORMAL), not impacted. Returns NI_OK or an error code. */
int ni_init(ni_state *state, const ni_params *params, const double q0[NI_N_JOINTS]);

/* One control sample at time t (s since the start of the path): joint angles q (rad),
 * velocities qd (rad/s), sensed contact force f_sensed (N, base frame, the force the
 * environment exerts on the tool point). Writes the joint torques tau_out (N m).
 * Returns NI_OK, or an error code with tau_out = 0 and the state unchanged. */
int ni_step(ni_state *state, const ni_params *params, double t, const double q[NI_N_JOINTS],
            const double qd[NI_N_JOINTS], const double f_sensed[NI_TASK_DIM],
            double tau_out[NI_N_JOINTS]);

/* Tool-point position p(q) (m, base frame), e.g. to check frames. Returns a status code. */
int ni_forward_kinematics(ni_state *state, const double q[NI_N_JOINTS], double p_out[NI_TASK_DIM]);

/* A short English description of a status code (a static string). */
const char *ni_status_string(int status);

#ifdef __cplusplus
}
#endif

#endif /* NULLIMPACT_CONTROLLER_H */
