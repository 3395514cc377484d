/* HarvesterCircuit (one per unit): coil (B l, r, L) in series with the load R and a capacitor,
 * Eq. 2-3..2-7, 2-16; the C twin of physics.subsystems.CircuitSubsystem (tested against it).
 *
 * Full, L > 0:  L I' + (R + r) I + Q/Chat = B l (U' - Z'),  Q' = I;  states [Q, I].
 * Algebraic (reduced = true, Eq. 2-6, or L = 0): I = (B l (U' - Z') - E Q)/(R + r), with
 * E = 1/Chat, or E = 0 in the reduced model (it drops the capacitor); state [Q].
 */
typedef struct {
    int algebraic;
    double elastance; /* E used in the equations (0 in the reduced model) */
} ModelData;
#include "core.h"

#define CIRCUIT_BL(c) ((c)->real[P_force_factor])
#define CIRCUIT_R(c) ((c)->real[P_load_resistance])
#define CIRCUIT_r(c) ((c)->real[P_coil_resistance])
#define CIRCUIT_L(c) ((c)->real[P_inductance])
#define CIRCUIT_E(c) ((c)->real[P_elastance])
#define CIRCUIT_REDUCED(c) ((c)->boolean[B_reduced])

static RcStatus model_build(RcInstance *c) {
    static const int non_negative[] = {P_load_resistance, P_coil_resistance, P_inductance, P_elastance};
    const double bl = CIRCUIT_BL(c), resistance = CIRCUIT_R(c) + CIRCUIT_r(c);
    size_t i;
    if (!rc_finite(bl)) {
        return rc_invalid(c, "force_factor", bl, "must be finite");
    }
    for (i = 0; i < sizeof non_negative / sizeof non_negative[0]; i++) {
        const double v = c->real[non_negative[i]];
        if (!(rc_finite(v) && v >= 0.0))
            return rc_invalid(c, REAL_PARAMETER_NAMES[non_negative[i]], v, non_negative[i] == P_elastance
                              ? "must be finite and >= 0 (1/Chat; 0 means no capacitor)" : "must be finite and >= 0");
    }
    if (!(resistance > 0.0)) {
        return rc_invalid(c, "load_resistance + coil_resistance", resistance,
                          "must be > 0 (the circuit needs a resistance)");
    }
    c->data.algebraic = CIRCUIT_REDUCED(c) || CIRCUIT_L(c) == 0.0;
    if (!c->data.algebraic) {
        const double L = CIRCUIT_L(c);
        c->n_states = 2;
        c->data.elastance = CIRCUIT_E(c);
        c->A[0] = 0.0; c->A[1] = 1.0;
        c->A[2] = -CIRCUIT_E(c) / L; c->A[3] = -resistance / L;
        c->B[0] = 0.0; c->B[1] = 0.0;
        c->B[2] = bl / L; c->B[3] = -bl / L;
    } else {
        c->n_states = 1;
        c->data.elastance = CIRCUIT_REDUCED(c) ? 0.0 : CIRCUIT_E(c);
        c->A[0] = -c->data.elastance / resistance;
        c->B[0] = bl / resistance; c->B[1] = -bl / resistance;
    }
    return RC_OK;
}

static double circuit_current(const RcInstance *c) {
    const double *u = RC_U(c);
    if (!c->data.algebraic) return c->state[1];
    return (CIRCUIT_BL(c) * (u[U_body_velocity] - u[U_bogie_velocity]) - c->data.elastance * c->state[0])
           / (CIRCUIT_R(c) + CIRCUIT_r(c));
}

static void model_outputs(const RcInstance *c, double *y) {
    const double *u = RC_U(c);
    const double current = circuit_current(c), charge = c->state[0];
    const double elastance = CIRCUIT_REDUCED(c) ? 0.0 : CIRCUIT_E(c);
    y[Y_current] = current;
    y[Y_em_force] = CIRCUIT_BL(c) * current;
    y[Y_emf] = CIRCUIT_BL(c) * (u[U_body_velocity] - u[U_bogie_velocity]);
    y[Y_capacitor_voltage] = elastance * charge;
    y[Y_charge] = charge;
    y[Y_load_power] = CIRCUIT_R(c) * current * current;
    y[Y_coil_power] = CIRCUIT_r(c) * current * current;
    y[Y_magnetic_energy] = CIRCUIT_REDUCED(c) ? 0.0 : 0.5 * CIRCUIT_L(c) * current * current;
    y[Y_capacitor_energy] = 0.5 * elastance * charge * charge;
}

static void model_output_jacobian(const RcInstance *c, double *J) {
    const double bl = CIRCUIT_BL(c);
    const double dI = c->data.algebraic ? bl / (CIRCUIT_R(c) + CIRCUIT_r(c)) : 0.0; /* dI/dU' = -dI/dZ' */
    const double current = circuit_current(c);
    const double sign[2] = {1.0, -1.0};
    const int inputs[2] = {U_body_velocity, U_bogie_velocity};
    int i, k;
    for (i = 0; i < N_OUTPUTS * N_INPUTS; i++) J[i] = 0.0;
    for (k = 0; k < 2; k++) {
        const double d = sign[k] * dI;
#define JC(output) J[(output) * N_INPUTS + inputs[k]]
        JC(Y_current) = d;
        JC(Y_em_force) = bl * d;
        JC(Y_emf) = sign[k] * bl;
        JC(Y_load_power) = 2.0 * CIRCUIT_R(c) * current * d;
        JC(Y_coil_power) = 2.0 * CIRCUIT_r(c) * current * d;
        JC(Y_magnetic_energy) = CIRCUIT_REDUCED(c) ? 0.0 : CIRCUIT_L(c) * current * d;
#undef JC
    }
}

static void model_free(RcInstance *c) { (void)c; }
