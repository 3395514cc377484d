/* Excitation (one per vehicle, no inputs, no state): the Case I track (Eq. 4-4, 4-5) and the
 * Case II aerodynamic load (Eq. 4-6, 4-7), or profiles from CSV files; the C twin of
 * physics.excitation (TrackExcitation, AeroExcitation, TrackProfile, PressureHistory), tested
 * against it.
 *
 * Track: x(t) = a t^2/2 + V t, h_I = -A cos(2 pi (x - d_I)/lambda), h'_I = dh_I/dt.
 * Aero: w(t) = beta cos(W t). Files: a natural cubic spline through the rows, the end values
 * held outside them (slope 0).
 */
#include <errno.h>
#include <stdio.h>

typedef struct {
    int n;            /* knots; 0: no spline */
    double *x, *y, *m; /* abscissae, values, second derivatives */
} Spline;

typedef enum { SOURCE_NONE = 0, SOURCE_HARMONIC = 1, SOURCE_FILE = 2 } SourceKind;

typedef struct {
    SourceKind track, aero;
    Spline track_profile, aero_history;
} ModelData;
#include "core.h"

#define PAR(c, name) ((c)->real[P_##name])
#define STR(c, name) ((c)->string[S_##name])

static void spline_free(Spline *s) {
    free(s->x);
    s->x = s->y = s->m = NULL;
    s->n = 0;
}

/* Natural cubic spline: second derivatives m with m_0 = m_{n-1} = 0 (Thomas algorithm). */
static int spline_fit(Spline *s) {
    const int n = s->n;
    double *c = (double *)calloc((size_t)n, sizeof(double));
    int i;
    if (c == NULL) return -1;
    for (i = 0; i < n; i++) s->m[i] = 0.0;
    if (n > 2) {
        double *d = s->m; /* right-hand sides, solved in place */
        for (i = 1; i < n - 1; i++) {
            const double h0 = s->x[i] - s->x[i - 1], h1 = s->x[i + 1] - s->x[i];
            d[i] = 6.0 * ((s->y[i + 1] - s->y[i]) / h1 - (s->y[i] - s->y[i - 1]) / h0);
        }
        /* forward sweep over rows 1..n-2: h0 m_{i-1} + 2 (h0 + h1) m_i + h1 m_{i+1} = d_i */
        for (i = 1; i < n - 1; i++) {
            const double h0 = s->x[i] - s->x[i - 1], h1 = s->x[i + 1] - s->x[i];
            const double lower = i > 1 ? h0 : 0.0;
            const double diagonal = 2.0 * (h0 + h1) - lower * c[i - 1];
            c[i] = h1 / diagonal;
            d[i] = (d[i] - lower * d[i - 1]) / diagonal;
        }
        for (i = n - 3; i >= 1; i--) d[i] -= c[i] * d[i + 1];
        d[n - 1] = 0.0;
    }
    free(c);
    return 0;
}

/* Value and slope at v; outside [x_0, x_{n-1}] the end value is held and the slope is 0. */
static void spline_evaluate(const Spline *s, double v, double *value, double *slope) {
    const int n = s->n;
    int low = 0, high = n - 1, inside = v >= s->x[0] && v <= s->x[n - 1];
    double clipped = v < s->x[0] ? s->x[0] : (v > s->x[n - 1] ? s->x[n - 1] : v), h, t, b;
    while (high - low > 1) {
        const int middle = (low + high) / 2;
        if (s->x[middle] <= clipped) low = middle; else high = middle;
    }
    h = s->x[low + 1] - s->x[low];
    t = clipped - s->x[low];
    b = (s->y[low + 1] - s->y[low]) / h - h * (2.0 * s->m[low] + s->m[low + 1]) / 6.0;
    *value = s->y[low] + t * (b + t * (0.5 * s->m[low] + t * (s->m[low + 1] - s->m[low]) / (6.0 * h)));
    *slope = inside ? b + t * (s->m[low] + t * (s->m[low + 1] - s->m[low]) / (2.0 * h)) : 0.0;
}

/* A two-column CSV file (a header line, then "abscissa,value" rows; '#' starts a comment, as
 * numpy.loadtxt reads it in physics.excitation.read_profile_csv), checked as there. */
static RcStatus spline_read(const RcInstance *c, const char *parameter, const char *path, Spline *s) {
    FILE *stream;
    char line[4096], reason[256];
    int capacity = 0, line_number = 0, i;
    spline_free(s);
    if (!path[0]) return rc_invalid_text(c, parameter, path, "cannot be read: no file name given");
    stream = fopen(path, "r");
    if (stream == NULL) {
        snprintf(reason, sizeof reason, "cannot be read: %s", strerror(errno));
        return rc_invalid_text(c, parameter, path, reason);
    }
    while (fgets(line, sizeof line, stream) != NULL) {
        char *p = line, *stop, *hash;
        double a, b;
        line_number++;
        if (line_number == 1) continue; /* the header */
        if ((hash = strchr(line, '#')) != NULL) *hash = '\0';
        while (*p == ' ' || *p == '\t') p++;
        if (*p == '\0' || *p == '\n' || *p == '\r') continue;
        a = strtod(p, &stop);
        if (stop == p) goto not_numeric;
        p = stop;
        while (*p == ' ' || *p == '\t') p++;
        if (*p != ',') goto not_numeric;
        p++;
        b = strtod(p, &stop);
        if (stop == p) goto not_numeric;
        p = stop;
        while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') p++;
        if (*p != '\0') goto not_numeric;
        if (s->n == capacity) {
            const int grown = capacity ? 2 * capacity : 64;
            double *x = (double *)realloc(s->x, 3 * (size_t)grown * sizeof(double));
            if (x == NULL) { fclose(stream); spline_free(s); return rc_invalid_text(c, parameter, path, "out of memory"); }
            /* one block: x, then y, then m (moved up as the block grows) */
            memmove(x + grown, x + capacity, (size_t)s->n * sizeof(double));
            s->x = x;
            s->y = x + grown;
            s->m = x + 2 * grown;
            capacity = grown;
        }
        s->x[s->n] = a;
        s->y[s->n] = b;
        s->n++;
        continue;
not_numeric:
        fclose(stream);
        spline_free(s);
        snprintf(reason, sizeof reason, "is not a two-column numeric CSV file: line %d", line_number);
        return rc_invalid_text(c, parameter, path, reason);
    }
    fclose(stream);
    if (s->n < 2) {
        snprintf(reason, sizeof reason, "must have two columns and at least two rows, got %d rows", s->n);
        spline_free(s);
        return rc_invalid_text(c, parameter, path, reason);
    }
    for (i = 0; i < s->n; i++)
        if (!rc_finite(s->x[i]) || !rc_finite(s->y[i])) {
            snprintf(reason, sizeof reason, "row %d holds a NaN or inf", i + 2);
            spline_free(s);
            return rc_invalid_text(c, parameter, path, reason);
        }
    for (i = 0; i + 1 < s->n; i++)
        if (!(s->x[i + 1] > s->x[i])) {
            snprintf(reason, sizeof reason, "first column must increase strictly (row %d)", i + 3);
            spline_free(s);
            return rc_invalid_text(c, parameter, path, reason);
        }
    if (spline_fit(s) != 0) { spline_free(s); return rc_invalid_text(c, parameter, path, "out of memory"); }
    return RC_OK;
}

static RcStatus excitation_finite(const RcInstance *c, int index) {
    const double v = c->real[index];
    if (!rc_finite(v)) return rc_invalid(c, REAL_PARAMETER_NAMES[index], v, "must be finite (no NaN or inf)");
    return RC_OK;
}

static RcStatus model_build(RcInstance *c) {
    ModelData *d = &c->data;
    int i;
    c->n_states = 0;
    d->track = d->aero = SOURCE_NONE;
    if (strcmp(STR(c, track_kind), "harmonic") == 0) d->track = SOURCE_HARMONIC;
    else if (strcmp(STR(c, track_kind), "file") == 0) d->track = SOURCE_FILE;
    else if (strcmp(STR(c, track_kind), "none") != 0)
        return rc_invalid_text(c, "track_kind", STR(c, track_kind), "must be 'harmonic', 'file' or 'none'");
    if (d->track != SOURCE_NONE) {
        if (!(rc_finite(PAR(c, train_speed)) && PAR(c, train_speed) >= 0.0))
            return rc_invalid(c, "train_speed", PAR(c, train_speed), "must be finite and >= 0");
        if (excitation_finite(c, P_train_acceleration)) return RC_ERROR;
        for (i = 0; i < N_UNITS; i++)
            if (excitation_finite(c, P_track_offset[i])) return RC_ERROR;
    }
    if (d->track == SOURCE_HARMONIC) {
        if (excitation_finite(c, P_track_amplitude)) return RC_ERROR;
        if (!(rc_finite(PAR(c, track_wavelength)) && PAR(c, track_wavelength) > 0.0))
            return rc_invalid(c, "track_wavelength", PAR(c, track_wavelength), "must be finite and > 0");
    } else if (d->track == SOURCE_FILE) {
        if (spline_read(c, "track_file", STR(c, track_file), &d->track_profile)) return RC_ERROR;
    }
    if (strcmp(STR(c, aero_kind), "harmonic") == 0) d->aero = SOURCE_HARMONIC;
    else if (strcmp(STR(c, aero_kind), "file") == 0) d->aero = SOURCE_FILE;
    else if (strcmp(STR(c, aero_kind), "none") != 0)
        return rc_invalid_text(c, "aero_kind", STR(c, aero_kind), "must be 'harmonic', 'file' or 'none'");
    if (d->aero == SOURCE_HARMONIC) {
        if (excitation_finite(c, P_aero_amplitude)) return RC_ERROR;
        if (!(rc_finite(PAR(c, aero_angular_frequency)) && PAR(c, aero_angular_frequency) > 0.0))
            return rc_invalid(c, "aero_angular_frequency", PAR(c, aero_angular_frequency), "must be finite and > 0");
    } else if (d->aero == SOURCE_FILE) {
        if (excitation_finite(c, P_aero_scale)) return RC_ERROR;
        if (spline_read(c, "aero_file", STR(c, aero_file), &d->aero_history)) return RC_ERROR;
    }
    return RC_OK;
}

static void model_outputs(const RcInstance *c, double *y) {
    const ModelData *d = &c->data;
    const double t = c->time;
    int i;
    y[Y_aero_intensity] = 0.0;
    for (i = 0; i < N_UNITS; i++) y[Y_track_height[i]] = y[Y_track_velocity[i]] = 0.0;
    if (d->aero == SOURCE_HARMONIC) {
        y[Y_aero_intensity] = PAR(c, aero_amplitude) * cos(PAR(c, aero_angular_frequency) * t);
    } else if (d->aero == SOURCE_FILE) {
        double value, slope;
        spline_evaluate(&d->aero_history, t, &value, &slope);
        y[Y_aero_intensity] = PAR(c, aero_scale) * value;
    }
    if (d->track != SOURCE_NONE) {
        /* the same operation order as physics.excitation, so that the values agree to round-off */
        const double x = 0.5 * PAR(c, train_acceleration) * t * t + PAR(c, train_speed) * t;
        const double speed = PAR(c, train_acceleration) * t + PAR(c, train_speed);
        for (i = 0; i < N_UNITS; i++) {
            const double distance = x - c->real[P_track_offset[i]];
            if (d->track == SOURCE_HARMONIC) {
                const double phase = 2.0 * RC_PI * distance / PAR(c, track_wavelength);
                y[Y_track_height[i]] = -PAR(c, track_amplitude) * cos(phase);
                y[Y_track_velocity[i]] = PAR(c, track_amplitude) * (2.0 * RC_PI / PAR(c, track_wavelength)) * sin(phase)
                                         * speed;
            } else {
                double value, slope;
                spline_evaluate(&d->track_profile, distance, &value, &slope);
                y[Y_track_height[i]] = value;
                y[Y_track_velocity[i]] = slope * speed;
            }
        }
    }
}

static void model_output_jacobian(const RcInstance *c, double *jacobian) { (void)c; (void)jacobian; }

static void model_free(RcInstance *c) {
    spline_free(&c->data.track_profile);
    spline_free(&c->data.aero_history);
}
