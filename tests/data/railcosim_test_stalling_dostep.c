/* A native FMU's fmi2DoStep that stalls: built in the tests around an FMU's own sources/fmu.c
 * (tests/cosim/test_interrupt_stuck_fmu.py), whose fmi2DoStep it wraps. The environment decides:
 *
 *   RAILCOSIM_TEST_HANG_AFTER=N     the call after N steps never returns (it ignores every signal)
 *   RAILCOSIM_TEST_SLOW_AFTER=N     each call after N steps first sleeps RAILCOSIM_TEST_SLOW_SECONDS
 *   RAILCOSIM_TEST_TRACE=FILE       each slow call appends "slow T H", the call that hangs "hang T H"
 *                                   (its communication point and step, %.17g), flushed at once
 */
#include "fmi2Functions.h"
#undef fmi2DoStep
#define fmi2DoStep railcosim_test_inner_fmi2DoStep
#include "fmu.c"
#undef fmi2DoStep

#include <time.h>
#include <unistd.h>

static long steps_taken;

static void trace(const char *what, double t, double h) {
    const char *path = getenv("RAILCOSIM_TEST_TRACE");
    if (path == NULL) return;
    FILE *file = fopen(path, "a");
    if (file == NULL) return;
    fprintf(file, "%s %.17g %.17g\n", what, t, h);
    fclose(file);
}

static long setting(const char *name) {
    const char *value = getenv(name);
    return value == NULL ? -1 : atol(value);
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    const long hang_after = setting("RAILCOSIM_TEST_HANG_AFTER"), slow_after = setting("RAILCOSIM_TEST_SLOW_AFTER");
    if (hang_after >= 0 && steps_taken >= hang_after) {
        trace("hang", t, h);
        for (;;) pause(); /* a signal's handler runs and returns: the call goes on waiting */
    }
    if (slow_after >= 0 && steps_taken >= slow_after) {
        const char *seconds = getenv("RAILCOSIM_TEST_SLOW_SECONDS");
        const double delay = seconds == NULL ? 0.05 : atof(seconds);
        struct timespec wait = {(time_t)delay, (long)((delay - (double)(time_t)delay) * 1e9)};
        trace("slow", t, h);
        while (nanosleep(&wait, &wait) != 0) {} /* the whole delay, whatever signals arrive */
    }
    steps_taken++;
    return railcosim_test_inner_fmi2DoStep(c, t, h, no_prior);
}
