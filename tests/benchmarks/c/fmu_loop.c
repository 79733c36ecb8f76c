/* The limit for FmuPlant.step: the same FMI calls (setReal, doStep, getReal/Integer/Boolean) from a
 * plain C loop, linked with the FMU's own sources. Usage: fmu_loop GUID N VR_torque VR_grade
 * VR_out0..VR_out8 VR_gear VR_shift VR_refused. Prints microseconds per step. */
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
    fmi2ValueReference vin[2], vout[9], vint[1], vbool[2];
    double in[2] = {1500.0, 0.0}, out[9];
    int gear[1], flags[2], g = 1;
    long n;
    struct timespec a, b;
    if (argc != 17) { fprintf(stderr, "usage: see source\n"); return 2; }
    n = atol(argv[2]);
    vin[0] = atoi(argv[3]); vin[1] = atoi(argv[4]);
    for (int k = 0; k < 9; k++) vout[k] = atoi(argv[5 + k]);
    vint[0] = atoi(argv[14]); vbool[0] = atoi(argv[15]); vbool[1] = atoi(argv[16]);
    fmi2Component c = fmi2Instantiate("loop", fmi2CoSimulation, argv[1], "", &cb, 0, 0);
    if (!c) return 1;
    fmi2SetupExperiment(c, 0, 0, 0, 0, 0);
    fmi2EnterInitializationMode(c);
    fmi2ExitInitializationMode(c);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long k = 0; k < n; k++) {
        fmi2SetReal(c, vin, 2, in);
        if (fmi2DoStep(c, k * 0.1, 0.1, 1) != fmi2OK) return 1;
        fmi2GetReal(c, vout, 9, out);
        fmi2GetInteger(c, vint, 1, gear);
        fmi2GetBoolean(c, vbool, 2, flags);
        (void)g;
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.4f\n", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / (double)n / 1000.0);
    fmi2FreeInstance(c);
    return 0;
}
