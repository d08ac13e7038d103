"""The eq. 18 index switch at one control sample, shared by the simulator and the export."""

from __future__ import annotations

import casadi as ca


def index_switch(force, u, impacted, threshold, force_switch):
    """(u_next, impacted_next, ‖F‖) for the sensed force F at one sample (SX or MX).

    A sample with ‖F‖ > threshold is an impact (the first one is the first impact); with the
    force switch on, u becomes F/‖F‖ at every such sample; otherwise u is held.
    """
    fnorm = ca.norm_2(force)
    hit = fnorm > threshold
    switch = ca.logic_and(hit, force_switch > 0.5)
    u_next = ca.if_else(switch, force / ca.fmax(fnorm, 1e-300), u)
    return u_next, ca.fmax(impacted, hit), fnorm
