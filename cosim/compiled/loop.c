/* The compiled stepping loop of railcosim's master (railcosim.cosim.compiled).
 *
 * It takes blocks of fixed macro steps of Jacobi or Gauss-Seidel coupling on FMI 2.0 FMUs and on
 * in-process slaves that describe their linear step (railcosim's): per step the extrapolation of
 * the coupled signals, the gathers into every slave's inputs, the fmi2SetReal / fmi2DoStep /
 * fmi2GetReal calls (timed and counted) or the in-process step, Gauss-Seidel's interpolation
 * of the values produced within the step, the history of the communication points and the
 * divergence bound. Every operation is the one the Python loop makes (cosim/coupling.py), in the
 * same order and with the same arithmetic, element by element: compiled without floating-point
 * contraction (-ffp-contract=off) the two loops give the same values to the last bit.
 *
 * What needs more than this loop (rejected steps, iterations, manipulators, observers that do not
 * take blocks, slaves without a binding) stays in Python; the observers process each block
 * afterwards from what the loop stores per step (the outputs and the inputs).
 *
 * Called through ctypes.PyDLL (the caller holds the GIL, which a pythonfmu FMU takes for every call
 * anyway, re-entrantly, PyGILState_Ensure) or ctypes.CDLL (released, for compiled FMUs). A block ends
 * early, after the step in progress, when *stop becomes non-zero (set by the interrupt watchdog's
 * thread on a signal: Python's handlers run in the main thread only between blocks) or the clock
 * passes the deadline; ``progress`` tells that thread how many steps are stored, so that it can
 * record them while a step hangs.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

typedef int (*set_real_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_t)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_t)(void *, double, double, int);
typedef int (*set_derivatives_t)(void *, const unsigned int *, size_t, const int *, const double *);
/* numpy's own BLAS (the library and symbols numpy's dot calls): ILP64 (64-bit integers) or LP64 */
typedef void (*dgemv64_t)(int, int, int64_t, int64_t, double, const double *, int64_t, const double *, int64_t,
                          double, double *, int64_t);
typedef double (*ddot64_t)(int64_t, const double *, int64_t, const double *, int64_t);
typedef void (*dgemv32_t)(int, int, int, int, double, const double *, int, const double *, int, double, double *,
                          int);
typedef double (*ddot32_t)(int, const double *, int, const double *, int);

enum { ROW_MAJOR = 101, NO_TRANS = 111 }; /* CblasRowMajor, CblasNoTrans */
enum { FMU = 0, LINEAR = 1, SOURCE = 2 };  /* SlaveC.kind */

/* One slave: an FMU instance, or an in-process railcosim slave. Mirrors
 * railcosim.cosim.compiled.structures.SlaveC field for field. */
typedef struct {
    int64_t kind;
    void *component;
    set_real_t set_real;
    get_real_t get_real;
    do_step_t do_step;
    /* inputs: gathered from coef at ``take`` into ``inputs`` (the slave's part of the master's array) */
    int64_t n_take;
    const int64_t *take;
    double *inputs;
    /* fmi2SetReal batches by companion level 0, 1, 2 (values only, + rates, + second derivatives) */
    const unsigned int *in_refs[3];
    int64_t in_size[3];
    int64_t held_level; /* the companions the FMU may hold non-zero (FmuBinding.held_level) */
    /* an FMU that interpolates its inputs (canInterpolateInputs): the values by fmi2SetReal (batch 0),
     * then their derivatives of order 1 and 2 by fmi2SetRealInputDerivatives, as the level needs */
    set_derivatives_t set_derivatives; /* NULL: rate companions or held inputs (batches 0..2) */
    const unsigned int *derivative_refs[2];
    const int *derivative_orders[2];
    const double *derivative_values[2];
    int64_t n_derivatives;
    /* fmi2GetReal readers: [0] the connected outputs, [1] those and the recorded ones */
    const unsigned int *out_refs[2];
    int64_t out_size[2];
    double *out_values[2];        /* into Y directly, or a buffer scattered to Y[scatter] */
    int64_t n_scatter[2];
    const int64_t *scatter[2];
    /* Gauss-Seidel: the produced signals a later slave reads (interpolate_produced), their outputs in Y */
    int64_t n_plan;
    const int64_t *plan_signals;
    const int64_t *plan_sources;
    double call_time; /* s */
    int64_t calls;
    /* LINEAR (an in-process slave's lean protocol, railcosim.fmus.inprocess.LeanStepping): the vector
     * z = [s, u, u', u''], one product z(t + h) = E z(t) per step, the outputs by the quadratic map
     * y = L x + W ((P x) * (Q x)) of x = z[:n_x] (physics.subsystems.QuadraticMap), each product by
     * numpy's own BLAS function, as numpy's dot makes it */
    double *z, *z_next;
    int64_t n_z, n_states, n_x;
    const double *transition;       /* n_z x n_z */
    const int64_t *columns;         /* where each of the n_take inputs goes in z[n_states:] */
    const double *stacked;          /* [L; P; Q], (n_out + 2 n_products) x n_x */
    const double *weights;          /* W, n_out x n_products */
    double *map_buffer;             /* n_out + 2 n_products */
    double *products;               /* n_products */
    double *output_buffer;          /* n_out: the slave's own output vector */
    int64_t n_out, n_products;
    double *y_out;                  /* the slave's outputs in Y */
    /* SOURCE (no state, no inputs): its outputs after each step, computed in Python, K x n_out */
    const double *source_block;
    /* LINEAR: the map's tail rows (QuadraticMap.tail), the last n_tail outputs = tail x (n_tail x n_x) */
    const double *tail;
    int64_t n_tail;
} SlaveC;

/* The run. Mirrors railcosim.cosim.compiled.structures.PlanC. */
typedef struct {
    int64_t n_slaves;
    SlaveC *slaves;
    int64_t gauss_seidel;     /* 0: Jacobi, 1: Gauss-Seidel in ``sequence`` */
    const int64_t *sequence;
    int64_t order;            /* extrapolation order p */
    int64_t n_signals;
    int64_t n_y;
    int64_t n_inputs;
    double *Y;
    double *inputs;
    double *coef;             /* [value | rate | rate2] */
    const double *offsets;
    double *history;          /* 3 x n_signals, newest first */
    double *history_times;    /* 3, newest first */
    int64_t history_count;
    const int64_t *source_index;
    double *scale;
    double limit;             /* the divergence guard's bound */
    /* per step of the block */
    const double *times;      /* K + 1 communication points */
    const uint8_t *recording; /* K flags */
    double *y_block;          /* K x n_y */
    double *inputs_block;     /* K x n_inputs */
    /* how a block ended early */
    int64_t failed_slave;
    int64_t failed_function;  /* 0 fmi2SetReal, 1 fmi2DoStep, 2 fmi2GetReal, 3 fmi2SetRealInputDerivatives */
    int64_t failed_status;
    /* numpy's BLAS for LINEAR slaves */
    int64_t blas_ilp64;
    void *dgemv;
    void *ddot;
    /* set from another thread (the interrupt watchdog): non-zero ends the block after the step in
     * progress; NULL: none */
    const volatile int64_t *stop;
    /* CLOCK_MONOTONIC seconds after which the block ends after the step in progress (a slowed FMU) */
    double deadline;
    /* the steps of this block taken, accepted and stored so far: read from another thread (which
     * records them while a step hangs), so stored only once the step's values are */
    volatile int64_t progress;
} PlanC;

enum { DONE = 0, FMU_FAILED = 1, GUARD = 2, NOT_FINITE = 3 };

/* The FMU call running: slave index * 4 + the function (as failed_function), -1 when none. The crash
 * report (crash.c) reads it when the process crashes inside an FMU. */
volatile int64_t railcosim_calling = -1;

static inline double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts); /* what time.perf_counter reads on Linux */
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Coupling.extrapolate: the polynomial through the last order + 1 points, at the newest one. */
static void extrapolate(PlanC *p) {
    const int64_t n = p->n_signals;
    int64_t order = p->order < p->history_count - 1 ? p->order : p->history_count - 1;
    double *value = p->coef, *rate = p->coef + n, *rate2 = p->coef + 2 * n;
    const double *h0 = p->history, *h1 = p->history + n, *h2 = p->history + 2 * n, *t = p->history_times;
    for (int64_t i = 0; i < n; i++) value[i] = h0[i] + p->offsets[i];
    if (order <= 0) {
        for (int64_t i = 0; i < 2 * n; i++) rate[i] = 0.0;
        return;
    }
    const double inverse01 = 1.0 / (t[0] - t[1]);
    for (int64_t i = 0; i < n; i++) rate[i] = (h0[i] - h1[i]) * inverse01;
    if (order == 1) {
        for (int64_t i = 0; i < n; i++) rate2[i] = 0.0;
        return;
    }
    const double d12 = t[1] - t[2], inverse02 = 1.0 / (t[0] - t[2]), d01 = t[0] - t[1];
    for (int64_t i = 0; i < n; i++) {
        const double f12 = (h1[i] - h2[i]) / d12;
        double r2 = (rate[i] - f12) * inverse02;
        rate[i] = rate[i] + r2 * d01;
        rate2[i] = r2 * 2.0;
    }
}

/* Coupling.interpolate_produced: the plan's signals through their new outputs at t + h. */
static void interpolate_produced(PlanC *p, const SlaveC *s, double h) {
    const int64_t n = p->n_signals;
    int64_t points = p->history_count < p->order ? p->history_count : p->order;
    double *coef = p->coef;
    const double *h0 = p->history, *h1 = p->history + n;
    if (points == 0) {
        for (int64_t k = 0; k < s->n_plan; k++) {
            const int64_t c = s->plan_signals[k];
            coef[c] = p->Y[s->plan_sources[k]] + p->offsets[c];
        }
        return;
    }
    if (points == 1) {
        const double inverse = 1.0 / h;
        for (int64_t k = 0; k < s->n_plan; k++) {
            const int64_t c = s->plan_signals[k];
            coef[n + c] = (p->Y[s->plan_sources[k]] - h0[c]) * inverse;
        }
        return;
    }
    /* Coupling._lagrange_weights */
    const double d1 = h, d2 = p->history_times[0] - p->history_times[1];
    const double d02 = d1 + d2;
    const double a0 = d2 / (d1 * d02), a1 = (d1 - d2) / (d1 * d2), a2 = -d1 / (d02 * d2);
    const double b0 = 2.0 / (d1 * d02), b1 = -2.0 / (d1 * d2), b2 = 2.0 / (d02 * d2);
    for (int64_t k = 0; k < s->n_plan; k++) {
        const int64_t c = s->plan_signals[k];
        const double e = p->Y[s->plan_sources[k]], v0 = h0[c], v1 = h1[c];
        const double r = a0 * e + a1 * v0;
        const double r2 = b0 * e + b1 * v0;
        coef[n + c] = r + a2 * v1;
        coef[2 * n + c] = r2 + b2 * v1;
    }
}

/* Coupling.record_history at the end of a step. */
static void record_history(PlanC *p, double t_end) {
    const int64_t n = p->n_signals;
    double *h0 = p->history, *h1 = p->history + n, *h2 = p->history + 2 * n;
    memcpy(h2, h1, (size_t)n * sizeof(double));
    memcpy(h1, h0, (size_t)n * sizeof(double));
    for (int64_t i = 0; i < n; i++) h0[i] = p->Y[p->source_index[i]];
    p->history_times[2] = p->history_times[1];
    p->history_times[1] = p->history_times[0];
    p->history_times[0] = t_end;
    if (p->history_count < 3) p->history_count++;
    for (int64_t i = 0; i < n; i++) { /* np.maximum: NaN wins */
        const double a = fabs(h0[i]), s = p->scale[i];
        p->scale[i] = (isnan(a) || isnan(s)) ? NAN : (a > s ? a : s);
    }
}

/* y = A x with numpy's arguments (cblasfuncs.c: C-contiguous A, row-major, lda = max(columns, 1)) */
static void gemv(const PlanC *p, int64_t rows, int64_t columns, const double *a, const double *x, double *y) {
    const int64_t lda = columns > 1 ? columns : 1;
    if (p->blas_ilp64)
        ((dgemv64_t)p->dgemv)(ROW_MAJOR, NO_TRANS, rows, columns, 1.0, a, lda, x, 1, 0.0, y, 1);
    else
        ((dgemv32_t)p->dgemv)(ROW_MAJOR, NO_TRANS, (int)rows, (int)columns, 1.0, a, (int)lda, x, 1, 0.0, y, 1);
}

static double dot(const PlanC *p, int64_t n, const double *x) {
    if (p->blas_ilp64) return ((ddot64_t)p->ddot)(n, x, 1, x, 1);
    return ((ddot32_t)p->ddot)((int)n, x, 1, x, 1);
}

/* LeanStepping.lean_push: the inputs, rates and second derivatives into z's input block */
static void push_linear(SlaveC *s) {
    const double begin = now();
    double *block = s->z + s->n_states;
    for (int64_t k = 0; k < s->n_take; k++) block[s->columns[k]] = s->inputs[k];
    s->call_time += now() - begin;
    s->calls++;
}

/* LeanStepping.lean_step (with do_step's test): NOT_FINITE, the state unchanged, where the FMU's own
 * do_step refuses the step (it logs why) */
static int step_linear(const PlanC *p, SlaveC *s) {
    const double begin = now();
    int status = DONE;
    if (s->kind == LINEAR) {
        gemv(p, s->n_z, s->n_z, s->transition, s->z, s->z_next);
        /* RailcosimSlave.do_step's test: a sum of squares that is not finite (a NaN, an inf, or values
         * beyond 1e154), then every element; a huge but finite state still steps */
        int finite = isfinite(dot(p, s->n_z, s->z_next));
        if (!finite) {
            finite = 1;
            for (int64_t j = 0; j < s->n_z && finite; j++) finite = isfinite(s->z_next[j]);
        }
        if (finite)
            memcpy(s->z, s->z_next, (size_t)s->n_z * sizeof(double));
        else
            status = NOT_FINITE;
    }
    s->call_time += now() - begin;
    s->calls++;
    return status;
}

/* LeanStepping.lean_pull: the outputs at the new time (QuadraticMap.__call__) into Y */
static void pull_linear(const PlanC *p, SlaveC *s, int64_t k) {
    const double begin = now();
    const int64_t n_out = s->n_out, n_p = s->n_products;
    double *y = s->output_buffer;
    if (s->kind == SOURCE) {
        memcpy(y, s->source_block + k * n_out, (size_t)n_out * sizeof(double));
    } else {
        double *buffer = s->map_buffer;
        const int64_t n_head = n_out - s->n_tail; /* the outputs before the tail */
        gemv(p, n_head + 2 * n_p, s->n_x, s->stacked, s->z, buffer);
        if (n_p) {
            for (int64_t j = 0; j < n_p; j++) s->products[j] = buffer[n_head + j] * buffer[n_head + n_p + j];
            gemv(p, n_head, n_p, s->weights, s->products, y);
            for (int64_t j = 0; j < n_head; j++) y[j] = y[j] + buffer[j];
        } else {
            memcpy(y, buffer, (size_t)n_head * sizeof(double));
        }
        if (s->n_tail) gemv(p, s->n_tail, s->n_x, s->tail, s->z, y + n_head);
    }
    memcpy(s->y_out, y, (size_t)n_out * sizeof(double));
    s->call_time += now() - begin;
    s->calls++;
}

static int push(PlanC *p, SlaveC *s, int64_t *function) {
    if (s->n_take == 0) return 0;
    for (int64_t k = 0; k < s->n_take; k++) s->inputs[k] = p->coef[s->take[k]];
    if (s->kind != FMU) {
        push_linear(s);
        return 0;
    }
    const int64_t level = p->order < p->history_count - 1 ? p->order : p->history_count - 1;
    const int64_t top = level >= s->held_level ? level : s->held_level;
    s->held_level = level;
    const double begin = now();
    int status;
    *function = 0;
    railcosim_calling = (s - p->slaves) * 4;
    if (s->set_derivatives == NULL) {
        status = s->set_real(s->component, s->in_refs[top], (size_t)s->in_size[top], s->inputs);
    } else { /* FmuSlave._push_derivatives, timed and counted as one call as there */
        status = s->set_real(s->component, s->in_refs[0], (size_t)s->in_size[0], s->inputs);
        for (int64_t order = 1; order <= top && status <= 1; order++) {
            *function = 3;
            railcosim_calling = (s - p->slaves) * 4 + 3;
            status = s->set_derivatives(s->component, s->derivative_refs[order - 1], (size_t)s->n_derivatives,
                                        s->derivative_orders[order - 1], s->derivative_values[order - 1]);
        }
    }
    railcosim_calling = -1;
    s->call_time += now() - begin;
    s->calls++;
    return status;
}

static int step(SlaveC *s, double t, double h, int64_t *function, int64_t index) {
    const double begin = now();
    railcosim_calling = index * 4 + 1;
    const int status = s->do_step(s->component, t, h, 1);
    railcosim_calling = -1;
    s->call_time += now() - begin;
    s->calls++;
    *function = 1;
    return status;
}

static int pull(PlanC *p, SlaveC *s, int recording, int64_t *function) {
    const int64_t size = s->out_size[recording];
    if (size == 0) return 0;
    const double begin = now();
    railcosim_calling = (s - p->slaves) * 4 + 2;
    const int status = s->get_real(s->component, s->out_refs[recording], (size_t)size, s->out_values[recording]);
    railcosim_calling = -1;
    s->call_time += now() - begin;
    s->calls++;
    *function = 2;
    const int64_t *scatter = s->scatter[recording];
    for (int64_t k = 0; k < s->n_scatter[recording]; k++) p->Y[scatter[k]] = s->out_values[recording][k];
    return status;
}

/* The divergence guard's test (DivergenceGuard.step_complete): 0 when every |y| <= limit. */
static int beyond_limit(const PlanC *p) {
    double sum = 0.0;
    for (int64_t i = 0; i < p->n_y; i++) sum += p->Y[i] * p->Y[i];
    if (sum <= p->limit * p->limit) return 0;
    for (int64_t i = 0; i < p->n_y; i++)
        if (!(fabs(p->Y[i]) <= p->limit)) return 1; /* NaN too */
    return 0;
}

#define CHECK(call, slave_index)                      \
    do {                                              \
        const int status_ = (call);                   \
        if (status_ > 1) {                            \
            p->failed_slave = (slave_index);          \
            p->failed_function = function;            \
            p->failed_status = status_;               \
            *completed = k;                           \
            return FMU_FAILED;                        \
        }                                             \
    } while (0)

/* An in-process slave's step or pull, or an FMU's call checked as CHECK does. */
#define STEP(i)                                                     \
    do {                                                            \
        SlaveC *s_ = &p->slaves[i];                                 \
        if (s_->kind == FMU) {                                      \
            CHECK(step(s_, t, h, &function, i), i);                 \
        } else if (step_linear(p, s_) == NOT_FINITE) {              \
            p->failed_slave = (i);                                  \
            *completed = k;                                         \
            return NOT_FINITE;                                      \
        }                                                           \
    } while (0)
#define PULL(i)                                                     \
    do {                                                            \
        SlaveC *s_ = &p->slaves[i];                                 \
        if (s_->kind == FMU)                                        \
            CHECK(pull(p, s_, recording, &function), i);            \
        else                                                        \
            pull_linear(p, s_, k);                                  \
    } while (0)

/* Take the steps times[k] -> times[k + 1], k < n_steps (fewer, at least one, when *stop or the
 * deadline ends the block early: DONE with *completed < n_steps). Returns DONE, FMU_FAILED (the step that
 * failed is *completed, the call in failed_*), GUARD (step *completed - 1 went beyond the limit) or
 * NOT_FINITE (in step *completed, in-process slave failed_slave has a non-finite new state, which it
 * did not take: its own do_step decides). */
int railcosim_run_block(PlanC *p, int64_t n_steps, int64_t *completed) {
    int64_t function = 0;
    __atomic_store_n(&p->progress, 0, __ATOMIC_RELEASE);
    for (int64_t k = 0; k < n_steps; k++) {
        const double t = p->times[k], t_end = p->times[k + 1], h = t_end - t;
        const int recording = p->recording[k] ? 1 : 0;
        extrapolate(p);
        if (!p->gauss_seidel) {
            for (int64_t i = 0; i < p->n_slaves; i++) CHECK(push(p, &p->slaves[i], &function), i);
            for (int64_t i = 0; i < p->n_slaves; i++) STEP(i);
            for (int64_t i = 0; i < p->n_slaves; i++) PULL(i);
        } else {
            for (int64_t j = 0; j < p->n_slaves; j++) {
                const int64_t i = p->sequence[j];
                SlaveC *s = &p->slaves[i];
                CHECK(push(p, s, &function), i);
                STEP(i);
                PULL(i);
                if (s->n_plan) interpolate_produced(p, s, h);
            }
        }
        record_history(p, t_end);
        memcpy(p->y_block + k * p->n_y, p->Y, (size_t)p->n_y * sizeof(double));
        memcpy(p->inputs_block + k * p->n_inputs, p->inputs, (size_t)p->n_inputs * sizeof(double));
        if (beyond_limit(p)) {
            *completed = k + 1;
            return GUARD;
        }
        __atomic_store_n(&p->progress, k + 1, __ATOMIC_RELEASE); /* after the step's values are stored */
        if (k + 1 < n_steps && ((p->stop != NULL && *p->stop) || now() > p->deadline)) {
            *completed = k + 1;
            return DONE;
        }
    }
    *completed = n_steps;
    return DONE;
}

/* y = A x through gemv() above, for the check that it is numpy's dot to the last bit. */
void railcosim_gemv(int64_t ilp64, void *dgemv, int64_t rows, int64_t columns, const double *a, const double *x,
                    double *y) {
    PlanC p;
    memset(&p, 0, sizeof p);
    p.blas_ilp64 = ilp64;
    p.dgemv = dgemv;
    gemv(&p, rows, columns, a, x, y);
}

/* y[k] = A x[k] for n vectors (rows of x and y), each through gemv() above: numpy's dot of A by
 * each row, without a Python call per row (the energy monitor's residuals of a block). */
void railcosim_gemv_rows(int64_t ilp64, void *dgemv, int64_t rows, int64_t columns, const double *a,
                         int64_t n_vectors, const double *x, double *y) {
    PlanC p;
    memset(&p, 0, sizeof p);
    p.blas_ilp64 = ilp64;
    p.dgemv = dgemv;
    for (int64_t k = 0; k < n_vectors; k++) gemv(&p, rows, columns, a, x + k * columns, y + k * rows);
}
