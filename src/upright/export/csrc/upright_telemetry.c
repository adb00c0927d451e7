/* upright_telemetry.c — part of upright (src/upright/export/csrc), the same in every export. */
#include <math.h>
#include "upright_telemetry.h"

/* n's decimal digits at p, `width` of them with leading zeros (0: as many as n has); at most
   end - p; the count, or -1. 32-bit divisions cost an AVR ~650 cycles, 16-bit ones ~200:
   n is cut into 4-digit chunks once, and each chunk's digits come from 16-bit arithmetic. */
static int put_digits(char *p, char *end, unsigned long n, int width) {
    char digits[12];
    int count = 0, i;
    unsigned int rest;
    while (n >= 10000UL) {  /* the low 4-digit chunks, all four digits each */
        unsigned int chunk = (unsigned int)(n % 10000UL);
        n /= 10000UL;
        for (i = 0; i < 4; ++i) {
            digits[count++] = (char)('0' + chunk % 10U);
            chunk /= 10U;
        }
    }
    rest = (unsigned int)n;  /* < 10000 */
    do {
        digits[count++] = (char)('0' + rest % 10U);
        rest /= 10U;
    } while (rest > 0U);
    while (count < width) digits[count++] = '0';
    if (end - p < count) return -1;
    for (i = 0; i < count; ++i) p[i] = digits[count - 1 - i];
    return count;
}

/* |v| < 1e9 with `decimals` digits after the point, rounded; "nan" if not finite */
static int put_fixed(char *p, char *end, double v, int decimals) {
    int n, length = 0, i;
    unsigned long whole, part, scale = 1;
    if (!isfinite(v) || fabs(v) >= 1e9) {
        if (end - p < 3) return -1;
        p[0] = 'n'; p[1] = 'a'; p[2] = 'n';
        return 3;
    }
    for (i = 0; i < decimals; ++i) scale *= 10UL;
    if (v < 0) {
        if (p >= end) return -1;
        *p++ = '-';
        length = 1;
        v = -v;
    }
    whole = (unsigned long)v;
    part = (unsigned long)((v - (double)whole) * (double)scale + 0.5);
    if (part >= scale) { part -= scale; whole += 1; }
    n = put_digits(p, end, whole, 0);
    if (n < 0) return -1;
    p += n;
    length += n;
    if (decimals > 0) {
        if (p >= end) return -1;
        *p++ = '.';
        n = put_digits(p, end, part, decimals);
        if (n < 0) return -1;
        length += n + 1;
    }
    return length;
}

int up_telemetry_part(char *buf, int size, int length, int field, unsigned long t_us,
                      const float *values, int count, float battery) {
    char *p = buf + length, *end = buf + size - 1;  /* room for the newline */
    int n;
    if (length < 0 || length >= size) return 0;
    if (field == 0) {  /* the time from its integers (a float keeps 7 digits) */
        n = put_digits(p, end, t_us / 1000000UL, 0);
        if (n < 0 || p + n >= end) return 0;
        p += n;
        *p++ = '.';
        n = put_digits(p, end, t_us % 1000000UL, 6);
        if (n < 0) return 0;
        return (int)(p + n - buf);
    }
    if (field <= count + 1) {  /* a channel, a duty, then the battery */
        double v = field <= count ? (double)values[field - 1] : (double)battery;
        if (p >= end) return 0;
        *p++ = ',';
        n = put_fixed(p, end, v, field <= count ? 6 : 3);
        if (n < 0) return 0;
        return (int)(p + n - buf);
    }
    {  /* NMEA's check: the XOR of every byte before the '*', two hex digits */
        static const char hex[] = "0123456789ABCDEF";
        unsigned char check = 0;
        const char *q;
        for (q = buf; q < p; ++q) check ^= (unsigned char)*q;
        if (p + 3 >= buf + size) return 0;
        *p++ = '*';
        *p++ = hex[check >> 4];
        *p++ = hex[check & 15];
        *p++ = '\n';
    }
    return (int)(p - buf);
}

int up_telemetry_line(char *buf, int size, unsigned long t_us, const float *values, int count,
                      float battery) {
    int field, length = 0;
    for (field = 0; field <= count + 2; ++field) {
        length = up_telemetry_part(buf, size, length, field, t_us, values, count, battery);
        if (length == 0) return 0;
    }
    return length;
}
