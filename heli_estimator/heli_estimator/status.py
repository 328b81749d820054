"""The estimator's status message, so a bag knows which design was in force."""

from __future__ import annotations

from heli_common import interfaces
from heli_estimator.interface import EstimatorReport
from heli_msgs.msg import EstimatorStatus


def estimator_status(report: EstimatorReport, stamp) -> EstimatorStatus:
    """EstimatorStatus of report, stamped stamp (a builtin_interfaces Time)."""
    msg = EstimatorStatus()
    msg.header.stamp = stamp
    msg.method = report.method
    msg.measured = list(report.measured)
    msg.l = interfaces.matrix_to_msg(report.L)
    msg.poles_real, msg.poles_imag = interfaces.poles_to_lists(report.poles)
    msg.observability_rank = report.observability_rank
    msg.unobservable = list(report.unobservable)
    if report.Q is not None:
        msg.q = interfaces.matrix_to_msg(report.Q)  # per-sample process-noise covariance
    if report.R is not None:
        msg.r = interfaces.matrix_to_msg(report.R)
    return msg
