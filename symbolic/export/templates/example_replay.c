/*
 * example_replay: run the exported controller over a recorded trajectory.
 *
 *   example_replay PARAMS.txt IN.csv [OUT.csv]
 *
 * IN.csv: one header line, then one row per control sample:
 *   t, q_1..q_n, qd_1..qd_n, f_1..f_m[, w_1..w_m]   (s, rad, rad/s, N, -; see README.md)
 * f is the contact force the sensor sees, w the sample's unit-variance noise (ni_step's
 * `noise`; a row without w steps with noise NULL, as on a real robot).
 * OUT.csv (default: standard output): a header line, then per row
 *   t, tau_1..tau_n, status, u_1..u_m, impacted, fr_1..fr_m
 * (N m; status 0 = NI_OK; fr: the force the switch read, state.force_read, N)
 * Doubles are printed with %.17g, so they read back bit-exactly.
 * The controller is initialised at the first row's q. Exit code: 0 if every sample was
 * NI_OK, 1 if some were not (their rows hold tau = 0 and the status), 2 on bad input.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "example_params.h"
#include "nullimpact_controller.h"

static void write_header(FILE *out)
{
    int i;
    fprintf(out, "t");
    for (i = 0; i < NI_N_JOINTS; ++i) {
        fprintf(out, ",tau_%d", i + 1);
    }
    fprintf(out, ",status");
    for (i = 0; i < NI_TASK_DIM; ++i) {
        fprintf(out, ",u_%d", i + 1);
    }
    fprintf(out, ",impacted");
    for (i = 0; i < NI_TASK_DIM; ++i) {
        fprintf(out, ",fr_%d", i + 1);
    }
    fprintf(out, "\n");
}

static void write_row(FILE *out, double t, const double *tau, int status, const ni_state *s)
{
    int i;
    fprintf(out, "%.17g", t);
    for (i = 0; i < NI_N_JOINTS; ++i) {
        fprintf(out, ",%.17g", tau[i]);
    }
    fprintf(out, ",%d", status);
    for (i = 0; i < NI_TASK_DIM; ++i) {
        fprintf(out, ",%.17g", s->u[i]);
    }
    fprintf(out, ",%d", s->impacted);
    for (i = 0; i < NI_TASK_DIM; ++i) {
        fprintf(out, ",%.17g", s->force_read[i]);
    }
    fprintf(out, "\n");
}

int main(int argc, char **argv)
{
    char line[NI_LINE_MAX];
    double row[NI_COLUMNS], tau[NI_N_JOINTS];
    ni_params params;
    ni_state state;
    FILE *in, *out = stdout;
    int number = 0, initialised = 0, failures = 0, status;
    if (argc < 3 || argc > 4) {
        fprintf(stderr, "usage: %s PARAMS.txt IN.csv [OUT.csv]\n", argv[0]);
        return 2;
    }
    if (ni_read_params(argv[1], &params) != 0) {
        return 2;
    }
    in = fopen(argv[2], "r");
    if (!in) {
        fprintf(stderr, "cannot open %s\n", argv[2]);
        return 2;
    }
    if (argc == 4 && !(out = fopen(argv[3], "w"))) {
        fprintf(stderr, "cannot write %s\n", argv[3]);
        fclose(in);
        return 2;
    }
    write_header(out);
    while (fgets(line, sizeof line, in)) {
        ++number;
        if (number == 1) {
            continue; /* header */
        }
        if (ni_parse_sample(line, row) != 0) {
            fprintf(stderr, "%s:%d: expected %d numbers (t, q, qd, f) or %d (t, q, qd, f, w)\n", argv[2], number,
                    NI_COL_NOISE, NI_COLUMNS);
            failures = -1;
            break;
        }
        if (!initialised) {
            status = ni_init(&state, &params, row + 1);
            if (status != NI_OK) {
                fprintf(stderr, "ni_init at %s:%d: %s\n", argv[2], number, ni_status_string(status));
                failures = -1;
                break;
            }
            initialised = 1;
        }
        status = ni_step(&state, &params, row[0], row + 1, row + 1 + NI_N_JOINTS, row + NI_COL_F,
                         row + NI_COL_NOISE, tau);
        if (status != NI_OK) {
            ++failures;
        }
        write_row(out, row[0], tau, status, &state);
    }
    fclose(in);
    if (out != stdout && fclose(out) != 0) {
        fprintf(stderr, "cannot write %s\n", argv[3]);
        return 2;
    }
    return failures < 0 ? 2 : failures > 0;
}
