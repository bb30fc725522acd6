"""Verification of generated code against the model: the mpmath reference (:mod:`.reference`),
the test points (:mod:`.inputs`), the kernels in every language and precision (:mod:`.kernels`),
the start-up direct kinematics (:mod:`.dk_newton`) and the numerical identities of the
derivation (:mod:`.identities`)."""

from .inputs import kernel_inputs, random_inputs
from .kernels import (
    ERROR_GROWTH,
    UNIT_ROUNDOFF,
    Expected,
    KernelResult,
    expected,
    main_report,
    point_calls,
    reference_ik_q,
    report_line,
    results,
    verify,
)
from .reference import DIGITS, Reference, inverse_condition

__all__ = [
    "DIGITS",
    "ERROR_GROWTH",
    "UNIT_ROUNDOFF",
    "Expected",
    "KernelResult",
    "Reference",
    "expected",
    "inverse_condition",
    "kernel_inputs",
    "main_report",
    "point_calls",
    "random_inputs",
    "reference_ik_q",
    "report_line",
    "results",
    "verify",
]
