/* The assistant FMU's per-step cost without Python: the FMI calls of one communication step (setReal,
 * setInteger, setBoolean, doStep, getReal, getInteger, getBoolean) from a plain C loop, linked with the
 * FMU's own sources, over recorded inputs. Usage: assistant_loop GUID INPUTS N REPEATS VR_real_in0..7
 * VR_gear VR_visible VR_shifting VR_real_out0..2 VR_gear_request VR_flag0..1, INPUTS a file of N rows of
 * 11 doubles (the 8 Real inputs, gear, lead_visible, shifting). Prints ns per step, the best repeat. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; (void)c;
    if (s > fmi2Warning) fprintf(stderr, "FMU error: %s\n", m);
}

int main(int argc, char **argv) {
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vr_in[8], vr_gear, vr_bool_in[2], vr_out[3], vr_gear_out, vr_flags[2];
    double *rows, out[3], best = 1e300, sink = 0.0;
    int gear_out, flags[2];
    long n, reps, k, r;
    FILE *f;
    fmi2Component c;
    if (argc != 22) { fprintf(stderr, "usage: see source\n"); return 2; }
    n = atol(argv[3]);
    reps = atol(argv[4]);
    for (k = 0; k < 8; k++) vr_in[k] = (fmi2ValueReference)atoi(argv[5 + k]);
    vr_gear = (fmi2ValueReference)atoi(argv[13]);
    vr_bool_in[0] = (fmi2ValueReference)atoi(argv[14]);
    vr_bool_in[1] = (fmi2ValueReference)atoi(argv[15]);
    for (k = 0; k < 3; k++) vr_out[k] = (fmi2ValueReference)atoi(argv[16 + k]);
    vr_gear_out = (fmi2ValueReference)atoi(argv[19]);
    vr_flags[0] = (fmi2ValueReference)atoi(argv[20]);
    vr_flags[1] = (fmi2ValueReference)atoi(argv[21]);
    rows = (double *)malloc(sizeof(double) * 11 * (size_t)n);
    f = fopen(argv[2], "rb");
    if (!rows || !f || fread(rows, sizeof(double) * 11, (size_t)n, f) != (size_t)n) return 1;
    fclose(f);
    c = fmi2Instantiate("loop", fmi2CoSimulation, argv[1], "", &cb, 0, 0);
    if (!c) return 1;
    for (r = 0; r < reps; r++) {
        struct timespec a, b;
        double ns;
        if (r) fmi2Reset(c);
        fmi2SetupExperiment(c, 0, 0, 0.0, 0, 0);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < n; k++) {
            const double *x = rows + 11 * k;
            fmi2Integer gear = (fmi2Integer)x[8];
            fmi2Boolean b_in[2];
            b_in[0] = x[9] != 0.0;
            b_in[1] = x[10] != 0.0;
            fmi2SetReal(c, vr_in, 8, x);
            fmi2SetInteger(c, &vr_gear, 1, &gear);
            fmi2SetBoolean(c, vr_bool_in, 2, b_in);
            if (fmi2DoStep(c, (double)k * 0.1, 0.1, 1) != fmi2OK) return 1;
            fmi2GetReal(c, vr_out, 3, out);
            fmi2GetInteger(c, &vr_gear_out, 1, &gear_out);
            fmi2GetBoolean(c, vr_flags, 2, flags);
            sink += out[0] + gear_out + flags[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns = ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)n;
        if (ns < best) best = ns;
    }
    printf("%.2f\n", best);
    fprintf(stderr, "checksum %g\n", sink);
    fmi2FreeInstance(c);
    free(rows);
    return 0;
}
