/* upright_command.h — part of upright (src/upright/export/csrc), the same in every export. A serial command line. */
#ifndef UPRIGHT_COMMAND_H
#define UPRIGHT_COMMAND_H
#ifdef __cplusplus
extern "C" {
#endif
/* "speed yaw_rate" (m/s, rad/s; spaces, tabs or one comma between; a trailing CR allowed):
   1 and the two numbers in command[], or 0 (command[] untouched) for anything else. */
int up_parse_command(const char *line, double command[2]);
#ifdef __cplusplus
}
#endif
#endif
