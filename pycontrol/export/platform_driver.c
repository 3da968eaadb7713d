/*
 * A minimal FMI importer for running an FMU's binary where it runs (natively, under wine64,
 * under qemu-aarch64): loads the shared library (dlopen / LoadLibrary), instantiates it,
 * and steps it through the commands read from stdin, printing the outputs as CSV on stdout.
 * Built per platform with -DFMI_VERSION=2 or 3 against the FMI headers (fmpy's c-code);
 * pycontrol/export/platform_driver.py builds and runs it (tests/test_platforms.py,
 * bench/controller_fmu.py).
 *
 *   driver LIBRARY TOKEN MODE N NX INPUT_VRS OUTPUT_VRS PARAMETERS [REPEAT]
 *
 * LIBRARY the binary; TOKEN the instantiation token (FMI 2.0 GUID); MODE cs (Co-Simulation:
 * one doStep per command, from its time to the next's) or me:M (Model Exchange, classical
 * RK4 with M steps per command, the inputs held over each); N commands; NX continuous
 * states (ME); INPUT_VRS, OUTPUT_VRS comma-separated value references ("-" for none);
 * PARAMETERS "vr:bits,vr:bits" (bits: as below) set before initialization, or "-".
 * stdin: N rows "t_k,u_k...", each double as 16 hex digits of its IEEE 754 bits (exact on
 * every C runtime: no decimal conversion); the first time is the start time. stdout,
 * per command k: the outputs at t_k after setting the inputs u_k (before the step), as
 * pycontrol.plant.simulate samples them; hex bits, comma-separated. REPEAT > 0 (CS): the
 * run is repeated REPEAT times without output and one line "step_us=<t>" gives the mean
 * wall time of one doStep.
 */
#define _POSIX_C_SOURCE 200809L /* clock_gettime */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE Library;
static Library open_library(const char* path) { return LoadLibraryA(path); }
static void* symbol(Library lib, const char* name) { return (void*)GetProcAddress(lib, name); }
static double now_s(void) {
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
}
#else
#include <dlfcn.h>
#include <time.h>
typedef void* Library;
static Library open_library(const char* path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void* symbol(Library lib, const char* name) { return dlsym(lib, name); }
static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
#endif

#if FMI_VERSION == 3
#include "fmi3FunctionTypes.h"
typedef fmi3Instance Inst;
typedef fmi3ValueReference VRef;
#elif FMI_VERSION == 2
#include "fmi2FunctionTypes.h"
typedef fmi2Component Inst;
typedef fmi2ValueReference VRef;
#else
#error FMI_VERSION must be 2 or 3
#endif

#define MAXV 64
static Library lib;

static void fail(const char* what) {
    fprintf(stderr, "driver: %s\n", what);
    exit(1);
}

static void* need(const char* name) {
    void* f = symbol(lib, name);
    if (!f) {
        fprintf(stderr, "driver: the library has no %s\n", name);
        exit(1);
    }
    return f;
}

static void check(int status, const char* call) {
    if (status != 0) {  /* fmi2OK == fmi3OK == 0; anything else stops the run */
        fprintf(stderr, "driver: %s returned status %d\n", call, status);
        exit(1);
    }
}

static size_t parse_vrs(const char* text, VRef* out) {
    size_t n = 0;
    if (strcmp(text, "-") == 0) return 0;
    while (*text) {
        char* end;
        if (n == MAXV) fail("too many value references");
        out[n++] = (VRef)strtoul(text, &end, 10);
        if (end == text) fail("bad value reference list");
        text = *end == ',' ? end + 1 : end;
    }
    return n;
}

static double from_bits(uint64_t bits) { double v; memcpy(&v, &bits, sizeof v); return v; }
static uint64_t to_bits(double v) { uint64_t b; memcpy(&b, &v, sizeof b); return b; }

static void print_row(const double* y, size_t ny) {
    for (size_t i = 0; i < ny; i++) {
        uint64_t b = to_bits(y[i]);
        printf("%s%08lx%08lx", i ? "," : "", (unsigned long)(b >> 32), (unsigned long)(b & 0xffffffffUL));
    }
    printf("\n");
}

#if FMI_VERSION == 3
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "fmu [%d] %s: %s\n", (int)status, category ? category : "", message ? message : "");
}
#else
#include <stdarg.h>
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list ap;
    (void)env; (void)name;
    fprintf(stderr, "fmu [%d] %s: ", (int)status, category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fprintf(stderr, "\n");
}
#endif

int main(int argc, char** argv) {
    if (argc < 9) fail("usage: driver LIBRARY TOKEN MODE N NX INPUT_VRS OUTPUT_VRS PARAMETERS [REPEAT]");
    const char* mode = argv[3];
    const long n = strtol(argv[4], NULL, 10);
    const size_t nx = (size_t)strtoul(argv[5], NULL, 10);
    VRef in_vr[MAXV], out_vr[MAXV];
    const size_t nu = parse_vrs(argv[6], in_vr), ny = parse_vrs(argv[7], out_vr);
    const long repeat = argc > 9 ? strtol(argv[9], NULL, 10) : 0;
    VRef p_vr[MAXV];
    double p_value[MAXV];
    size_t np = 0;
    for (const char* c = argv[8]; strcmp(argv[8], "-") != 0 && *c;) {
        char* end;
        if (np == MAXV) fail("too many parameters");
        p_vr[np] = (VRef)strtoul(c, &end, 10);
        if (*end != ':') fail("PARAMETERS is vr:bits,vr:bits");
        p_value[np++] = from_bits((uint64_t)strtoull(end + 1, &end, 16));
        c = *end == ',' ? end + 1 : end;
    }
    const int me = strncmp(mode, "me:", 3) == 0;
    const long substeps = me ? strtol(mode + 3, NULL, 10) : 1;
    if (!me && strcmp(mode, "cs") != 0) fail("MODE is cs or me:M");
    if (n < 1 || substeps < 1 || nx > MAXV) fail("bad N, M or NX");

    double* u = malloc(sizeof(double) * (size_t)n * (nu ? nu : 1));
    double* times = malloc(sizeof(double) * (size_t)n);
    if (!u || !times) fail("out of memory");
    for (long k = 0; k < n; k++)
        for (size_t i = 0; i <= nu; i++) {
            char word[32];
            if (scanf(" %16[0-9a-fA-F]%*[,]", word) != 1) fail("stdin has fewer rows than N");
            const double v = from_bits((uint64_t)strtoull(word, NULL, 16));
            if (i == 0) times[k] = v; else u[k * nu + i - 1] = v;
        }

    lib = open_library(argv[1]);
#ifdef _WIN32
    if (!lib) fail("cannot load the library (LoadLibrary failed)");
#else
    if (!lib) fail(dlerror());
#endif
    double y[MAXV], x[MAXV], x0[MAXV], kk[4][MAXV];

#if FMI_VERSION == 3
    fmi3InstantiateCoSimulationTYPE* instantiate_cs = need("fmi3InstantiateCoSimulation");
    fmi3InstantiateModelExchangeTYPE* instantiate_me = need("fmi3InstantiateModelExchange");
    fmi3EnterInitializationModeTYPE* enter_init = need("fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE* exit_init = need("fmi3ExitInitializationMode");
    fmi3SetFloat64TYPE* set = need("fmi3SetFloat64");
    fmi3GetFloat64TYPE* get = need("fmi3GetFloat64");
    fmi3DoStepTYPE* do_step = need("fmi3DoStep");
    fmi3TerminateTYPE* terminate = need("fmi3Terminate");
    fmi3FreeInstanceTYPE* free_instance = need("fmi3FreeInstance");
    fmi3UpdateDiscreteStatesTYPE* update = need("fmi3UpdateDiscreteStates");
    fmi3EnterContinuousTimeModeTYPE* enter_ct = need("fmi3EnterContinuousTimeMode");
    fmi3SetTimeTYPE* set_time = need("fmi3SetTime");
    fmi3GetContinuousStatesTYPE* get_x = need("fmi3GetContinuousStates");
    fmi3SetContinuousStatesTYPE* set_x = need("fmi3SetContinuousStates");
    fmi3GetContinuousStateDerivativesTYPE* get_dx = need("fmi3GetContinuousStateDerivatives");
    fmi3CompletedIntegratorStepTYPE* completed = need("fmi3CompletedIntegratorStep");
    fmi3ResetTYPE* reset = need("fmi3Reset");
#define SET(vr, v, k) set(inst, vr, k, v, k)
#define GET(vr, v, k) get(inst, vr, k, v, k)
    Inst inst = me ? instantiate_me("driver", argv[2], NULL, fmi3False, fmi3False, NULL, logger)
                   : instantiate_cs("driver", argv[2], NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                                    NULL, logger, NULL);
    if (!inst) fail("instantiation failed");
    if (np) check(SET(p_vr, p_value, np), "Set parameters");
    check(enter_init(inst, fmi3False, 0.0, times[0], fmi3False, 0.0), "EnterInitializationMode");
    check(exit_init(inst), "ExitInitializationMode");
    if (me) {
        fmi3Boolean need_more = fmi3True, term, nominals, values, next_defined;
        fmi3Float64 next;
        while (need_more) check(update(inst, &need_more, &term, &nominals, &values, &next_defined, &next),
                                "UpdateDiscreteStates");
        check(enter_ct(inst), "EnterContinuousTimeMode");
    }
#else
    fmi2InstantiateTYPE* instantiate = need("fmi2Instantiate");
    fmi2SetupExperimentTYPE* setup = need("fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE* enter_init = need("fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE* exit_init = need("fmi2ExitInitializationMode");
    fmi2SetRealTYPE* set = need("fmi2SetReal");
    fmi2GetRealTYPE* get = need("fmi2GetReal");
    fmi2TerminateTYPE* terminate = need("fmi2Terminate");
    fmi2FreeInstanceTYPE* free_instance = need("fmi2FreeInstance");
    fmi2DoStepTYPE* do_step = me ? NULL : need("fmi2DoStep");
    fmi2NewDiscreteStatesTYPE* update = me ? need("fmi2NewDiscreteStates") : NULL;
    fmi2EnterContinuousTimeModeTYPE* enter_ct = me ? need("fmi2EnterContinuousTimeMode") : NULL;
    fmi2SetTimeTYPE* set_time = me ? need("fmi2SetTime") : NULL;
    fmi2GetContinuousStatesTYPE* get_x = me ? need("fmi2GetContinuousStates") : NULL;
    fmi2SetContinuousStatesTYPE* set_x = me ? need("fmi2SetContinuousStates") : NULL;
    fmi2GetDerivativesTYPE* get_dx = me ? need("fmi2GetDerivatives") : NULL;
    fmi2CompletedIntegratorStepTYPE* completed = me ? need("fmi2CompletedIntegratorStep") : NULL;
    fmi2ResetTYPE* reset = need("fmi2Reset");
#define SET(vr, v, k) set(inst, vr, k, v)
#define GET(vr, v, k) get(inst, vr, k, v)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    Inst inst = instantiate("driver", me ? fmi2ModelExchange : fmi2CoSimulation, argv[2], "file:///", &callbacks,
                            fmi2False, fmi2False);
    if (!inst) fail("instantiation failed");
    check(setup(inst, fmi2False, 0.0, times[0], fmi2False, 0.0), "SetupExperiment");
    if (np) check(SET(p_vr, p_value, np), "Set parameters");
    check(enter_init(inst), "EnterInitializationMode");
    check(exit_init(inst), "ExitInitializationMode");
    if (me) {
        fmi2EventInfo info;
        memset(&info, 0, sizeof info);
        info.newDiscreteStatesNeeded = fmi2True;
        while (info.newDiscreteStatesNeeded) check(update(inst, &info), "NewDiscreteStates");
        check(enter_ct(inst), "EnterContinuousTimeMode");
    }
#endif

    if (repeat > 0) {  /* timing: doStep only, the run repeated from a reset instance */
        if (me) fail("REPEAT is for cs");
        double elapsed = 0.0;
        for (long r = 0; r < repeat; r++) {
            double t = times[0];
            if (r > 0) {
                check(reset(inst), "Reset");
                if (np) check(SET(p_vr, p_value, np), "Set parameters");
#if FMI_VERSION == 3
                check(enter_init(inst, fmi3False, 0.0, times[0], fmi3False, 0.0), "EnterInitializationMode");
#else
                check(setup(inst, fmi2False, 0.0, times[0], fmi2False, 0.0), "SetupExperiment");
                check(enter_init(inst), "EnterInitializationMode");
#endif
                check(exit_init(inst), "ExitInitializationMode");
            }
            for (long k = 0; k + 1 < n; k++) {
                const double dt = times[k + 1] - times[k];
                if (nu) check(SET(in_vr, u + k * nu, nu), "Set inputs");
                const double start = now_s();
#if FMI_VERSION == 3
                fmi3Boolean event, term, early;
                fmi3Float64 last;
                check(do_step(inst, t, dt, fmi3True, &event, &term, &early, &last), "DoStep");
#else
                check(do_step(inst, t, dt, fmi2True), "DoStep");
#endif
                elapsed += now_s() - start;
                t += dt;
            }
        }
        printf("step_us=%.6g\n", 1e6 * elapsed / ((double)repeat * (double)(n - 1)));
        fflush(stdout);
        return 0;
    }

    double t = times[0];
    for (long k = 0; k < n; k++) {
        if (nu) check(SET(in_vr, u + k * nu, nu), "Set inputs");
        if (ny) check(GET(out_vr, y, ny), "Get outputs");
        print_row(y, ny);
        if (k + 1 == n) break;
        const double t_next = times[k + 1];
        if (!me) {
#if FMI_VERSION == 3
            fmi3Boolean event, term, early;
            fmi3Float64 last;
            check(do_step(inst, t, t_next - t, fmi3True, &event, &term, &early, &last), "DoStep");
#else
            check(do_step(inst, t, t_next - t, fmi2True), "DoStep");
#endif
        } else {  /* classical RK4, M steps over the hold, the inputs held */
            const double h = (t_next - t) / (double)substeps;
            static const double c[4] = {0.0, 0.5, 0.5, 1.0};
            check(get_x(inst, x0, nx), "GetContinuousStates");
            for (long m = 0; m < substeps; m++) {
                const double tm = t + (double)m * h;
                for (int s = 0; s < 4; s++) {
                    for (size_t i = 0; i < nx; i++) x[i] = s ? x0[i] + c[s] * h * kk[s - 1][i] : x0[i];
                    check(set_time(inst, m + 1 == substeps && s == 3 ? t_next : tm + c[s] * h), "SetTime");
                    check(set_x(inst, x, nx), "SetContinuousStates");
                    check(get_dx(inst, kk[s], nx), "GetDerivatives");
                }
                for (size_t i = 0; i < nx; i++)
                    x0[i] += h / 6.0 * (kk[0][i] + 2.0 * kk[1][i] + 2.0 * kk[2][i] + kk[3][i]);
                check(set_time(inst, m + 1 == substeps ? t_next : tm + h), "SetTime");
                check(set_x(inst, x0, nx), "SetContinuousStates");
#if FMI_VERSION == 3
                fmi3Boolean enter_event, term;
                check(completed(inst, fmi3True, &enter_event, &term), "CompletedIntegratorStep");
#else
                fmi2Boolean enter_event, term;
                check(completed(inst, fmi2True, &enter_event, &term), "CompletedIntegratorStep");
#endif
            }
        }
        t = t_next;
    }
    check(terminate(inst), "Terminate");
    free_instance(inst);
    free(u);
    free(times);
    fflush(stdout);
    return 0;
}
