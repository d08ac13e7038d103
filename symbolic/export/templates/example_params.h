/*
 * Reading an ni_params and a samples CSV, for the example programs (not part of the
 * library, which does no I/O). One parameter per line: its ni_params field name, then its
 * value(s) separated by spaces; `#` starts a comment. strategy is a name: none, normal,
 * velocity or velocity+force; null_flow is a name of NI_NULL_FLOW_NAMES (ni_config.h);
 * sense_delay, control_delay and speed_cap are whole numbers. Every field must be given.
 */
#ifndef NI_EXAMPLE_PARAMS_H
#define NI_EXAMPLE_PARAMS_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nullimpact_controller.h"

#define NI_LINE_MAX 8192
#define NI_COL_F (1 + 2 * NI_N_JOINTS)          /* column of f_1 in a sample row */
#define NI_COL_NOISE (NI_COL_F + NI_TASK_DIM)   /* column of w_1 */
#define NI_COLUMNS (NI_COL_NOISE + NI_TASK_DIM) /* t, q, qd, f, w of one sample */

static int ni_at_end(const char *text)
{
    return *text == '\0' || *text == '\n' || *text == '\r' || *text == '#';
}

/* Parse up to `count` numbers from text into out; returns how many, or -1 if anything but
 * separators and a comment follows them. */
static int ni_parse_some(const char *text, double *out, int count)
{
    char *end;
    int i;
    for (i = 0; i < count && !ni_at_end(text); ++i) {
        out[i] = strtod(text, &end);
        if (end == text) {
            return -1;
        }
        text = end;
        while (*text == ' ' || *text == '\t' || *text == ',') {
            ++text;
        }
    }
    return ni_at_end(text) ? i : -1;
}

/* Parse exactly `count` numbers from text into out; returns 0 on success. */
static int ni_parse_numbers(const char *text, double *out, int count)
{
    return ni_parse_some(text, out, count) == count ? 0 : -1;
}

/* One sample row: t, q_1..q_n, qd_1..qd_n, f_1..f_m, then optionally the noise samples
 * w_1..w_m (zeros when the row has none: a recording of a real robot). Returns 0 on success. */
static int ni_parse_sample(const char *text, double *row)
{
    int i, got = ni_parse_some(text, row, NI_COLUMNS);
    if (got == NI_COL_NOISE) {
        for (i = NI_COL_NOISE; i < NI_COLUMNS; ++i) {
            row[i] = 0.0;
        }
        return 0;
    }
    return got == NI_COLUMNS ? 0 : -1;
}

/* Look the first word of text up in names[0..count-1]; its index goes to out. */
static int ni_parse_name(const char *text, const char *const *names, int count, int *out)
{
    size_t len = strcspn(text, " \t\r\n#");
    int i;
    for (i = 0; i < count; ++i) {
        if (strlen(names[i]) == len && strncmp(text, names[i], len) == 0) {
            *out = i;
            return 0;
        }
    }
    return -1;
}

struct ni_field {
    const char *name;
    int count;
    double *target;
    int *integer; /* a whole number (count 1, target NULL) */
};

/* One whole number of text into out; returns 0 on success. */
static int ni_parse_integer(const char *text, int *out)
{
    double x;
    if (ni_parse_numbers(text, &x, 1) != 0 || !(x >= -1e9 && x <= 1e9) || x != (double) (int) x) {
        return -1;
    }
    *out = (int) x;
    return 0;
}

/* Returns 0 on success; on failure prints one line naming the file, line and key. */
static int ni_read_params(const char *path, ni_params *p)
{
    char line[NI_LINE_MAX];
    static const char *const strategies[] = {"none", "normal", "velocity", "velocity+force"};
    static const char *const flows[] = NI_NULL_FLOW_NAMES;
    const struct ni_field fields[] = {
        {"start", NI_TASK_DIM, p->start, NULL},
        {"direction", NI_TASK_DIM, p->direction, NULL},
        {"speed", 1, &p->speed, NULL},
        {"ramp_time", 1, &p->ramp_time, NULL},
        {"kp", NI_TASK_DIM, p->kp, NULL},
        {"kd", NI_TASK_DIM, p->kd, NULL},
        {"kn", 1, &p->kn, NULL},
        {"kappa", 1, &p->kappa, NULL},
        {"impact_threshold", 1, &p->impact_threshold, NULL},
        {"wall_normal", NI_TASK_DIM, p->wall_normal, NULL},
        {"dt", 1, &p->dt, NULL},
        {"max_condition", 1, &p->max_condition, NULL},
        {"trust_force", 1, &p->trust_force, NULL},
        {"noise_std", 1, &p->noise_std, NULL},
        {"bias", NI_TASK_DIM, p->bias, NULL},
        {"cutoff_hz", 1, &p->cutoff_hz, NULL},
        {"resolution", 1, &p->resolution, NULL},
        {"sense_delay", 1, NULL, &p->sense_delay},
        {"control_delay", 1, NULL, &p->control_delay},
        {"speed_cap", 1, NULL, &p->speed_cap},
        {"speed_limit", 1, NULL, &p->speed_limit},
        {"limit_force", 1, &p->limit_force, NULL},
        {"limit_stiffness", 1, &p->limit_stiffness, NULL},
        {"limit_inv_mass", 1, &p->limit_inv_mass, NULL},
        {"cone", 1, &p->cone, NULL},
        {"limit_accel", 1, &p->limit_accel, NULL},
        {"limit_jerk", 1, &p->limit_jerk, NULL},
        {"strategy", 0, NULL, NULL},
        {"null_flow", 0, NULL, NULL}
    };
    const int n_fields = (int) (sizeof fields / sizeof fields[0]);
    int seen[sizeof fields / sizeof fields[0]];
    int number = 0, i;
    FILE *fh = fopen(path, "r");
    if (!fh) {
        fprintf(stderr, "cannot open parameter file %s\n", path);
        return -1;
    }
    memset(p, 0, sizeof *p);
    memset(seen, 0, sizeof seen);
    while (fgets(line, sizeof line, fh)) {
        char *key = line, *value;
        int bad = -1;
        ++number;
        key += strspn(key, " \t");
        if (*key == '#' || *key == '\n' || *key == '\r' || *key == '\0') {
            continue;
        }
        value = key + strcspn(key, " \t\r\n");
        if (*value) {
            *value++ = '\0';
        }
        value += strspn(value, " \t");
        for (i = 0; i < n_fields; ++i) {
            if (strcmp(key, fields[i].name) == 0) {
                if (fields[i].target) {
                    bad = ni_parse_numbers(value, fields[i].target, fields[i].count);
                } else if (fields[i].integer) {
                    bad = ni_parse_integer(value, fields[i].integer);
                } else if (strcmp(key, "strategy") == 0) {
                    bad = ni_parse_name(value, strategies, 4, &p->strategy);
                } else {
                    bad = ni_parse_name(value, flows, NI_N_NULL_FLOWS, &p->null_flow);
                }
                seen[i] = 1;
                break;
            }
        }
        if (bad) {
            fprintf(stderr, "%s:%d: %s '%s'\n", path, number, i < n_fields ? "bad value for" : "unknown key", key);
            fclose(fh);
            return -1;
        }
    }
    fclose(fh);
    for (i = 0; i < n_fields; ++i) {
        if (!seen[i]) {
            fprintf(stderr, "%s: missing parameter '%s'\n", path, fields[i].name);
            return -1;
        }
    }
    return 0;
}

#endif /* NI_EXAMPLE_PARAMS_H */
