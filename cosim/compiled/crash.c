/* The crash report of railcosim's command line (railcosim.cosim.compiled.crash).
 *
 * A handler for the fatal signals (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT) that writes on stderr
 * which FMU call was running when the process crashed (the instance and the FMI function), then
 * hands the signal to the handler installed before it (Python's faulthandler, which prints the
 * Python traceback and ends the process with the signal).
 *
 * What is running is read from a record that Python keeps (railcosim.cosim.fmi.calls): one byte per
 * live FMU instance, the FMI function it is in (0: none), and for the compiled loop the slave index
 * and function it is calling (loop.c's railcosim_calling). Only async-signal-safe calls are made.
 */
#include <signal.h>
#include <stdint.h>
#include <string.h>
#include <unistd.h>

/* Mirrors railcosim.cosim.fmi.calls.CallRecord field for field. */
typedef struct {
    const volatile uint8_t *calls; /* per instance slot: the FMI function running (index into functions) */
    const char *names;             /* per slot: the instance name, name_bytes each, NUL-terminated */
    int64_t slots, name_bytes;
    const char *functions;         /* the FMI function names, function_bytes each */
    int64_t n_functions, function_bytes;
    const volatile int64_t *loop_calling; /* the compiled loop's slave * 4 + function, -1: none; or NULL */
    const int64_t *loop_slots;            /* per slave of the running compiled loop: its instance slot */
    int64_t n_loop;
    const int64_t *loop_functions;        /* the loop's function 0..3 as an index into functions */
} CallRecord;

static const CallRecord *record;
static const int fatal[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
enum { N_FATAL = sizeof fatal / sizeof fatal[0] };
static struct sigaction previous[N_FATAL];

static void put(const char *text) {
    ssize_t ignored = write(2, text, strlen(text));
    (void)ignored;
}

static void put_bounded(const char *text, int64_t size) {
    size_t length = 0;
    while ((int64_t)length < size && text[length]) length++;
    ssize_t ignored = write(2, text, length);
    (void)ignored;
}

static void put_call(int64_t slot, int64_t function, const char *where) {
    put("railcosim: the process crashed inside an FMU call: instance '");
    put_bounded(record->names + slot * record->name_bytes, record->name_bytes);
    put("', ");
    if (function >= 0 && function < record->n_functions)
        put_bounded(record->functions + function * record->function_bytes, record->function_bytes);
    put(where);
    put("\n");
}

static const char *signal_name(int sig) {
    switch (sig) {
    case SIGSEGV: return "SIGSEGV";
    case SIGBUS: return "SIGBUS";
    case SIGFPE: return "SIGFPE";
    case SIGILL: return "SIGILL";
    default: return "SIGABRT";
    }
}

static void report(int sig, siginfo_t *info, void *context) {
    int index = 0;
    while (index < N_FATAL - 1 && fatal[index] != sig) index++;
    put("railcosim: fatal signal ");
    put(signal_name(sig));
    put("\n");
    int named = 0;
    if (record) {
        const CallRecord *r = record;
        if (r->loop_calling && r->loop_slots) {
            const int64_t calling = *r->loop_calling;
            if (calling >= 0 && calling / 4 < r->n_loop) {
                put_call(r->loop_slots[calling / 4], r->loop_functions[calling % 4], " (in the compiled loop)");
                named = 1;
            }
        }
        for (int64_t slot = 0; slot < r->slots; slot++)
            if (r->calls[slot]) {
                put_call(slot, r->calls[slot], "");
                named = 1;
            }
    }
    if (!named) put("railcosim: no FMU call was running (the crash is not inside an FMU)\n");
    /* the previous handler (faulthandler's) prints the Python traceback and ends the process with sig */
    sigaction(sig, &previous[index], NULL);
    if (previous[index].sa_flags & SA_SIGINFO) {
        if (previous[index].sa_sigaction) previous[index].sa_sigaction(sig, info, context);
    } else if (previous[index].sa_handler != SIG_DFL && previous[index].sa_handler != SIG_IGN) {
        previous[index].sa_handler(sig);
    }
    raise(sig); /* the default action, where the previous handler returned or there was none */
}

/* Install the handler (once; again after faulthandler was enabled anew) reading ``calls``. */
int railcosim_crash_install(const CallRecord *calls) {
    record = calls;
    struct sigaction action;
    memset(&action, 0, sizeof action);
    action.sa_sigaction = report;
    action.sa_flags = SA_SIGINFO | SA_NODEFER | SA_ONSTACK; /* faulthandler's alternate stack, if any */
    sigemptyset(&action.sa_mask);
    for (int k = 0; k < N_FATAL; k++) {
        struct sigaction current;
        if (sigaction(fatal[k], NULL, &current) != 0) return -1;
        if ((current.sa_flags & SA_SIGINFO) && current.sa_sigaction == report) continue; /* installed already */
        previous[k] = current;
        if (sigaction(fatal[k], &action, NULL) != 0) return -1;
    }
    return 0;
}
