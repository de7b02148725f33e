/* A minimal FMI 3.0 co-simulation host: dlopen (RTLD_LOCAL), instantiate, initialise,
 * step, free, exit normally.  Used by benchmarks/bench_hosts.py --fmi-version 3 to count
 * exit crashes.  The FMI 3.0 types are spelled out here (standard C types), no header.
 *
 *   fmi3_host LIB.so RESOURCE_DIR/ TOKEN IN_VRS OUT_VRS N_STEPS STEP
 *
 * IN_VRS / OUT_VRS: comma-separated value references ("-" for none); the inputs get
 * 0.1 at every step.  Prints the outputs after the last step; exit status 0 on success,
 * 1 on an FMI failure.
 */
#include <dlfcn.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *Inst;
typedef int Status; /* fmi3Status: 0 ok, 1 warning, 2 discard, 3 error, 4 fatal */
typedef void (*LogFn)(void *env, Status status, const char *category, const char *message);
typedef void (*UpdateFn)(void *, double, bool, bool, bool, bool, bool *, double *);
typedef Inst (*InstantiateFn)(const char *, const char *, const char *, bool, bool, bool, bool,
                              const uint32_t *, size_t, void *, LogFn, UpdateFn);
typedef Status (*EnterInitFn)(Inst, bool, double, double, bool, double);
typedef Status (*InstFn)(Inst);
typedef void (*FreeFn)(Inst);
typedef Status (*FloatFn)(Inst, const uint32_t *, size_t, double *, size_t);
typedef Status (*StepFn)(Inst, double, double, bool, bool *, bool *, bool *, double *);

static void log_message(void *env, Status status, const char *category, const char *message) {
    (void)env;
    if (status > 1) fprintf(stderr, "[%d] %s: %s\n", status, category ? category : "", message ? message : "");
}

static size_t parse_vrs(const char *s, uint32_t *out, size_t max) {
    size_t n = 0;
    if (strcmp(s, "-") == 0) return 0;
    while (*s && n < max) {
        char *end;
        out[n++] = (uint32_t)strtoul(s, &end, 10);
        s = (*end == ',') ? end + 1 : end;
        if (end == s && *s) break;
    }
    return n;
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing %s: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

#define CHECK(call, what)                                        \
    do {                                                         \
        Status st_ = (call);                                     \
        if (st_ > 1) {                                           \
            fprintf(stderr, "%s returned %d\n", what, st_);      \
            return 1;                                            \
        }                                                        \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 8) {
        fprintf(stderr, "usage: %s LIB RESOURCES TOKEN IN_VRS OUT_VRS N_STEPS STEP\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 1;
    }
    InstantiateFn instantiate = (InstantiateFn)sym(lib, "fmi3InstantiateCoSimulation");
    EnterInitFn enter_init = (EnterInitFn)sym(lib, "fmi3EnterInitializationMode");
    InstFn exit_init = (InstFn)sym(lib, "fmi3ExitInitializationMode");
    InstFn terminate = (InstFn)sym(lib, "fmi3Terminate");
    FreeFn free_instance = (FreeFn)sym(lib, "fmi3FreeInstance");
    FloatFn set_f64 = (FloatFn)sym(lib, "fmi3SetFloat64");
    FloatFn get_f64 = (FloatFn)sym(lib, "fmi3GetFloat64");
    StepFn do_step = (StepFn)sym(lib, "fmi3DoStep");

    uint32_t in_vr[64], out_vr[64];
    size_t n_in = parse_vrs(argv[4], in_vr, 64), n_out = parse_vrs(argv[5], out_vr, 64);
    long n_steps = strtol(argv[6], NULL, 10);
    double h = strtod(argv[7], NULL), in_v[64], out_v[64];
    for (size_t i = 0; i < n_in; i++) in_v[i] = 0.1;

    Inst c = instantiate("host", argv[3], argv[2], false, false, false, false, NULL, 0, NULL,
                         log_message, NULL);
    if (!c) {
        fprintf(stderr, "fmi3InstantiateCoSimulation returned NULL\n");
        return 1;
    }
    CHECK(enter_init(c, false, 0.0, 0.0, false, 0.0), "fmi3EnterInitializationMode");
    CHECK(exit_init(c), "fmi3ExitInitializationMode");
    for (long k = 0; k < n_steps; k++) {
        bool event, term, early;
        double last;
        if (n_in) CHECK(set_f64(c, in_vr, n_in, in_v, n_in), "fmi3SetFloat64");
        CHECK(do_step(c, k * h, h, true, &event, &term, &early, &last), "fmi3DoStep");
        if (n_out) CHECK(get_f64(c, out_vr, n_out, out_v, n_out), "fmi3GetFloat64");
    }
    for (size_t i = 0; i < n_out; i++) printf("%s%.17g", i ? " " : "", out_v[i]);
    printf("\n");
    CHECK(terminate(c), "fmi3Terminate");
    free_instance(c);
    dlclose(lib);
    return 0;
}
