/*
 * Reading an ni_params and a samples CSV, for the example programs (not part of the
 * library, which does no I/O). One parameter per line: its ni_params field name, then its
 * value(s) separated by spaces; `#` starts a comment. strategy is a name: none, normal,
 * velocity or velocity+force; null_flow is a name of NI_NULL_FLOW_NAMES (ni_config.h).
 * Every field must be given.
 */
#ifndef NI_EXAMPLE_PARAMS_H
#define NI_EXAMPLE_PARAMS_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nullimpact_controller.h"

#define NI_LINE_MAX 8192
#define NI_COLUMNS (1 + 2 * NI_N_JOINTS + NI_TASK_DIM) /* t, q, qd, f of one sample */

/* Parse `count` numbers from text into out; returns 0 on success. */
static int ni_parse_numbers(const char *text, double *out, int count)
{
    char *end;
    int i;
    for (i = 0; i < count; ++i) {
        out[i] = strtod(text, &end);
        if (end == text) {
            return -1;
        }
        text = end;
        while (*text == ' ' || *text == '\t' || *text == ',') {
            ++text;
        }
    }
    return (*text == '\0' || *text == '\n' || *text == '\r' || *text == '#') ? 0 : -1;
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
};

/* Returns 0 on success; on failure prints one line naming the file, line and key. */
static int ni_read_params(const char *path, ni_params *p)
{
    char line[NI_LINE_MAX];
    static const char *const strategies[] = {"none", "normal", "velocity", "velocity+force"};
    static const char *const flows[] = NI_NULL_FLOW_NAMES;
    const struct ni_field fields[] = {
        {"start", NI_TASK_DIM, p->start},
        {"direction", NI_TASK_DIM, p->direction},
        {"speed", 1, &p->speed},
        {"ramp_time", 1, &p->ramp_time},
        {"kp", NI_TASK_DIM, p->kp},
        {"kd", NI_TASK_DIM, p->kd},
        {"kn", 1, &p->kn},
        {"kappa", 1, &p->kappa},
        {"impact_threshold", 1, &p->impact_threshold},
        {"wall_normal", NI_TASK_DIM, p->wall_normal},
        {"dt", 1, &p->dt},
        {"max_condition", 1, &p->max_condition},
        {"strategy", 0, NULL},
        {"null_flow", 0, NULL}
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
