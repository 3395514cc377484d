/* railcosim native FMUs: instance lifecycle, exact stepping and FMU state (see core.h).
 *
 * Exact stepping (physics/discretize.py): for inputs u(t + tau) = u + tau rate + tau^2/2 rate2,
 *   s(t + h) = Phi s + Gamma0 u + Gamma1 rate + Gamma2 rate2,
 * with [Phi Gamma0 Gamma1 Gamma2] the top block row of expm([[A, B, 0, 0], [0, 0, I, 0],
 * [0, 0, 0, I], [0, 0, 0, 0]] h). The matrices are cached per step size rounded to 12
 * significant digits, the key physics/discretize.py uses, because importers pass steps with
 * round-off jitter and an expm costs far more than a step.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int rc_finite(double x) { return isfinite(x); }

/* Every message is a warning or an error (the reason of a call that returns Warning, Discard or Error);
 * LOG_CATEGORIES (config.h, declared in the model description) has a category for each, and a message
 * is sent only while its category is on (fmi2Instantiate's loggingOn, fmi2SetDebugLogging). */
static void rc_log(const RcInstance *c, RcStatus status, const char *format, ...) {
    char message[RC_MESSAGE];
    va_list args;
    const int category = status == RC_WARNING ? RC_LOG_STATUS_WARNING : RC_LOG_STATUS_ERROR;
    if (c->logger == NULL || !(c->log_mask & (1u << category))) return;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    c->logger(c->logger_environment, c->name, status, LOG_CATEGORIES[category], message);
}

/* fmi2SetDebugLogging / fmi3SetDebugLogging: no categories switch every category; otherwise each named
 * one, all or none: an unknown name (or a NULL) refuses the call and changes nothing. */
RC_API RcStatus rc_set_debug_logging(RcInstance *c, int on, size_t n, const char *const categories[],
                                     const char *function) {
    unsigned mask = c->log_mask;
    size_t i;
    int k;
    if (n == 0) {
        c->log_mask = on ? RC_LOG_ALL : 0u;
        return RC_OK;
    }
    if (categories == NULL) {
        rc_log(c, RC_ERROR, "%s: %s: categories is NULL but nCategories = %zu", c->name, function, n);
        return RC_ERROR;
    }
    for (i = 0; i < n; i++) {
        for (k = 0; k < N_LOG_CATEGORIES; k++)
            if (categories[i] != NULL && strcmp(categories[i], LOG_CATEGORIES[k]) == 0) break;
        if (k == N_LOG_CATEGORIES) {
            rc_log(c, RC_ERROR, "%s: %s: unknown log category \"%s\" (categories[%zu]); this FMU declares "
                   LOG_CATEGORY_LIST, c->name, function, categories[i] ? categories[i] : "(null)", i);
            return RC_ERROR;
        }
        mask = on ? (mask | (1u << k)) : (mask & ~(1u << k));
    }
    c->log_mask = mask;
    return RC_OK;
}

/* FMI's names of the states (FMI 3.0 spelling; FMI 2.0 calls Step Mode stepComplete). */
static const char *rc_state_name(int state) {
    switch (state) {
    case RC_INSTANTIATED: return "Instantiated";
    case RC_INITIALIZATION: return "Initialization Mode";
    case RC_STEP: return "Step Mode";
    default: return "Terminated";
    }
}

/* The Reference FMUs' check ("Illegal call sequence"), naming the state the instance is in and those
 * the function needs; the call is refused (Error) and changes nothing. */
RC_API int rc_allowed(const RcInstance *c, int allowed, const char *function) {
    char needed[128] = "";
    int bit;
    if (c->mode & allowed) return 1;
    for (bit = RC_INSTANTIATED; bit <= RC_TERMINATED; bit <<= 1)
        if (allowed & bit) {
            if (needed[0]) strcat(needed, " or ");
            strcat(needed, rc_state_name(bit));
        }
    rc_log(c, RC_ERROR, "%s: %s: Illegal call sequence: the instance is in %s, the function is allowed in %s",
           c->name, function, rc_state_name(c->mode), needed[0] ? needed : "no state of this FMU");
    return 0;
}

/* A parameter that model_build refuses, named with its value (the messages of physics.errors.ParameterError). */
RC_API RcStatus rc_invalid(const RcInstance *c, const char *name, double value, const char *reason) {
    rc_log(c, RC_ERROR, "%s '%s': invalid parameter %s = %.17g: %s", MODEL_NAME, c->name, name, value, reason);
    return RC_ERROR;
}

RC_API RcStatus rc_invalid_text(const RcInstance *c, const char *name, const char *value, const char *reason) {
    rc_log(c, RC_ERROR, "%s '%s': invalid parameter %s = '%s': %s", MODEL_NAME, c->name, name, value, reason);
    return RC_ERROR;
}

/* ------------------------------------------------------------------------------ linear algebra */

/* c = a b for n x n row-major matrices (c distinct from a and b). */
static void rc_matmul(int n, const double *a, const double *b, double *c) {
    int i, j, k;
    for (i = 0; i < n * n; i++) c[i] = 0.0;
    for (i = 0; i < n; i++)
        for (k = 0; k < n; k++) {
            const double aik = a[i * n + k];
            if (aik == 0.0) continue;
            for (j = 0; j < n; j++) c[i * n + j] += aik * b[k * n + j];
        }
}

/* Solve a x = b for nrhs right-hand sides (b is n x nrhs row-major, overwritten by x); a is
 * destroyed. Partial pivoting. Returns 0, or -1 if a is singular. */
static int rc_solve(int n, double *a, double *b, int nrhs) {
    int i, j, k;
    for (k = 0; k < n; k++) {
        int pivot = k;
        double best = fabs(a[k * n + k]);
        for (i = k + 1; i < n; i++)
            if (fabs(a[i * n + k]) > best) { best = fabs(a[i * n + k]); pivot = i; }
        if (best == 0.0) return -1;
        if (pivot != k) {
            for (j = 0; j < n; j++) { double t = a[k * n + j]; a[k * n + j] = a[pivot * n + j]; a[pivot * n + j] = t; }
            for (j = 0; j < nrhs; j++) { double t = b[k * nrhs + j]; b[k * nrhs + j] = b[pivot * nrhs + j]; b[pivot * nrhs + j] = t; }
        }
        for (i = k + 1; i < n; i++) {
            const double factor = a[i * n + k] / a[k * n + k];
            if (factor == 0.0) continue;
            for (j = k + 1; j < n; j++) a[i * n + j] -= factor * a[k * n + j];
            for (j = 0; j < nrhs; j++) b[i * nrhs + j] -= factor * b[k * nrhs + j];
        }
    }
    for (k = n - 1; k >= 0; k--)
        for (j = 0; j < nrhs; j++) {
            double sum = b[k * nrhs + j];
            for (i = k + 1; i < n; i++) sum -= a[k * n + i] * b[i * nrhs + j];
            b[k * nrhs + j] = sum / a[k * n + k];
        }
    return 0;
}

static double rc_norm1(int n, const double *a) {
    double norm = 0.0;
    int i, j;
    for (j = 0; j < n; j++) {
        double column = 0.0;
        for (i = 0; i < n; i++) column += fabs(a[i * n + j]);
        if (column > norm) norm = column;
    }
    return norm;
}

/* Matrix exponential by scaling and squaring with the [13/13] Pade approximant, the scaling
 * chosen as in Al-Mohy and Higham 2009 ("A new scaling and squaring algorithm for the matrix
 * exponential", Algorithm 5.1, m = 13 branch), the algorithm scipy.linalg.expm follows: s
 * from the exact norms of powers, d_k = ||A^k||^(1/k), not from ||A|| itself, so that the
 * non-normal blocks of stiff modes (||A h|| = omega^2 h while the spectral radius is omega h)
 * are not over-scaled; squaring an over-scaled Pade approximant lost three digits (measured
 * 2e-12 against an exact reference, scipy 2e-16), and the ell correction for the backward error
 * of the approximant. `out` gets expm(a) (n x n); returns 0, or -1 when out of memory or singular. */
static int rc_expm(int n, const double *a, double *out) {
    static const double b[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                 1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                                 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0};
    const double theta13 = 5.371920351148152;
    /* |c_27| = (13!)^2 / (26! 27!), the leading coefficient of the [13/13] approximant's error */
    const double c27 = 1.0 / 1.1325077560602111e35;
    const size_t nn = (size_t)n * (size_t)n;
    double *work = (double *)calloc(8 * nn, sizeof(double)); /* zeroed: no uninitialised reads when n = 0 */
    double *A, *A2, *A4, *A6, *U, *V, *T, *P;
    double norm, d6, d8, d10, eta, alpha;
    int i, j, s = 0, status = 0;
    if (work == NULL) return -1;
    A = work; A2 = A + nn; A4 = A2 + nn; A6 = A4 + nn; U = A6 + nn; V = U + nn; T = V + nn; P = T + nn;
    norm = rc_norm1(n, a);
    if (norm > 0.0) {
        memcpy(A, a, nn * sizeof(double));
        rc_matmul(n, A, A, A2);
        rc_matmul(n, A2, A2, A4);
        rc_matmul(n, A4, A2, A6);
        rc_matmul(n, A4, A4, T);
        rc_matmul(n, A4, A6, P);
        d6 = pow(rc_norm1(n, A6), 1.0 / 6.0);
        d8 = pow(rc_norm1(n, T), 1.0 / 8.0);
        d10 = pow(rc_norm1(n, P), 1.0 / 10.0);
        eta = fmin(fmax(d6, d8), fmax(d8, d10));
        if (eta > theta13) s = (int)ceil(log2(eta / theta13));
        if (s < 0) s = 0;
        /* ell(2^-s A, 13): more scaling while the approximant's backward error bound exceeds the
         * unit round-off, from the 1-norm of |2^-s A|^27 (by 27 vector-matrix products) */
        {
            double *row = U, *next = V, scaled_norm = ldexp(norm, -s), bound;
            for (j = 0; j < n; j++) row[j] = 1.0;
            for (i = 0; i < 27; i++) {
                int k;
                for (j = 0; j < n; j++) {
                    double sum = 0.0;
                    for (k = 0; k < n; k++) sum += row[k] * fabs(ldexp(a[k * n + j], -s));
                    next[j] = sum;
                }
                memcpy(row, next, (size_t)n * sizeof(double));
            }
            bound = 0.0;
            for (j = 0; j < n; j++) if (row[j] > bound) bound = row[j];
            alpha = c27 * bound / scaled_norm;
            if (alpha > 0.0) {
                const int ell = (int)ceil(log2(alpha / ldexp(1.0, -53)) / 26.0);
                if (ell > 0) s += ell;
            }
        }
    }
    for (i = 0; i < (int)nn; i++) A[i] = ldexp(a[i], -s);
    rc_matmul(n, A, A, A2);
    rc_matmul(n, A2, A2, A4);
    rc_matmul(n, A4, A2, A6);
    /* U = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I] */
    for (i = 0; i < (int)nn; i++) T[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
    rc_matmul(n, A6, T, P);
    for (i = 0; i < (int)nn; i++) P[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
    for (i = 0; i < n; i++) P[i * n + i] += b[1];
    rc_matmul(n, A, P, U);
    /* V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I */
    for (i = 0; i < (int)nn; i++) T[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
    rc_matmul(n, A6, T, V);
    for (i = 0; i < (int)nn; i++) V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
    for (i = 0; i < n; i++) V[i * n + i] += b[0];
    /* (V - U) X = (V + U) */
    for (i = 0; i < (int)nn; i++) { T[i] = V[i] - U[i]; P[i] = V[i] + U[i]; }
    if (rc_solve(n, T, P, n) != 0) status = -1;
    for (j = 0; j < s && status == 0; j++) {
        rc_matmul(n, P, P, T);
        memcpy(P, T, nn * sizeof(double));
    }
    if (status == 0) memcpy(out, P, nn * sizeof(double));
    free(work);
    return status;
}

/* ------------------------------------------------------------------------------ exact stepping */

/* The cache key of a step size: h rounded to 12 significant digits (physics.discretize.step_key). */
static double rc_step_key(double h) {
    char text[64];
    snprintf(text, sizeof text, "%.12g", h);
    return strtod(text, NULL);
}

/* The step matrices for h: from the cache, or computed into the least recently used slot. */
static const RcStepEntry *rc_step_matrices(RcInstance *c, double h) {
    const int n = c->n_states, m = N_INPUTS, size = n + 3 * m;
    double key, *block, *exponential;
    int slot, i, j;
    if (c->last >= 0 && h == c->last_step) return &c->cache[c->last];
    key = rc_step_key(h);
    for (slot = 0; slot < c->cache_count; slot++)
        if (c->cache[slot].key == key) break;
    if (slot == c->cache_count) {
        if (c->cache_count < RC_CACHE) {
            slot = c->cache_count++;
        } else {
            slot = 0;
            for (i = 1; i < RC_CACHE; i++)
                if (c->cache[i].used < c->cache[slot].used) slot = i;
        }
        block = (double *)calloc((size_t)size * (size_t)size, sizeof(double));
        exponential = (double *)malloc((size_t)size * (size_t)size * sizeof(double));
        if (block == NULL || exponential == NULL) { free(block); free(exponential); return NULL; }
        for (i = 0; i < n; i++) {
            for (j = 0; j < n; j++) block[i * size + j] = c->A[i * n + j] * key;
            for (j = 0; j < m; j++) block[i * size + n + j] = c->B[i * m + j] * key;
        }
        for (i = 0; i < m; i++) {
            block[(n + i) * size + n + m + i] = key;
            block[(n + m + i) * size + n + 2 * m + i] = key;
        }
        if (rc_expm(size, block, exponential) != 0) { free(block); free(exponential); return NULL; }
        for (i = 0; i < n; i++) {
            for (j = 0; j < n; j++) c->cache[slot].phi[i * n + j] = exponential[i * size + j];
            for (j = 0; j < 3 * m; j++) c->cache[slot].gamma[i * 3 * m + j] = exponential[i * size + n + j];
        }
        c->cache[slot].key = key;
        free(block);
        free(exponential);
    }
    c->cache[slot].used = ++c->tick;
    c->last = slot;
    c->last_step = h;
    return &c->cache[slot];
}

/* ------------------------------------------------------------------------------ lifecycle */

static void rc_reset_cache(RcInstance *c) {
    c->cache_count = 0;
    c->last = -1;
    c->last_step = 0.0;
}

static RcInstance *rc_instantiate(const char *name, RcLogger logger, void *environment, unsigned log_mask) {
    RcInstance *c = (RcInstance *)calloc(1, sizeof(RcInstance));
    int i;
    if (c == NULL) return NULL;
    snprintf(c->name, sizeof c->name, "%s", name ? name : "");
    c->logger = logger;
    c->logger_environment = environment;
    c->log_mask = log_mask;
    c->mode = RC_INSTANTIATED;
    for (i = 0; i < N_REAL_PARAMETERS; i++) c->real[i] = REAL_PARAMETER_START[i];
    for (i = 0; i < N_BOOL_PARAMETERS; i++) c->boolean[i] = BOOL_PARAMETER_START[i];
    for (i = 0; i < N_STRING_PARAMETERS; i++) {
        c->string[i] = (char *)malloc(strlen(STRING_PARAMETER_START[i]) + 1);
        if (c->string[i] == NULL) return NULL;
        strcpy(c->string[i], STRING_PARAMETER_START[i]);
    }
    for (i = 0; i < N_INPUTS; i++) RC_U(c)[i] = RC_SET(c)[i] = INPUT_START[i];
    c->stale = 1;
    rc_reset_cache(c);
    return c;
}

static void rc_free(RcInstance *c) {
    int i;
    if (c == NULL) return;
    model_free(c);
    for (i = 0; i < N_STRING_PARAMETERS; i++) free(c->string[i]);
    free(c);
}

/* Build the physics if the parameters changed; the state restarts at rest only when its size changes. */
static RcStatus rc_ensure_model(RcInstance *c) {
    int previous = c->n_states, i;
    RcStatus status;
    if (!c->stale) return c->failed ? RC_ERROR : RC_OK;
    model_free(c);
    status = model_build(c);
    c->stale = 0;
    c->failed = status != RC_OK;
    rc_reset_cache(c);
    c->output_valid = 0;
    if (c->failed) return RC_ERROR;
    if (c->n_states != previous)
        for (i = 0; i < c->n_states; i++) c->state[i] = 0.0;
    return RC_OK;
}

static const double *rc_outputs(RcInstance *c) {
    if (!c->output_valid) {
        if (rc_ensure_model(c) != RC_OK) return NULL;
        model_outputs(c, c->output);
        c->output_valid = 1;
    }
    return c->output;
}

/* How far currentCommunicationPoint may lie from the instance's time and still be the same point.
 * The instance's time is the previous communication point plus the previous step, computed here;
 * masters form the next point otherwise (ours and fmpy as t_0 + k h, others by accumulating or from
 * integer nanoseconds), so the two differ by round-off: a few units in the last place of t. A
 * millionth of the step is far above that and far below any step missed, repeated or started from
 * elsewhere (those differ by a whole step); the floor of 16 units in the last place of t keeps long
 * runs of tiny steps (t / h above 1e9, where a millionth of h is below t's round-off) from being
 * refused for round-off. The Reference FMUs accept 1e-5 of max(|t|, 1) instead, which at t = 1 s
 * lets a master skip ten steps of 1 us. */
static double rc_time_tolerance(double t, double time, double h) {
    const double step = rc_finite(h) ? fabs(h) : 0.0;
    return fmax(1e-6 * step, 16.0 * DBL_EPSILON * fmax(fabs(t), fabs(time)));
}

/* One step from t over h. `function` names the FMI function in messages. A step from another time than
 * the instance's (beyond rc_time_tolerance) is an illegal call: Error, nothing changed.
 *
 * The inputs over the step are u(t + tau) = u + tau rate + tau^2/2 rate2. FMI 2 (one_step_derivatives;
 * docs/fmus.md, "Input derivatives"): u is the value the importer set (RC_SET), "Inputs and their
 * derivatives are set with respect to the beginning of a communication time step" (FMI 2.0, 4.2.1), so
 * the derivatives belong to this step alone and are dropped after it: a step without new derivatives
 * holds the inputs at their set values, as any FMU that cannot interpolate does. The outputs at t + h
 * (FMI 2.0's f_doStep gives them from the inputs and derivatives at t) are computed with the polynomial's
 * value u(t + h) (RC_U) until the importer sets the input again. FMI 3 (rates are input variables,
 * which keep their values): the polynomial continues, u and rate becoming their values at t + h. */
static RcStatus rc_do_step(RcInstance *c, double t, double h, const char *function) {
    const int n = c->n_states, m = N_INPUTS;
    double next[RC_SLOTS(MAX_STATES)];
    double *rate = RC_RATE(c), *rate2 = RC_RATE2(c);
    const double *u = c->one_step_derivatives ? RC_SET(c) : RC_U(c);
    const double *row_values[3];
    int i, j, row;
    row_values[0] = u;
    row_values[1] = rate;
    row_values[2] = rate2;
    if (!(fabs(t - c->time) <= rc_time_tolerance(t, c->time, h))) {
        rc_log(c, RC_ERROR, "%s: %s: currentCommunicationPoint = %.17g s is not the instance's time %.17g s "
               "(they differ by %.3g s, more than round-off); restore an FMU state to step from another time",
               c->name, function, t, c->time, t - c->time);
        return RC_ERROR;
    }
    if (rc_ensure_model(c) != RC_OK) return RC_ERROR;
    for (row = 0; row < 3; row++)
        for (i = 0; i < m; i++)
            if (!rc_finite(row_values[row][i])) {
                static const char *what[3] = {"input", "first derivative of input", "second derivative of input"};
                rc_log(c, RC_ERROR, "%s: %s %s = %g at t = %.9g s is not finite; step refused", c->name, what[row],
                       INPUT_NAMES[i], row_values[row][i], t);
                return RC_DISCARD;
            }
    if (!(h > 0.0 && rc_finite(h))) {
        rc_log(c, RC_ERROR, "%s: step size %g at t = %.9g s must be finite and > 0", c->name, h, t);
        return RC_DISCARD;
    }
    if (n > 0) {
        const RcStepEntry *e = rc_step_matrices(c, h);
        if (e == NULL) {
            rc_log(c, RC_ERROR, "%s: the step matrices for h = %g s could not be computed", c->name, h);
            return RC_ERROR;
        }
        for (i = 0; i < n; i++) {
            double sum = 0.0;
            for (j = 0; j < n; j++) sum += e->phi[i * n + j] * c->state[j];
            for (j = 0; j < m; j++)
                sum += e->gamma[i * 3 * m + j] * u[j] + e->gamma[i * 3 * m + m + j] * rate[j]
                       + e->gamma[i * 3 * m + 2 * m + j] * rate2[j];
            if (!rc_finite(sum)) {
                rc_log(c, RC_ERROR, "%s: state became non-finite in the step from t = %.9g s; step refused (the "
                       "coupled system is unstable at this step size)", c->name, t);
                return RC_DISCARD;
            }
            next[i] = sum;
        }
        memcpy(c->state, next, (size_t)n * sizeof(double));
    }
    for (i = 0; i < m; i++) {
        RC_U(c)[i] = u[i] + h * (rate[i] + 0.5 * h * rate2[i]);
        if (c->one_step_derivatives) {
            rate[i] = rate2[i] = 0.0;
        } else { /* FMI 3: the polynomial set once continues over the next step (fmus/framework.py) */
            rate[i] += h * rate2[i];
        }
    }
    c->time = t + h;
    c->output_valid = 0;
    return RC_OK;
}

/* ------------------------------------------------------------------------------ FMU state */

/* Everything a run depends on, flat: parameters, inputs, time, state (RC_RUN_FIELDS, as in the
 * instance). The step-matrix cache is not part of it (rebuilt on demand), so a snapshot is small. */
typedef struct {
    RC_RUN_FIELDS
    int mode; /* the RcState it was taken in: restoring returns there */
} RcSnapshot;

static RcSnapshot *rc_snapshot(const RcInstance *c, RcSnapshot *into) {
    RcSnapshot *s = into ? into : (RcSnapshot *)calloc(1, sizeof(RcSnapshot));
    int i;
    if (s == NULL) return NULL;
    for (i = 0; i < N_STRING_PARAMETERS; i++) free(s->string[i]);
    memcpy(s->real, c->real, sizeof s->real);
    memcpy(s->boolean, c->boolean, sizeof s->boolean);
    for (i = 0; i < N_STRING_PARAMETERS; i++) {
        s->string[i] = (char *)malloc(strlen(c->string[i]) + 1);
        if (s->string[i] == NULL) return NULL;
        strcpy(s->string[i], c->string[i]);
    }
    memcpy(s->input, c->input, sizeof s->input);
    s->time = c->time;
    s->n_states = c->n_states;
    memcpy(s->state, c->state, sizeof s->state);
    s->mode = c->mode;
    return s;
}

static int rc_same_parameters(const RcInstance *c, const RcSnapshot *s) {
    int i;
    if (memcmp(c->real, s->real, sizeof s->real) != 0 || memcmp(c->boolean, s->boolean, sizeof s->boolean) != 0)
        return 0;
    for (i = 0; i < N_STRING_PARAMETERS; i++)
        if (strcmp(c->string[i], s->string[i]) != 0) return 0;
    return 1;
}

static RcStatus rc_restore(RcInstance *c, const RcSnapshot *s) {
    int i;
    if (!rc_same_parameters(c, s)) {
        memcpy(c->real, s->real, sizeof s->real);
        memcpy(c->boolean, s->boolean, sizeof s->boolean);
        for (i = 0; i < N_STRING_PARAMETERS; i++) {
            char *copy = (char *)malloc(strlen(s->string[i]) + 1);
            if (copy == NULL) return RC_ERROR;
            strcpy(copy, s->string[i]);
            free(c->string[i]);
            c->string[i] = copy;
        }
        c->stale = 1;  /* rebuilt lazily; unchanged parameters keep the cached step matrices */
        if ((s->mode & (RC_STEP | RC_TERMINATED)) && rc_ensure_model(c) != RC_OK) return RC_ERROR;
    }
    memcpy(c->input, s->input, sizeof s->input);
    c->time = s->time;
    c->n_states = s->n_states;
    memcpy(c->state, s->state, sizeof s->state);
    c->mode = s->mode;
    c->output_valid = 0;
    return RC_OK;
}

static void rc_free_snapshot(RcSnapshot *s) {
    int i;
    if (s == NULL) return;
    for (i = 0; i < N_STRING_PARAMETERS; i++) free(s->string[i]);
    free(s);
}

/* Serialised form: a header, the fixed part (RcSnapshot's bytes), then the strings. The header holds a
 * magic number, the format version, a hash of the GUID, the total size and an FNV-1a 64 checksum of
 * everything after the header, so that bytes of another FMU or format, truncated or padded bytes and a
 * corrupted body are all refused before anything is applied (FNV-1a changes its value for any change
 * of one byte: each step is a bijection of the running value). */
#define RC_MAGIC 0x52434653u /* "RCFS" */
#define RC_FORMAT 3u         /* 1: magic and GUID hash only; 2: without the set input values */

typedef struct {
    unsigned magic, format, guid, size;
    unsigned long long checksum;
} RcHeader;

static size_t rc_serialized_size(const RcSnapshot *s) {
    size_t size = sizeof(RcHeader) + sizeof(RcSnapshot);
    int i;
    for (i = 0; i < N_STRING_PARAMETERS; i++) size += strlen(s->string[i]) + 1;
    return size;
}

static unsigned rc_guid_hash(void) {
    const char *p = MODEL_GUID;
    unsigned hash = 2166136261u;
    while (*p) { hash ^= (unsigned char)*p++; hash *= 16777619u; }
    return hash;
}

static unsigned long long rc_checksum(const char *bytes, size_t n) {
    unsigned long long hash = 14695981039346656037ull;
    size_t i;
    for (i = 0; i < n; i++) { hash ^= (unsigned char)bytes[i]; hash *= 1099511628211ull; }
    return hash;
}

static void rc_serialize(const RcSnapshot *s, char *out) {
    RcHeader header;
    const size_t size = rc_serialized_size(s);
    char *body = out + sizeof header;
    int i;
    memcpy(body, s, sizeof(RcSnapshot));  /* the string pointers inside are ignored on reading */
    body += sizeof(RcSnapshot);
    for (i = 0; i < N_STRING_PARAMETERS; i++) {
        size_t length = strlen(s->string[i]) + 1;
        memcpy(body, s->string[i], length);
        body += length;
    }
    header.magic = RC_MAGIC;
    header.format = RC_FORMAT;
    header.guid = rc_guid_hash();
    header.size = (unsigned)size;
    header.checksum = rc_checksum(out + sizeof header, size - sizeof header);
    memcpy(out, &header, sizeof header);
}

/* NULL (and the reason in `why`) when the bytes are not a whole, intact serialised state of this FMU. */
static RcSnapshot *rc_deserialize(const char *in, size_t size, char *why, size_t why_size) {
    RcHeader header;
    RcSnapshot *s;
    const char *end = in + size;
    int i;
    if (in == NULL || size < sizeof header) {
        snprintf(why, why_size, "%zu bytes are too few for a state of this FMU", in == NULL ? (size_t)0 : size);
        return NULL;
    }
    memcpy(&header, in, sizeof header);
    if (header.magic != RC_MAGIC) { snprintf(why, why_size, "not a state of a railcosim FMU"); return NULL; }
    if (header.guid != rc_guid_hash()) {
        snprintf(why, why_size, "a state of another FMU (its GUID differs)");
        return NULL;
    }
    if (header.format != RC_FORMAT) {
        snprintf(why, why_size, "format version %u; this FMU reads version %u", header.format, RC_FORMAT);
        return NULL;
    }
    if (header.size != size) {
        snprintf(why, why_size, "%zu bytes given, the state has %u", size, header.size);
        return NULL;
    }
    if (size < sizeof header + sizeof(RcSnapshot)) { snprintf(why, why_size, "truncated"); return NULL; }
    if (rc_checksum(in + sizeof header, size - sizeof header) != header.checksum) {
        snprintf(why, why_size, "corrupted (checksum mismatch)");
        return NULL;
    }
    in += sizeof header;
    s = (RcSnapshot *)malloc(sizeof(RcSnapshot));
    if (s == NULL) { snprintf(why, why_size, "out of memory"); return NULL; }
    memcpy(s, in, sizeof(RcSnapshot));
    in += sizeof(RcSnapshot);
    for (i = 0; i < N_STRING_PARAMETERS; i++) s->string[i] = NULL;
    for (i = 0; i < N_STRING_PARAMETERS; i++) {
        size_t length = 0; /* strnlen is POSIX, not C99: the bounded length by hand */
        while (in + length < end && in[length] != '\0') length++;
        if (in + length >= end) { snprintf(why, why_size, "truncated"); rc_free_snapshot(s); return NULL; }
        s->string[i] = (char *)malloc(length + 1);
        if (s->string[i] == NULL) { snprintf(why, why_size, "out of memory"); rc_free_snapshot(s); return NULL; }
        memcpy(s->string[i], in, length + 1);
        in += length + 1;
    }
    /* an intact state written by this FMU always passes these; they guard against a forged checksum */
    if (in != end || s->n_states < 0 || s->n_states > MAX_STATES
        || (s->mode != RC_INSTANTIATED && s->mode != RC_INITIALIZATION && s->mode != RC_STEP
            && s->mode != RC_TERMINATED)) {
        snprintf(why, why_size, "inconsistent contents");
        rc_free_snapshot(s);
        return NULL;
    }
    return s;
}

/* ------------------------------------------------------------------------------ variable access */

/* Whether vr is one of the count references from first (long arithmetic: no unsigned warnings for count 0). */
static int rc_in(unsigned vr, long first, long count) { return (long)vr >= first && (long)vr < first + count; }

/* RC_OK while parameters may change; after initialisation a message that parameter `name` is fixed, and RC_ERROR. */
static RcStatus rc_settable(const RcInstance *c, const char *name) {
    if (!(c->mode & (RC_STEP | RC_TERMINATED))) return RC_OK;
    rc_log(c, RC_ERROR, "%s: parameter %s is fixed after initialisation", c->name, name);
    return RC_ERROR;
}

/* Real value references: parameters, inputs, outputs, in that order from VR_REAL_PARAMETERS. */
RC_API RcStatus rc_get_real(RcInstance *c, unsigned vr, double *value) {
    if (rc_in(vr, VR_REAL_PARAMETERS, N_REAL_PARAMETERS)) {
        *value = c->real[vr - VR_REAL_PARAMETERS];
    } else if (rc_in(vr, VR_INPUTS, N_INPUTS)) {
        /* FMI 2: the value the importer set, never the FMU's own extrapolation of it */
        *value = (c->one_step_derivatives ? RC_SET(c) : RC_U(c))[vr - VR_INPUTS];
    } else if (rc_in(vr, VR_OUTPUTS, N_OUTPUTS)) {
        const double *y = rc_outputs(c);
        if (y == NULL) return RC_ERROR;
        *value = y[vr - VR_OUTPUTS];
    } else {
        rc_log(c, RC_ERROR, "%s: %u is not the value reference of a Real variable", c->name, vr);
        return RC_ERROR;
    }
    return RC_OK;
}

RC_API RcStatus rc_set_real(RcInstance *c, unsigned vr, double value) {
    if (rc_in(vr, VR_REAL_PARAMETERS, N_REAL_PARAMETERS)) {
        if (rc_settable(c, REAL_PARAMETER_NAMES[vr - VR_REAL_PARAMETERS]) != RC_OK) return RC_ERROR;
        c->real[vr - VR_REAL_PARAMETERS] = value;
        c->stale = 1;
    } else if (rc_in(vr, VR_INPUTS, N_INPUTS)) {
        RC_U(c)[vr - VR_INPUTS] = RC_SET(c)[vr - VR_INPUTS] = value;
    } else {
        rc_log(c, RC_ERROR, "%s: %u is not the value reference of a Real parameter or input", c->name, vr);
        return RC_ERROR;
    }
    c->output_valid = 0;
    return RC_OK;
}

RC_API RcStatus rc_get_boolean(RcInstance *c, unsigned vr, int *value) {
    if (rc_in(vr, VR_BOOL_PARAMETERS, N_BOOL_PARAMETERS)) {
        *value = c->boolean[vr - VR_BOOL_PARAMETERS];
        return RC_OK;
    }
    rc_log(c, RC_ERROR, "%s: %u is not the value reference of a Boolean variable", c->name, vr);
    return RC_ERROR;
}

RC_API RcStatus rc_set_boolean(RcInstance *c, unsigned vr, int value) {
    if (rc_in(vr, VR_BOOL_PARAMETERS, N_BOOL_PARAMETERS)) {
        if (rc_settable(c, BOOL_PARAMETER_NAMES[vr - VR_BOOL_PARAMETERS]) != RC_OK) return RC_ERROR;
        c->boolean[vr - VR_BOOL_PARAMETERS] = value != 0;
        c->stale = 1;
        c->output_valid = 0;
        return RC_OK;
    }
    rc_log(c, RC_ERROR, "%s: %u is not the value reference of a Boolean parameter", c->name, vr);
    return RC_ERROR;
}

RC_API RcStatus rc_get_string(RcInstance *c, unsigned vr, const char **value) {
    if (rc_in(vr, VR_STRING_PARAMETERS, N_STRING_PARAMETERS)) {
        *value = c->string[vr - VR_STRING_PARAMETERS];
        return RC_OK;
    }
    rc_log(c, RC_ERROR, "%s: %u is not the value reference of a String variable", c->name, vr);
    return RC_ERROR;
}

RC_API RcStatus rc_set_string(RcInstance *c, unsigned vr, const char *value) {
    if (rc_in(vr, VR_STRING_PARAMETERS, N_STRING_PARAMETERS)) {
        char *copy;
        if (rc_settable(c, STRING_PARAMETER_NAMES[vr - VR_STRING_PARAMETERS]) != RC_OK) return RC_ERROR;
        copy = (char *)malloc(strlen(value ? value : "") + 1);
        if (copy == NULL) return RC_ERROR;
        strcpy(copy, value ? value : "");
        free(c->string[vr - VR_STRING_PARAMETERS]);
        c->string[vr - VR_STRING_PARAMETERS] = copy;
        c->stale = 1;
        c->output_valid = 0;
        return RC_OK;
    }
    rc_log(c, RC_ERROR, "%s: %u is not the value reference of a String parameter", c->name, vr);
    return RC_ERROR;
}

/* Set the order-th time derivative (1 or 2) of an input over the next step (FMI 2: that step only). */
RC_API RcStatus rc_set_input_derivative(RcInstance *c, unsigned vr, int order, double value) {
    if (!rc_in(vr, VR_INPUTS, N_INPUTS)) {
        rc_log(c, RC_ERROR, "%s: %u is not the value reference of an input", c->name, vr);
        return RC_ERROR;
    }
    if (order < 1 || order > 2) {
        rc_log(c, RC_ERROR, "%s: input derivatives of order %d are not supported (1 and 2 are)", c->name, order);
        return RC_ERROR;
    }
    c->input[order * RC_SLOTS(N_INPUTS) + (vr - VR_INPUTS)] = value;
    return RC_OK;
}

/* dvUnknown = d unknowns / d knowns . dvKnown, for unknowns among the outputs and knowns among the inputs. */
RC_API RcStatus rc_directional_derivative(RcInstance *c, const unsigned *unknowns, size_t n_unknowns,
                                          const unsigned *knowns, size_t n_knowns, const double *seed,
                                          double *sensitivity) {
    double jacobian[RC_SLOTS(N_OUTPUTS * N_INPUTS)];
    size_t i, j;
    if (rc_ensure_model(c) != RC_OK) return RC_ERROR;
    for (j = 0; j < n_knowns; j++)
        if (!rc_in(knowns[j], VR_INPUTS, N_INPUTS)) {
            rc_log(c, RC_ERROR, "%s: directional derivatives are with respect to inputs; %u is not one", c->name,
                   knowns[j]);
            return RC_ERROR;
        }
    for (i = 0; i < n_unknowns; i++)
        if (!rc_in(unknowns[i], VR_OUTPUTS, N_OUTPUTS)) {
            rc_log(c, RC_ERROR, "%s: directional derivatives are of outputs; %u is not one", c->name, unknowns[i]);
            return RC_ERROR;
        }
    if (N_INPUTS > 0) model_output_jacobian(c, jacobian);
    for (i = 0; i < n_unknowns; i++) {
        double sum = 0.0;
        for (j = 0; j < n_knowns; j++)
            sum += jacobian[(unknowns[i] - VR_OUTPUTS) * RC_SLOTS(N_INPUTS) + (knowns[j] - VR_INPUTS)] * seed[j];
        sensitivity[i] = sum;
    }
    return RC_OK;
}
