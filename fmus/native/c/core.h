/* railcosim native FMUs: the instance shared by every model and both FMI versions.
 *
 * Every railcosim FMU is a linear subsystem s' = A s + B u with outputs y = g(s, u, t)
 * (physics/subsystems.py). A model file (bogie.c, circuit.c, body.c, excitation.c) defines
 * `ModelData`, then includes this header and implements the four model_* functions below;
 * core.c does the rest (parameters, exact stepping, FMU state) and fmi2.c / fmi3.c map it to
 * the FMI API. Everything is compiled as one translation unit (the generated fmu.c), after the
 * generated config.h, which gives the variable layout from the Python declarations in fmus/.
 */
#ifndef RAILCOSIM_CORE_H
#define RAILCOSIM_CORE_H

#include <stddef.h>

#define RC_MESSAGE 2048
/* Core functions a wrapper may not call (FMI 3 has no input derivatives, FMI 2 no arrays): no warning. */
#if defined(__GNUC__) || defined(__clang__)
#define RC_API static __attribute__((unused))
#else
#define RC_API static
#endif
#define RC_CACHE 8
/* Zero-length arrays are not C: a model without inputs still gets one slot. */
#define RC_SLOTS(n) ((n) > 0 ? (n) : 1)

typedef enum { RC_OK = 0, RC_WARNING = 1, RC_DISCARD = 2, RC_ERROR = 3, RC_FATAL = 4 } RcStatus;

/* FMI's states of a co-simulation instance (bits, so that a function's allowed states are a mask).
 * There is no separate error state: a refused call changes nothing (see rc_allowed in core.c). */
typedef enum {
    RC_INSTANTIATED = 1,  /* after Instantiate or Reset: parameters, inputs, SetupExperiment */
    RC_INITIALIZATION = 2, /* between EnterInitializationMode and ExitInitializationMode */
    RC_STEP = 4,          /* FMI 2 stepComplete, FMI 3 Step Mode: DoStep */
    RC_TERMINATED = 8     /* after Terminate: values can be read, nothing stepped */
} RcState;
#define RC_ANY_STATE (RC_INSTANTIATED | RC_INITIALIZATION | RC_STEP | RC_TERMINATED)

/* Where messages go: the FMI wrapper forwards them to the importer's logger. */
typedef void (*RcLogger)(void *environment, const char *instance, RcStatus status, const char *category,
                         const char *message);

/* Exact step matrices of one step size: Phi (n x n) and [Gamma0 Gamma1 Gamma2] (n x 3 m). */
typedef struct {
    double key;
    unsigned long used;
    double phi[RC_SLOTS(MAX_STATES * MAX_STATES)];
    double gamma[RC_SLOTS(MAX_STATES * 3 * N_INPUTS)];
} RcStepEntry;

/* What a run depends on besides the model: parameters, inputs, time, state. An FMU state
 * (RcSnapshot, core.c) holds the same fields. */
#define RC_RUN_FIELDS \
    double real[RC_SLOTS(N_REAL_PARAMETERS)]; \
    int boolean[RC_SLOTS(N_BOOL_PARAMETERS)]; \
    char *string[RC_SLOTS(N_STRING_PARAMETERS)]; \
    /* rows of one block: the inputs at the instance's time (what outputs are computed from), their \
     * first and second time derivatives over the next step, and the values the importer set (where \
     * an FMI 2 step starts from; see rc_do_step) */ \
    double input[4 * RC_SLOTS(N_INPUTS)]; \
    double time; \
    int n_states; \
    double state[RC_SLOTS(MAX_STATES)];

typedef struct RcInstance {
    char name[256];
    RcLogger logger;
    void *logger_environment;
    unsigned log_mask; /* bit i: messages of LOG_CATEGORIES[i] (config.h) are sent */
    int mode;          /* an RcState: where FMI's state machine is */
    int stale;       /* parameters changed since model_build */
    int failed;      /* model_build refused the parameters */
    /* FMI 2 (fmi2SetRealInputDerivatives): derivatives apply to the next step only and a step starts
     * from the values the importer set; 0 (FMI 3, whose rates are input variables): the polynomial
     * continues from step to step (rc_do_step) */
    int one_step_derivatives;

    RC_RUN_FIELDS
    double A[RC_SLOTS(MAX_STATES * MAX_STATES)];
    double B[RC_SLOTS(MAX_STATES * N_INPUTS)];

    double output[RC_SLOTS(N_OUTPUTS)];
    int output_valid;

    RcStepEntry cache[RC_CACHE];
    int cache_count;
    int last; /* cache slot of the previous step, -1 if none */
    unsigned long tick;
    double last_step; /* the exact step size of `last` (the common case: the same step again) */

    ModelData data;
} RcInstance;

/* Row views of the input block. */
#define RC_U(c) ((c)->input)
#define RC_RATE(c) ((c)->input + RC_SLOTS(N_INPUTS))
#define RC_RATE2(c) ((c)->input + 2 * RC_SLOTS(N_INPUTS))
#define RC_SET(c) ((c)->input + 3 * RC_SLOTS(N_INPUTS))

/* --- implemented by each model file ------------------------------------------------------- */
/* Build the physics from the parameters: set n_states, A, B and ModelData; return RC_OK, or
 * RC_ERROR after rc_log(c, RC_ERROR, ...) naming the parameter and its value. */
static RcStatus model_build(RcInstance *c);
/* Outputs (N_OUTPUTS, in the declared order) from state, inputs and time. */
static void model_outputs(const RcInstance *c, double *y);
/* d outputs / d inputs at the current state and inputs (feedthrough), N_OUTPUTS x N_INPUTS row-major. */
static void model_output_jacobian(const RcInstance *c, double *jacobian);
/* Release what model_build allocated in ModelData (may be called without a build). */
static void model_free(RcInstance *c);

/* --- provided by core.c -------------------------------------------------------------------- */
static void rc_log(const RcInstance *c, RcStatus status, const char *format, ...);
/* 1 if the instance's mode is one of `allowed` (an RcState mask); else log "<function>: Illegal call sequence", 0. */
RC_API int rc_allowed(const RcInstance *c, int allowed, const char *function);
/* SetDebugLogging: categories (none: all) on or off; RC_ERROR for an unknown one, changing nothing. */
RC_API RcStatus rc_set_debug_logging(RcInstance *c, int on, size_t n, const char *const categories[],
                                     const char *function);
static int rc_finite(double x);
/* Log "<Model> '<instance>': invalid parameter <name> = <value>: <reason>" and return RC_ERROR. */
RC_API RcStatus rc_invalid(const RcInstance *c, const char *name, double value, const char *reason);
RC_API RcStatus rc_invalid_text(const RcInstance *c, const char *name, const char *value, const char *reason);
/* Solve a x = b (n x n, nrhs right-hand sides, row-major; both overwritten); 0, or -1 if singular. */
static int rc_solve(int n, double *a, double *b, int nrhs);

#define RC_PI 3.14159265358979323846 /* M_PI is not C99 */

#endif
