/*
 * nullimpact exported controller: the KD-JSD impact-reduction control law of
 * "Impact Reduction for Unknown Environment Using Kinematic Redundancy" as plain C99, with
 * the simulator's force-sensor model (bias, noise, low-pass, quantisation, delay), the eq. 18
 * index switch and the control delay in front of and behind it.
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
    NI_ERR_NONFINITE_INPUT = 4,   /* t, q, qd, f_sensed or noise holds NaN or infinity */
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
    double dt;                     /* s: control period (read by the null flows and the low-pass) */
    double max_condition;          /* > 1: largest accepted cond(J_a), cond(J M^-1 J^T) */
    /* The force path, as the simulator models it: f_sensed + bias + noise_std * noise, a
     * first-order low-pass, quantisation, then read sense_delay samples later; the torque acts
     * control_delay samples after it is computed. On a real robot f_sensed is the sensor's
     * reading and noise NULL: set noise_std, bias, sense_delay and control_delay to 0 (they
     * model a sensor in simulation); cutoff_hz, resolution and trust_force keep their meaning. */
    double trust_force;            /* N (>= impact_threshold): u follows f/|f| only above it */
    double noise_std;              /* N (>= 0): scales ni_step's unit-variance noise samples */
    double bias[NI_TASK_DIM];      /* N: constant offset added to f_sensed, base frame */
    double cutoff_hz;              /* Hz: first-order low-pass cutoff, 0 <= cutoff_hz < 0.5/dt (0: none) */
    double resolution;             /* N (>= 0): quantisation step of the filtered force (0: none) */
    int sense_delay;               /* samples between f_sensed and the switch reading it, 0..NI_MAX_DELAY */
    int control_delay;             /* samples between the torque computed and tau_out, 0..NI_MAX_DELAY */
    int speed_cap;                 /* 1: the null motion keeps each joint under its share of its velocity
                                    * limit (robots with limits: a URDF's); 0: uncapped */
    /* The speed limit for a body region (ISO/TS 15066 Annex A two-body model): with speed_limit
     * = 1 the path's speed follows min(speed, v_allow(q)), v_allow the speed at which the
     * worst contact normal within `cone` of `direction` peaks at limit_force, with the
     * acceleration and jerk bounded; 0: the nominal quintic path of t. */
    int speed_limit;               /* 1: limit the path speed; 0: the nominal path */
    double limit_force;            /* N (>= 0): the transient force allowed, the limit less its margin */
    double limit_stiffness;        /* N/m (> 0): the region's effective spring k */
    double limit_inv_mass;         /* 1/kg (>= 0): 1/m_H of the region (0: clamped) */
    double cone;                   /* rad, 0 < cone < pi/2: the contact normal lies within it of direction */
    double limit_accel;            /* m/s^2 (> 0): the paced path's largest acceleration */
    double limit_jerk;             /* m/s^3 (> 0): and its largest jerk */
} ni_params;

typedef struct ni_state {
    /* The controller's memory, copied out after every accepted step (read-only: ni_step keeps
     * its own copy, with the filter state and the delay lines, in mem_). */
    double u[NI_TASK_DIM];  /* unit index direction u of m(q; u) = u^T J M^-1 J^T u */
    int impacted;           /* 1 from the first sample whose read force exceeds impact_threshold on */
    double t_first_impact;  /* s: t of that sample (-1 before) */
    long samples;           /* accepted ni_step calls since ni_init */
    double path_speed;      /* m/s: the paced path's speed (0 with speed_limit = 0: the path is the nominal one) */
    /* Diagnostics of the last accepted step. */
    double index;           /* m(q; u) */
    double cond_ja;         /* cond(J_a) */
    double cond_linv;       /* cond(J M^-1 J^T) */
    double force_norm;      /* |force_read| (N) */
    double force_read[NI_TASK_DIM];   /* N: the force the switch read (after bias, noise, filter, quantisation, delay) */
    double tau_computed[NI_N_JOINTS]; /* N m: the law's torque of this sample (tau_out is it control_delay samples on) */
    /* Private: kernel work arrays, fixed size (no heap). */
    unsigned magic;
    double par_[NI_PAR_SIZE];
    double mem_[NI_MEM_SIZE];
    double zeros_[NI_TASK_DIM];
    double mem_next_[NI_MEM_SIZE];
    double diag_[NI_DIAG_SIZE];
    double tau_[NI_N_JOINTS];
    const double *arg_[NI_SZ_ARG];
    double *res_[NI_SZ_RES];
    int iw_[NI_SZ_IW];
    double w_[NI_SZ_W];
} ni_state;

/* Check params and q0 (n joint angles, rad) and reset the memory: u = v (the wall normal for
 * NI_STRATEGY_NORMAL), not impacted, the low-pass settled on params.bias (no contact at the
 * start), both delay lines empty, no sample yet. Returns NI_OK or an error code. */
int ni_init(ni_state *state, const ni_params *params, const double q0[NI_N_JOINTS]);

/* One control sample at time t (s since the start of the path): joint angles q (rad),
 * velocities qd (rad/s), contact force f_sensed (N, base frame, the force the environment
 * exerts on the tool point: the sensor's reading on a robot, the true force in a replay of a
 * simulation), and noise: NI_TASK_DIM unit-variance samples scaled by params.noise_std (NULL:
 * zeros; on a robot pass NULL). Writes the joint torques to apply, tau_out (N m): the law's
 * torque of params.control_delay samples ago (of the first sample while fewer have passed).
 * Returns NI_OK, or an error code with tau_out = 0 and the state unchanged. */
int ni_step(ni_state *state, const ni_params *params, double t, const double q[NI_N_JOINTS],
            const double qd[NI_N_JOINTS], const double f_sensed[NI_TASK_DIM],
            const double noise[NI_TASK_DIM], double tau_out[NI_N_JOINTS]);

/* Tool-point position p(q) (m, base frame), e.g. to check frames. Returns a status code. */
int ni_forward_kinematics(ni_state *state, const double q[NI_N_JOINTS], double p_out[NI_TASK_DIM]);

/* A short English description of a status code (a static string). */
const char *ni_status_string(int status);

#ifdef __cplusplus
}
#endif

#endif /* NULLIMPACT_CONTROLLER_H */
