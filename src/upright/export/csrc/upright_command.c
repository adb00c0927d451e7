/* upright_command.c — part of upright (src/upright/export/csrc), the same in every export. */
#include <math.h>
#include <stdlib.h>
#include "upright_command.h"

static const char *skip(const char *p) {
    while (*p == ' ' || *p == '\t') ++p;
    return p;
}

int up_parse_command(const char *line, double command[2]) {
    const char *p = skip(line);
    char *end;
    double v, w;
    v = strtod(p, &end);
    if (end == p) return 0;
    p = skip(end);
    if (*p == ',') p = skip(p + 1);
    w = strtod(p, &end);
    if (end == p) return 0;
    p = skip(end);
    if (*p == '\r') ++p;
    if (*p != '\0' || !isfinite(v) || !isfinite(w)) return 0;
    command[0] = v;
    command[1] = w;
    return 1;
}
