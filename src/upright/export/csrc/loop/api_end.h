/* api_end.h — part of upright (src/upright/export/csrc/loop): the end of both robots'
   upright_loop.h. */
/* Safety: 1 while the motors are cut; how many trips so far. */
int up_tripped(const up_state *s);
int up_trips(const up_state *s);
/* sizeof(up_state), for hosts that allocate it. */
unsigned long up_state_size(void);

#ifdef __cplusplus
}
#endif

#endif /* UPRIGHT_LOOP_H */
