"""The controller's status message, so a bag knows which gains were in force."""

from __future__ import annotations

from heli_common import interfaces
from heli_control.interface import LawReport
from heli_msgs.msg import ControllerStatus


def controller_status(report: LawReport, state_source: str, stamp, run_id: int = 0,
                      node: str = "", run_since=None) -> ControllerStatus:
    """Return the ControllerStatus of report, of controller `node` answering run run_id."""
    msg = ControllerStatus()
    msg.header.stamp = stamp
    msg.run_id = int(run_id)
    msg.node = node
    if run_since is not None:
        msg.run_since = run_since
    msg.mode = report.mode
    msg.state_source = state_source
    for name in ("k", "p", "q", "r"):
        matrix = getattr(report, name.upper())
        if matrix is not None:
            setattr(msg, name, interfaces.matrix_to_msg(matrix))
    msg.controllability_rank = report.controllability_rank
    msg.poles_real, msg.poles_imag = interfaces.poles_to_lists(report.poles)
    (msg.k_pp, msg.k_pd, msg.k_rp, msg.rho, msg.k_ep, msg.k_ei, msg.k_ed) = (
        float(v) for v in (report.K_pp, report.K_pd, report.K_rp, report.rho,
                           report.K_ep, report.K_ei, report.K_ed))
    msg.v_s_star = float(report.V_s_star)
    msg.anti_windup = report.anti_windup
    return msg
