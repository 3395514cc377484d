/* Test probe for the native FMUs' matrix exponential (fmus/native/c/core.c, rc_expm):
 * reads N and an N x N row-major matrix from stdin, prints expm of it with 17 digits.
 * tests/fmus/test_native_fmus.py compiles it against core.c and compares with an exact reference. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* the smallest configuration core.c compiles with */
#define MODEL_GUID "probe"
#define MODEL_NAME "probe"
#define MAX_STATES 1
#define N_REAL_PARAMETERS 0
#define N_BOOL_PARAMETERS 0
#define N_STRING_PARAMETERS 0
#define N_INPUTS 0
#define N_OUTPUTS 0
#define VR_REAL_PARAMETERS 0
#define VR_INPUTS 0
#define VR_OUTPUTS 0
#define VR_BOOL_PARAMETERS 0
#define VR_STRING_PARAMETERS 0
static const double REAL_PARAMETER_START[] = {0};
static const int BOOL_PARAMETER_START[] = {0};
static const char *const STRING_PARAMETER_START[] = {""};
static const char *const REAL_PARAMETER_NAMES[] = {""};
static const char *const BOOL_PARAMETER_NAMES[] = {""};
static const char *const STRING_PARAMETER_NAMES[] = {""};
static const char *const INPUT_NAMES[] = {""};
static const double INPUT_START[] = {0};
#define N_LOG_CATEGORIES 2
static const char *const LOG_CATEGORIES[] = {"logStatusWarning", "logStatusError"};
#define RC_LOG_STATUS_WARNING 0
#define RC_LOG_STATUS_ERROR 1
#define RC_LOG_ALL 3u
#define LOG_CATEGORY_LIST "logStatusWarning, logStatusError"
typedef struct { int unused; } ModelData;
#include "core.h"
static RcStatus model_build(RcInstance *c) { (void)c; return RC_OK; }
static void model_outputs(const RcInstance *c, double *y) { (void)c; (void)y; }
static void model_output_jacobian(const RcInstance *c, double *j) { (void)c; (void)j; }
static void model_free(RcInstance *c) { (void)c; }
#include "core.c"

int main(void) {
    int n, i;
    double *a, *e;
    if (scanf("%d", &n) != 1 || n < 1) return 2;
    a = (double *)malloc((size_t)n * n * sizeof(double));
    e = (double *)malloc((size_t)n * n * sizeof(double));
    for (i = 0; i < n * n; i++)
        if (scanf("%lf", &a[i]) != 1) return 2;
    if (rc_expm(n, a, e) != 0) return 3;
    for (i = 0; i < n * n; i++) printf("%.17g\n", e[i]);
    free(a);
    free(e);
    (void)rc_step_matrices; (void)rc_instantiate; (void)rc_free; (void)rc_do_step; (void)rc_snapshot;
    (void)rc_restore; (void)rc_free_snapshot; (void)rc_serialized_size; (void)rc_serialize; (void)rc_deserialize;
    (void)rc_get_real; (void)rc_set_real; (void)rc_get_boolean; (void)rc_set_boolean; (void)rc_get_string;
    (void)rc_set_string; (void)rc_set_input_derivative; (void)rc_directional_derivative;
    return 0;
}
