/* upright_experiment.h — part of upright (src/upright/export/csrc), the same in every export. A duty line. */
#ifndef UPRIGHT_EXPERIMENT_H
#define UPRIGHT_EXPERIMENT_H
#ifdef __cplusplus
extern "C" {
#endif
/* "duty D" (D in [-1, 1]; spaces or tabs between, a trailing CR allowed): 1 and D in *duty,
   or 0 (*duty untouched) for anything else. */
int up_parse_duty(const char *line, double *duty);
/* "balance V A" (V m/s, |V| <= 1; A the excitation's duty, in [0, 0.2]): 1 and the two in
   *speed, *amplitude, or 0 (both untouched) for anything else. */
int up_parse_balance(const char *line, double *speed, double *amplitude);
/* "gains K1 K2 K3 K4" (the state feedback's new gains, finite): 1 and the four in k, or 0 (k
   untouched) for anything else (an export with --retune reads it). */
int up_parse_gains(const char *line, double k[4]);
#ifdef __cplusplus
}
#endif
#endif
