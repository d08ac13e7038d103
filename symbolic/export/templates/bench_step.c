/*
 * bench_step: wall time of single ni_step calls (clock_gettime, CLOCK_MONOTONIC).
 *
 *   bench_step PARAMS.txt IN.csv [CALLS [rt]]
 *
 * Cycles through the samples of IN.csv (the example_replay input format) for CALLS calls
 * (default 100000) after 1000 untimed warm-up calls, timing each call alone, and prints
 *   calls N median_us M p999_us P max_us X rt R floor_median_us FM floor_p999_us FP
 * With `rt`, the process first asks for SCHED_FIFO (as a real-time control loop runs), so
 * other processes do not preempt it; R = 1 if it got it, 0 if not (then timed as usual).
 * The floor is the machine's own: a plain arithmetic loop calibrated to ni_step's median,
 * timed the same way; its tail is what interrupts and the scheduler add to any work that long.
 */
#define _POSIX_C_SOURCE 199309L

#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "example_samples.h"
#include "nullimpact_controller.h"

#define MAX_ROWS 100000
#define MAX_CALLS 1000000

static double rows[MAX_ROWS][NI_COLUMNS];
static double elapsed_us[MAX_CALLS];

static double elapsed(const struct timespec *t0, const struct timespec *t1)
{
    return (double) (t1->tv_sec - t0->tv_sec) * 1e6 + (double) (t1->tv_nsec - t0->tv_nsec) * 1e-3;
}

static double busy(long iterations)
{
    volatile double x = 1.0;
    long i;
    for (i = 0; i < iterations; ++i) {
        x = x * 1.0000001 + 1e-9;
    }
    return x;
}

static int compare(const void *a, const void *b)
{
    double x = *(const double *) a, y = *(const double *) b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    double tau[NI_N_JOINTS], sink = 0.0, median, p999, worst, shortest;
    ni_params params;
    ni_state state;
    struct timespec t0, t1;
    long calls = 100000, i, iterations;
    int n_rows, k = 0, rt = 0;
    if (argc < 3 || argc > 5 || (argc == 5 && strcmp(argv[4], "rt") != 0)) {
        fprintf(stderr, "usage: %s PARAMS.txt IN.csv [CALLS [rt]]\n", argv[0]);
        return 2;
    }
    if (argc >= 4) {
        calls = strtol(argv[3], NULL, 10);
    }
    if (calls < 1 || calls > MAX_CALLS) {
        fprintf(stderr, "CALLS must be in [1, %d]\n", MAX_CALLS);
        return 2;
    }
    if (ni_read_params(argv[1], &params) != 0) {
        return 2;
    }
    n_rows = ni_read_samples(argv[2], rows, MAX_ROWS);
    if (n_rows <= 0 || ni_init(&state, &params, rows[0] + 1) != NI_OK) {
        fprintf(stderr, "%s: no usable samples (or ni_init failed at the first)\n", argv[2]);
        return 2;
    }
    if (argc == 5) {
        struct sched_param sp;
        sp.sched_priority = sched_get_priority_min(SCHED_FIFO) + 10;
        rt = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    }
    for (i = 0; i < 1000; ++i) { /* warm-up: caches, branch predictors, page faults */
        const double *r = rows[i % n_rows];
        sink += (double) ni_step(&state, &params, r[0], r + 1, r + 1 + NI_N_JOINTS, r + 1 + 2 * NI_N_JOINTS, tau);
    }
    ni_init(&state, &params, rows[0] + 1);
    for (i = 0; i < calls; ++i) {
        const double *r = rows[k];
        int status;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        status = ni_step(&state, &params, r[0], r + 1, r + 1 + NI_N_JOINTS, r + 1 + 2 * NI_N_JOINTS, tau);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        elapsed_us[i] = elapsed(&t0, &t1);
        sink += tau[0] + (double) status;
        if (++k == n_rows) {
            k = 0;
            ni_init(&state, &params, rows[0] + 1);
        }
    }
    qsort(elapsed_us, (size_t) calls, sizeof elapsed_us[0], compare);
    median = elapsed_us[calls / 2];
    p999 = elapsed_us[(long) (0.999 * (double) (calls - 1))];
    worst = elapsed_us[calls - 1];
    /* the floor: calibrate the loop to the median, then time it like ni_step */
    for (iterations = 16; iterations < (1L << 30); iterations *= 2) {
        clock_gettime(CLOCK_MONOTONIC, &t0);
        sink += busy(iterations);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        if (elapsed(&t0, &t1) >= median) {
            break;
        }
    }
    for (i = 0, shortest = 1e30; i < 20; ++i) { /* the least disturbed of 20 timings */
        clock_gettime(CLOCK_MONOTONIC, &t0);
        sink += busy(iterations);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        shortest = elapsed(&t0, &t1) < shortest ? elapsed(&t0, &t1) : shortest;
    }
    iterations = (long) ((double) iterations * median / shortest) + 1;
    for (i = 0; i < calls; ++i) {
        clock_gettime(CLOCK_MONOTONIC, &t0);
        sink += busy(iterations);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        elapsed_us[i] = elapsed(&t0, &t1);
    }
    qsort(elapsed_us, (size_t) calls, sizeof elapsed_us[0], compare);
    printf("calls %ld median_us %.4f p999_us %.4f max_us %.4f rt %d floor_median_us %.4f floor_p999_us %.4f\n",
           calls, median, p999, worst, rt, elapsed_us[calls / 2], elapsed_us[(long) (0.999 * (double) (calls - 1))]);
    return sink == sink ? 0 : 1; /* keeps the calls from being optimised away */
}
