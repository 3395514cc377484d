/* Bogie (one per suspension unit): bogie mass on primary (k, c) and secondary (K, C) suspension,
 * Eq. 2-2, 2-15; the C twin of physics.subsystems.BogieSubsystem (tested against it).
 *
 *   m Z'' + (K + k) Z + (C + c) Z' = K U + C U' + Fem + k h + c h',   states [Z, Z'].
 */
typedef struct { int unused; } ModelData;
#include "core.h"

#define BOGIE_M(c) ((c)->real[P_bogie_mass])
#define BOGIE_k(c) ((c)->real[P_primary_stiffness])
#define BOGIE_c(c) ((c)->real[P_primary_damping])
#define BOGIE_K(c) ((c)->real[P_secondary_stiffness])
#define BOGIE_C(c) ((c)->real[P_secondary_damping])

static RcStatus model_build(RcInstance *c) {
    static const int non_negative[] = {P_primary_stiffness, P_primary_damping, P_secondary_stiffness,
                                       P_secondary_damping};
    const double m = BOGIE_M(c);
    size_t i;
    if (!(rc_finite(m) && m > 0.0)) {
        return rc_invalid(c, "bogie_mass", m, "must be finite and > 0");
    }
    for (i = 0; i < sizeof non_negative / sizeof non_negative[0]; i++) {
        const double v = c->real[non_negative[i]];
        if (!(rc_finite(v) && v >= 0.0))
            return rc_invalid(c, REAL_PARAMETER_NAMES[non_negative[i]], v, "must be finite and >= 0");
    }
    c->n_states = 2;
    c->A[0] = 0.0; c->A[1] = 1.0;
    c->A[2] = -(BOGIE_K(c) + BOGIE_k(c)) / m; c->A[3] = -(BOGIE_C(c) + BOGIE_c(c)) / m;
    for (i = 0; i < N_INPUTS; i++) c->B[i] = 0.0;
    c->B[N_INPUTS + U_body_displacement] = BOGIE_K(c) / m;
    c->B[N_INPUTS + U_body_velocity] = BOGIE_C(c) / m;
    c->B[N_INPUTS + U_em_force] = 1.0 / m;
    c->B[N_INPUTS + U_track_height] = BOGIE_k(c) / m;
    c->B[N_INPUTS + U_track_velocity] = BOGIE_c(c) / m;
    return RC_OK;
}

static void model_outputs(const RcInstance *c, double *y) {
    const double *u = RC_U(c);
    const double z = c->state[0], zdot = c->state[1];
    const double spring = u[U_body_displacement] - z, damper = u[U_body_velocity] - zdot;
    y[Y_displacement] = z;
    y[Y_velocity] = zdot;
    y[Y_body_force] = BOGIE_K(c) * spring + BOGIE_C(c) * damper + u[U_em_force];
    y[Y_track_power] = zdot * (BOGIE_k(c) * u[U_track_height] + BOGIE_c(c) * u[U_track_velocity]);
    y[Y_kinetic_energy] = 0.5 * BOGIE_M(c) * zdot * zdot;
    y[Y_potential_energy] = 0.5 * BOGIE_K(c) * spring * spring + 0.5 * BOGIE_k(c) * z * z;
    y[Y_damper_power] = BOGIE_C(c) * damper * damper + BOGIE_c(c) * zdot * zdot;
}

static void model_output_jacobian(const RcInstance *c, double *J) {
    const double *u = RC_U(c);
    const double z = c->state[0], zdot = c->state[1];
    int i;
    for (i = 0; i < N_OUTPUTS * N_INPUTS; i++) J[i] = 0.0;
#define JB(output, input) J[(output) * N_INPUTS + (input)]
    JB(Y_body_force, U_body_displacement) = BOGIE_K(c);
    JB(Y_body_force, U_body_velocity) = BOGIE_C(c);
    JB(Y_body_force, U_em_force) = 1.0;
    JB(Y_track_power, U_track_height) = zdot * BOGIE_k(c);
    JB(Y_track_power, U_track_velocity) = zdot * BOGIE_c(c);
    JB(Y_potential_energy, U_body_displacement) = BOGIE_K(c) * (u[U_body_displacement] - z);
    JB(Y_damper_power, U_body_velocity) = 2.0 * BOGIE_C(c) * (u[U_body_velocity] - zdot);
#undef JB
}

static void model_free(RcInstance *c) { (void)c; }
