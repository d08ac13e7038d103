/*
 * bench_step: wall time of single ni_step calls (clock_gettime, CLOCK_MONOTONIC), set up as
 * a real-time loop sets itself up, with the machine's own tail measured in the same run.
 *
 *   bench_step PARAMS.txt IN.csv [CALLS [rt] [paced]]
 *
 * Set-up (each reported, none hides cost): mlockall (no page faults later), a pre-faulted
 * stack, with `rt` SCHED_FIFO (other processes cannot preempt the loop); 1000 warm-up calls,
 * timed and reported but not counted (cold caches, first touches of the work arrays).
 * Then CALLS rounds (default 100000), cycling through the samples of IN.csv (the
 * example_replay input format, noise columns included when it has them); each round times,
 * alone and in this order:
 *   - one ni_step call;
 *   - the floor: a plain arithmetic loop calibrated to ni_step's warm median, i.e. the same
 *     time on the CPU without ni_step's memory traffic; its tail is what interrupts, the
 *     hypervisor and the scheduler add to any work that long;
 *   - an empty call (two clock reads): the timer's own cost and tail.
 * With `paced`, each round first sleeps to the next 1 ms tick (clock_nanosleep, absolute
 * time), as a 1 kHz loop does: ni_step then starts with whatever the sleep left in the caches.
 * Every timing is kept (no outlier dropped). One line on stdout, key value pairs:
 *   paced D calls N median_us M p999_us P max_us X rt R locked L first_us F warmup_max_us W
 *   floor_median_us FM floor_p999_us FP floor_max_us FX empty_median_us EM empty_p999_us EP
 *   slow_frac S floor_slow_frac FS minflt A majflt B nivcsw C
 * slow_frac (floor_slow_frac) is the fraction of ni_step (floor) timings above their median
 * + 5 us, i.e. hit by an interruption; minflt, majflt and nivcsw (involuntary context
 * switches) are getrusage's counts over the timed rounds.
 */
#define _POSIX_C_SOURCE 200112L

#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <time.h>

#include "example_samples.h"
#include "nullimpact_controller.h"

#define MAX_ROWS 10000
#define MAX_CALLS 200000
#define WARMUP 1000
#define STACK_PREFAULT (256 * 1024)
#define SLOW_US 5.0

static double rows[MAX_ROWS][NI_COLUMNS];
static double step_us[MAX_CALLS], floor_us[MAX_CALLS], empty_us[MAX_CALLS], warm_us[WARMUP];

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

/* Sort x[0..n) and return its median; *p999 and *worst get the 99.9th percentile and the max. */
static double quantiles(double *x, long n, double *p999, double *worst)
{
    qsort(x, (size_t) n, sizeof x[0], compare);
    *p999 = x[(long) (0.999 * (double) (n - 1))];
    *worst = x[n - 1];
    return x[n / 2];
}

static double slow_fraction(const double *sorted, long n, double median)
{
    long i = n;
    while (i > 0 && sorted[i - 1] > median + SLOW_US) {
        --i;
    }
    return (double) (n - i) / (double) n;
}

/* Touch the stack the loop will use, so its pages are mapped (and locked) before timing. */
static double prefault_stack(void)
{
    volatile unsigned char page[STACK_PREFAULT];
    size_t i;
    for (i = 0; i < sizeof page; i += 512) {
        page[i] = (unsigned char) i;
    }
    return (double) page[sizeof page / 2];
}

/* Iterations of busy() that take `target_us`, from the least disturbed of 20 timings. */
static long calibrate(double target_us, double *sink)
{
    struct timespec t0, t1;
    double shortest = 1e30;
    long iterations, i;
    for (iterations = 16; iterations < (1L << 30); iterations *= 2) {
        clock_gettime(CLOCK_MONOTONIC, &t0);
        *sink += busy(iterations);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        if (elapsed(&t0, &t1) >= target_us) {
            break;
        }
    }
    for (i = 0; i < 20; ++i) {
        clock_gettime(CLOCK_MONOTONIC, &t0);
        *sink += busy(iterations);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        shortest = elapsed(&t0, &t1) < shortest ? elapsed(&t0, &t1) : shortest;
    }
    return (long) ((double) iterations * target_us / shortest) + 1;
}

int main(int argc, char **argv)
{
    double tau[NI_N_JOINTS], sink = 0.0, median, p999, worst, f_median, f_p999, f_worst, e_median, e_p999, e_worst;
    double first, w_median, w_p999, w_worst;
    ni_params params;
    ni_state state;
    struct timespec t0, t1;
    struct rusage before, after;
    struct timespec tick;
    long calls = 100000, i, iterations;
    int n_rows, k = 0, rt = 0, locked, want_rt = 0, paced = 0, a;
    for (a = 4; a < argc; ++a) {
        want_rt |= strcmp(argv[a], "rt") == 0;
        paced |= strcmp(argv[a], "paced") == 0;
    }
    if (argc < 3 || argc > 6 || argc - 4 > want_rt + paced) {
        fprintf(stderr, "usage: %s PARAMS.txt IN.csv [CALLS [rt] [paced]]\n", argv[0]);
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
    sink += prefault_stack();
    locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    if (want_rt) {
        struct sched_param sp;
        sp.sched_priority = sched_get_priority_min(SCHED_FIFO) + 10;
        rt = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    }
    for (i = 0; i < WARMUP; ++i) { /* timed, reported, not counted */
        const double *r = rows[i % n_rows];
        clock_gettime(CLOCK_MONOTONIC, &t0);
        sink += (double) ni_step(&state, &params, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, r + NI_COL_NOISE, tau);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        warm_us[i] = elapsed(&t0, &t1);
    }
    first = warm_us[0];
    w_median = quantiles(warm_us + WARMUP / 2, WARMUP / 2, &w_p999, &w_worst); /* the warm half */
    qsort(warm_us, WARMUP, sizeof warm_us[0], compare);
    iterations = calibrate(w_median, &sink);
    ni_init(&state, &params, rows[0] + 1);
    getrusage(RUSAGE_SELF, &before);
    clock_gettime(CLOCK_MONOTONIC, &tick);
    for (i = 0; i < calls; ++i) {
        const double *r = rows[k];
        int status;
        if (paced) { /* sleep to the next period's start */
            tick.tv_nsec += 1000000L;
            if (tick.tv_nsec >= 1000000000L) {
                tick.tv_nsec -= 1000000000L;
                ++tick.tv_sec;
            }
            while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &tick, NULL) != 0) {
            }
        }
        clock_gettime(CLOCK_MONOTONIC, &t0);
        status = ni_step(&state, &params, r[0], r + 1, r + 1 + NI_N_JOINTS, r + NI_COL_F, r + NI_COL_NOISE, tau);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        step_us[i] = elapsed(&t0, &t1);
        sink += tau[0] + (double) status;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        sink += busy(iterations);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        floor_us[i] = elapsed(&t0, &t1);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        empty_us[i] = elapsed(&t0, &t1);
        if (++k == n_rows) {
            k = 0;
            ni_init(&state, &params, rows[0] + 1);
        }
    }
    getrusage(RUSAGE_SELF, &after);
    median = quantiles(step_us, calls, &p999, &worst);
    f_median = quantiles(floor_us, calls, &f_p999, &f_worst);
    e_median = quantiles(empty_us, calls, &e_p999, &e_worst);
    printf("paced %d calls %ld median_us %.4f p999_us %.4f max_us %.4f rt %d locked %d first_us %.4f warmup_max_us %.4f "
           "floor_median_us %.4f floor_p999_us %.4f floor_max_us %.4f empty_median_us %.4f empty_p999_us %.4f "
           "slow_frac %.6f floor_slow_frac %.6f minflt %ld majflt %ld nivcsw %ld\n",
           paced, calls, median, p999, worst, rt, locked, first, warm_us[WARMUP - 1], f_median, f_p999, f_worst,
           e_median, e_p999, slow_fraction(step_us, calls, median), slow_fraction(floor_us, calls, f_median),
           after.ru_minflt - before.ru_minflt, after.ru_majflt - before.ru_majflt,
           after.ru_nivcsw - before.ru_nivcsw);
    return sink == sink ? 0 : 1; /* keeps the calls from being optimised away */
}
