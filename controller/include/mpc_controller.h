/*
 * mpc_controller.h: C interface of the MPC shared controller (Rust crate
 * `controller`, feature `capi`, source controller/src/capi.rs).
 *
 * Build the static library with
 *     cargo rustc -p controller --lib --release --features capi --crate-type staticlib
 * and link target/release/libcontroller.a; on Linux add -lpthread -ldl -lm.
 * On x86-64 Linux this workspace builds for x86-64-v3 (AVX2, FMA; see
 * .cargo/config.toml); prefix RUSTFLAGS= for a CPU without them.
 *
 * Memory: the caller owns everything. The workspace is an opaque block of
 * MPC_WORKSPACE_SIZE bytes aligned to MPC_WORKSPACE_ALIGN (for example a
 * static buffer, see mpc_workspace_t below); mpc_init initializes it in
 * place and nothing is allocated on either side. The horizon capacity is
 * fixed at MPC_HORIZON_CAPACITY. The ESDF table is borrowed, not copied:
 * its bytes must stay valid and unchanged as long as the workspace is used.
 *
 * Errors: every function returns an mpc_status_t code, MPC_OK = 0. Pointers
 * are checked for null, lengths and codes are validated, and the library
 * never unwinds into C. When mpc_solve fails it still writes a safe command
 * (the previous command decelerated within the acceleration limit, or zero
 * velocity when the workspace or input is unusable).
 *
 * Threads: a workspace must not be used by two threads at once; separate
 * workspaces are independent.
 *
 * The numbers below are checked against the Rust layout by the Rust tests
 * (capi::tests) and by the C example (examples/c/closed_loop.c); update
 * them together with the library.
 */
#ifndef MPC_CONTROLLER_H
#define MPC_CONTROLLER_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Largest prediction horizon N_p of this interface. */
#define MPC_HORIZON_CAPACITY 40
/* Most collision spheres in an mpc_robot_t. */
#define MPC_MAX_SPHERES 16
/* Bytes of the opaque workspace: 1.25 MiB reserved so that the ABI stays
 * stable while the solver's storage changes (1179920 bytes are used,
 * nearly all of it QP storage). */
#define MPC_WORKSPACE_SIZE 1310720
/* Alignment the workspace memory needs. */
#define MPC_WORKSPACE_ALIGN 8

/* Status codes returned by every function. */
typedef enum mpc_status {
    MPC_OK = 0,
    MPC_ERROR_NULL_POINTER = 1,
    MPC_ERROR_WORKSPACE_TOO_SMALL = 2,
    MPC_ERROR_WORKSPACE_MISALIGNED = 3,
    MPC_ERROR_NOT_INITIALIZED = 4,
    MPC_ERROR_INVALID_ROBOT = 5,
    MPC_ERROR_INVALID_ESDF = 6,
    MPC_ERROR_INVALID_PARAMS = 7,
    MPC_ERROR_NON_FINITE_INPUT = 8,
    MPC_ERROR_STATE_OUTSIDE_LIMITS = 9,
    MPC_ERROR_STARTS_IN_COLLISION = 10,
    MPC_ERROR_ESDF_DOES_NOT_COVER_ROBOT = 11,
    MPC_ERROR_NUMERICAL_OVERFLOW = 12,
    MPC_ERROR_NO_REPORT = 13,
    MPC_ERROR_INTERNAL = 14
} mpc_status_t;

/* How a solve ended (mpc_report_t.solve_status). Every value except
 * MPC_SOLVE_NOT_SOLVED comes with a usable solver command. */
typedef enum mpc_solve_status {
    MPC_SOLVE_CONVERGED = 0,
    MPC_SOLVE_ITERATION_LIMIT = 1,
    MPC_SOLVE_TIME_BUDGET = 2,
    MPC_SOLVE_QP_FAILURE = 3,
    MPC_SOLVE_LINE_SEARCH_FAILURE = 4,
    MPC_SOLVE_NOT_SOLVED = 5,
    /* The time budget ran out in the first QP: the command is zero at
     * rest, else the last plan advanced by one sample (never twice in a
     * row), else the previous command one acceleration step slower per
     * joint (braking). */
    MPC_SOLVE_BUDGET_FALLBACK = 6
} mpc_solve_status_t;

/* Why a QP subproblem failed (mpc_report_t.qp_failure). */
typedef enum mpc_qp_failure {
    MPC_QP_NONE = 0,
    MPC_QP_ITERATION_LIMIT = 1,
    MPC_QP_INFEASIBLE = 2,
    MPC_QP_NOT_CONVEX = 3
} mpc_qp_failure_t;

/* Link codes of mpc_sphere_t.link. */
#define MPC_LINK_CARRIAGE 0u /* moved by the rail joint q1 */
#define MPC_LINK_ARM 1u      /* turned by q2 */
#define MPC_LINK_C_ARM 2u    /* turned by q3 */

/* A collision sphere rigidly attached to a link. */
typedef struct mpc_sphere {
    uint32_t link;     /* MPC_LINK_* */
    uint32_t reserved; /* padding, ignored */
    double offset[3];  /* along, left (m) in the link frame; height (m) */
    double radius;     /* m */
} mpc_sphere_t;

/* The robot model (mirror of the Rust RobotModel). Units m, rad, s. */
typedef struct mpc_robot {
    double rail_origin[2];      /* world (x, y) where q1 = 0 */
    double rail_angle;          /* rail direction from the world x axis */
    double arm_length;          /* q2 axis to q3 axis */
    double c_arm_reach;         /* q3 axis to the isocentre (end-effector) */
    double position_min[3];     /* joint limits */
    double position_max[3];
    double velocity_max[3];     /* symmetric bounds */
    double acceleration_max[3];
    double jerk_max[3];
    double ee_velocity_max[3];  /* end-effector box: x-dot, y-dot, theta-dot */
    double sample_time;         /* Ts */
    uint32_t sphere_count;      /* 1..MPC_MAX_SPHERES */
    uint32_t reserved;          /* padding, ignored */
    mpc_sphere_t spheres[MPC_MAX_SPHERES];
} mpc_robot_t;

/* The tuning parameters xi = [Np, Nc, Qx, Qy, Qtheta, c1, c2] and alpha. */
typedef struct mpc_params {
    uint32_t prediction_horizon; /* Np, 1..MPC_HORIZON_CAPACITY */
    uint32_t control_horizon;    /* Nc, 1..Np */
    double tracking_weights[3];  /* Q diagonal, positive */
    double barrier_scale;        /* c1, positive */
    double barrier_steepness;    /* c2, positive (1/m) */
    double blending;             /* alpha in [0, 1] */
} mpc_params_t;

/* The tunable numbers beyond xi and alpha: the barrier offset and the
 * solver settings that trade compute time against solution quality
 * (mpc_default_solver_tuning gives the defaults). */
typedef struct mpc_solver_tuning {
    uint32_t max_sqp_iterations; /* SQP iteration cap, >= 1 (default 30) */
    uint32_t max_qp_iterations;  /* iteration cap of each QP, >= 1 (default 500) */
    double barrier_offset;       /* c3 - r_cs in m, within +-1 (default 0) */
    double soft_penalty;         /* L1 penalty rho of the soft rows, > 0 (default 1e4) */
    double regularization;       /* Levenberg-Marquardt floor, >= 0 (default 1e-8) */
    double qp_tolerance;         /* optimality tolerance of each QP, > 0 (default 1e-10) */
    double kkt_tolerance;        /* KKT tolerance of the SQP, > 0 (default 1e-5) */
} mpc_solver_tuning_t;

/* Measurement and user input of one control step. */
typedef struct mpc_input {
    double q[3];                       /* measured joint positions */
    double reference_velocity[3];      /* user's end-effector velocity */
    double previous_command[3];        /* command applied last step */
    double command_before_previous[3]; /* command applied the step before */
} mpc_input_t;

/* What the last mpc_solve did. */
typedef struct mpc_report {
    int32_t result;          /* the mpc_status_t that mpc_solve returned */
    int32_t solve_status;    /* mpc_solve_status_t */
    int32_t qp_failure;      /* mpc_qp_failure_t */
    uint32_t error_index;    /* joint or sphere an error names, else 0 */
    uint32_t sqp_iterations; /* QP subproblems solved */
    uint32_t qp_iterations;  /* total QP iterations */
    double cost;             /* NLP cost (NaN when not solved) */
    double kkt_residual;     /* NaN when not solved */
    double max_constraint_violation; /* natural units; NaN when not solved */
    uint32_t command_clamped; /* 1 if clamped into the velocity box (a bug) */
    uint32_t reserved;        /* always 0 */
} mpc_report_t;

/* A correctly sized and aligned workspace, e.g.
 *     static mpc_workspace_t workspace;
 * Pass &workspace and sizeof workspace to mpc_init. */
typedef struct mpc_workspace {
    _Alignas(MPC_WORKSPACE_ALIGN) unsigned char bytes[MPC_WORKSPACE_SIZE];
} mpc_workspace_t;

#if defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L
_Static_assert(sizeof(mpc_sphere_t) == 40, "mpc_sphere_t layout");
_Static_assert(offsetof(mpc_sphere_t, offset) == 8, "mpc_sphere_t layout");
_Static_assert(sizeof(mpc_robot_t) == 840, "mpc_robot_t layout");
_Static_assert(offsetof(mpc_robot_t, sample_time) == 184, "mpc_robot_t layout");
_Static_assert(offsetof(mpc_robot_t, sphere_count) == 192, "mpc_robot_t layout");
_Static_assert(offsetof(mpc_robot_t, spheres) == 200, "mpc_robot_t layout");
_Static_assert(sizeof(mpc_params_t) == 56, "mpc_params_t layout");
_Static_assert(offsetof(mpc_params_t, tracking_weights) == 8, "mpc_params_t layout");
_Static_assert(sizeof(mpc_solver_tuning_t) == 48, "mpc_solver_tuning_t layout");
_Static_assert(offsetof(mpc_solver_tuning_t, barrier_offset) == 8, "mpc_solver_tuning_t layout");
_Static_assert(offsetof(mpc_solver_tuning_t, kkt_tolerance) == 40, "mpc_solver_tuning_t layout");
_Static_assert(sizeof(mpc_input_t) == 96, "mpc_input_t layout");
_Static_assert(sizeof(mpc_report_t) == 56, "mpc_report_t layout");
_Static_assert(offsetof(mpc_report_t, cost) == 24, "mpc_report_t layout");
_Static_assert(offsetof(mpc_report_t, command_clamped) == 48, "mpc_report_t layout");
#endif

/*
 * Initializes `workspace` (workspace_size bytes, at least MPC_WORKSPACE_SIZE,
 * aligned to MPC_WORKSPACE_ALIGN) for `robot` and the ESDF table `esdf`
 * (esdf_len bytes, the table format of controller/src/esdf.rs, checked
 * including its CRC). Parameters start at the paper's baseline. The table
 * is borrowed: keep it alive and unchanged while the workspace is used.
 * On error the workspace is marked uninitialized.
 * Returns MPC_OK, MPC_ERROR_NULL_POINTER, MPC_ERROR_WORKSPACE_TOO_SMALL,
 * MPC_ERROR_WORKSPACE_MISALIGNED, MPC_ERROR_INVALID_ROBOT or
 * MPC_ERROR_INVALID_ESDF.
 */
int32_t mpc_init(void *workspace, size_t workspace_size, const mpc_robot_t *robot,
                 const uint8_t *esdf, size_t esdf_len);

/*
 * Validates and sets the parameters (nothing is clamped) and forgets the
 * warm start. On MPC_ERROR_INVALID_PARAMS the old parameters stay.
 */
int32_t mpc_set_params(void *workspace, const mpc_params_t *params);

/* Writes the parameters in use. */
int32_t mpc_get_params(void *workspace, mpc_params_t *out_params);

/*
 * Validates and sets the barrier offset and the solver's tunable settings
 * and forgets the warm start; the time budget stays. On
 * MPC_ERROR_INVALID_PARAMS the old values stay.
 */
int32_t mpc_set_solver_tuning(void *workspace, const mpc_solver_tuning_t *tuning);

/* Writes the barrier offset and solver settings in use. */
int32_t mpc_get_solver_tuning(void *workspace, mpc_solver_tuning_t *out_tuning);

/* Writes the defaults that mpc_init sets. Needs no workspace. */
int32_t mpc_default_solver_tuning(mpc_solver_tuning_t *out_tuning);

/* Writes the paper's baseline parameters (paper_tuned == 0) or its tuned
 * set (paper_tuned != 0). Needs no workspace. */
int32_t mpc_paper_params(int32_t paper_tuned, mpc_params_t *out_params);

/*
 * Computes the next joint-velocity command into out_command[0..2].
 * MPC_OK: the solver's command (see mpc_last_report for convergence).
 * Any other code: the safe command was written instead. Only a null
 * out_command leaves nothing written.
 */
int32_t mpc_solve(void *workspace, const mpc_input_t *input, double *out_command);

/* Writes the report of the last mpc_solve; MPC_ERROR_NO_REPORT before any. */
int32_t mpc_last_report(void *workspace, mpc_report_t *out_report);

/* Forgets the warm start, e.g. after the robot was moved by hand. */
int32_t mpc_reset_warm_start(void *workspace);

/* A monotonic clock: nanoseconds since any fixed origin. */
typedef uint64_t (*mpc_clock_fn)(void *user);

/*
 * Gives every later mpc_solve a wall-time budget of budget_ns, measured
 * with clock(user): the solve stops before an iteration that would
 * overrun, and where no step fits answers with MPC_SOLVE_BUDGET_FALLBACK
 * (zero at rest, else the last plan advanced one sample, never twice in a
 * row). budget_ns == 0 or a NULL clock removes the budget. The clock is
 * called from the thread that calls mpc_solve, must be monotonic and must
 * not unwind.
 */
int32_t mpc_set_time_budget(void *workspace, uint64_t budget_ns, mpc_clock_fn clock,
                            void *user);

/* MPC_WORKSPACE_SIZE and MPC_WORKSPACE_ALIGN of the linked library, to
 * check this header against it at run time. */
size_t mpc_workspace_size(void);
size_t mpc_workspace_align(void);

#ifdef __cplusplus
}
#endif

#endif /* MPC_CONTROLLER_H */
