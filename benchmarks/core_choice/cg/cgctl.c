/* Callgrind client requests for ctypes: count only the instructions between start() and
   stop() (run valgrind with --instr-atstart=no). Build: gcc -O2 -shared -fPIC. */
#include <valgrind/callgrind.h>
void cg_start(void) { CALLGRIND_START_INSTRUMENTATION; CALLGRIND_ZERO_STATS; }
void cg_stop(void) { CALLGRIND_DUMP_STATS_AT("fit"); CALLGRIND_STOP_INSTRUMENTATION; }
