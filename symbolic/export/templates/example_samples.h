/*
 * Reading a whole samples CSV (t, q, qd, f and optionally w per row) into memory, for bench_step and tests
 * (example_replay streams its input instead). Not part of the library.
 */
#ifndef NI_EXAMPLE_SAMPLES_H
#define NI_EXAMPLE_SAMPLES_H

#include "example_params.h"

/* Read up to max_rows samples (t, q, qd, f[, w]; w = 0 where a row has none) of a CSV with one
 * header line; returns the number read, or -1 (with one line on stderr) if the file cannot be
 * read or a row is bad. */
static int ni_read_samples(const char *path, double (*rows)[NI_COLUMNS], int max_rows)
{
    char line[NI_LINE_MAX];
    int n = 0, number = 0;
    FILE *fh = fopen(path, "r");
    if (!fh) {
        fprintf(stderr, "cannot open %s\n", path);
        return -1;
    }
    while (n < max_rows && fgets(line, sizeof line, fh)) {
        if (++number == 1) {
            continue; /* header */
        }
        if (ni_parse_sample(line, rows[n]) != 0) {
            fprintf(stderr, "%s:%d: expected %d numbers (t, q, qd, f) or %d (t, q, qd, f, w)\n", path, number,
                    NI_COL_NOISE, NI_COLUMNS);
            fclose(fh);
            return -1;
        }
        ++n;
    }
    fclose(fh);
    return n;
}

#endif /* NI_EXAMPLE_SAMPLES_H */
