/* upright_telemetry.h — part of upright (src/upright/export/csrc), the same in every export. A telemetry line. */
#ifndef UPRIGHT_TELEMETRY_H
#define UPRIGHT_TELEMETRY_H
#ifdef __cplusplus
extern "C" {
#endif
/* One CSV row, "t,channels...,duties...,battery
" (t in s from micros, 6 decimals; the
   channels and duties 6 significant decimals; the battery 3), into buf (size bytes); the
   length written, or 0 if it does not fit. No printf: AVR's cannot print a float. */
int up_telemetry_line(char *buf, int size, unsigned long t_us, const float *values, int count,
                      float battery);
/* The line a field at a time, appended at buf + length: field 0 the time, 1..count the
   values, count + 1 the battery, count + 2 the check and the newline; the new length, or 0
   if it does not fit. (up_telemetry_line is these in a row: the sketch spreads them over
   ticks, the formatting costing an AVR thousands of cycles a field.) */
int up_telemetry_part(char *buf, int size, int length, int field, unsigned long t_us,
                      const float *values, int count, float battery);
#ifdef __cplusplus
}
#endif
#endif
