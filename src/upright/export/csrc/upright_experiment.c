/* upright_experiment.c — part of upright (src/upright/export/csrc), the same in every export. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "upright_experiment.h"

/* the numbers after `word` on the line: how many (up to n), or -1 if anything else is there */
static int numbers(const char *line, const char *word, double *out, int n) {
    const char *p = line;
    char *end;
    size_t length = strlen(word);
    int count = 0;
    while (*p == ' ' || *p == '\t') ++p;
    if (strncmp(p, word, length) != 0 || (p[length] != ' ' && p[length] != '\t')) return -1;
    p += length;
    while (count < n) {
        double v = strtod(p, &end);
        if (end == p) break;
        if (!isfinite(v)) return -1;
        out[count++] = v;
        p = end;
    }
    while (*p == ' ' || *p == '\t') ++p;
    if (*p == '\r') ++p;
    return *p == '\0' ? count : -1;
}

int up_parse_duty(const char *line, double *duty) {
    double d;
    if (numbers(line, "duty", &d, 1) != 1 || d < -1.0 || d > 1.0) return 0;
    *duty = d;
    return 1;
}

int up_parse_balance(const char *line, double *speed, double *amplitude) {
    double v[2];
    if (numbers(line, "balance", v, 2) != 2 || fabs(v[0]) > 1.0 || v[1] < 0.0 || v[1] > 0.2)
        return 0;
    *speed = v[0];
    *amplitude = v[1];
    return 1;
}

int up_parse_gains(const char *line, double k[4]) {
    double v[4];
    int n;
    if (numbers(line, "gains", v, 4) != 4) return 0;
    for (n = 0; n < 4; ++n) k[n] = v[n];
    return 1;
}
