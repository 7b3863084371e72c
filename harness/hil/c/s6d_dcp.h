/* The native runner as a DCP 1.0 slave over UDP_IPv4 (docs/hil-realtime.md §6): the slave state
 * machine, the registration, configuration, information, data and notification PDUs, and the
 * standard's error codes in RSP_nack for a malformed or out-of-state PDU. */
#ifndef S6D_DCP_H
#define S6D_DCP_H

#include "s6d_report.h"

/* Serve the DCP session(s) until deregistered (plan.exit_on_deregister) or a signal; writes the
 * results (s6d_dcp_report) and the rows. 0, or nonzero when the results cannot be written. */
int s6d_dcp_serve(s6d_session *s, s6d_rt *rt);

#endif
