"""Every documented exit code of every backend maps to the normalised status its meaning says.

The tables are the backends' own documentation, not our maps: Ipopt's ApplicationReturnStatus
(``IpReturnCodes_inc.h``, the names CasADi returns), scipy's SLSQP exit modes
(``scipy.optimize.minimize(method="SLSQP")``), CasADi's sqpmethod return statuses, SNOPT 7's
info codes (User's Guide, section 8.6). A code that does not certify a local solution must
never read ``converged``.
"""

from __future__ import annotations

import pytest

from solvers.base import STATUSES

IPOPT = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "converged",
    "Feasible_Point_Found": "converged",  # square problems: the feasible point is the answer
    "Infeasible_Problem_Detected": "infeasible",
    "Restoration_Failed": "infeasible",
    "Search_Direction_Becomes_Too_Small": "error",
    "Diverging_Iterates": "diverged",
    "User_Requested_Stop": "error",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "timeout",
    "Maximum_WallTime_Exceeded": "timeout",
    "Error_In_Step_Computation": "error",
    "Not_Enough_Degrees_Of_Freedom": "error",
    "Invalid_Problem_Definition": "error",
    "Invalid_Option": "error",
    "Invalid_Number_Detected": "error",
    "Unrecoverable_Exception": "error",
    "NonIpopt_Exception_Thrown": "error",
    "Insufficient_Memory": "error",
    "Internal_Error": "error",
}

SLSQP = {
    -1: "error",  # gradient evaluation required (reverse communication, never final)
    0: "converged",  # optimization terminated successfully
    1: "error",  # function evaluation required
    2: "error",  # more equality constraints than independent variables
    3: "error",  # more than 3*n iterations in the LSQ subproblem
    4: "infeasible",  # inequality constraints incompatible
    5: "error",  # singular matrix E in the LSQ subproblem
    6: "error",  # singular matrix C in the LSQ subproblem
    7: "error",  # rank-deficient equality constraint subproblem HFTI
    8: "diverged",  # positive directional derivative for linesearch
    9: "max_iter",  # iteration limit reached
}

SQPMETHOD = {
    ("Solve_Succeeded", True): "converged",
    ("Maximum_Iterations_Exceeded", False): "max_iter",
    ("Search_Direction_Becomes_Too_Small", False): "error",
    ("User_Requested_Stop", False): "timeout",  # the adapter's wall-time callback
    ("Some_Future_Status", False): "error",
    ("Some_Future_Status", True): "converged",
}

SNOPT = {
    1: "converged",  # optimality conditions satisfied
    2: "converged",  # feasible point found (no objective)
    3: "converged",  # requested accuracy could not be achieved
    11: "infeasible",  # infeasible linear constraints
    12: "infeasible",  # infeasible linear equalities
    13: "infeasible",  # nonlinear infeasibilities minimised
    14: "infeasible",  # infeasibilities minimised
    15: "infeasible",  # infeasible linear constraints in QP subproblem
    16: "infeasible",  # infeasible nonelastic constraints
    21: "diverged",  # unbounded objective
    22: "diverged",  # constraint violation limit reached
    31: "max_iter",  # iteration limit reached
    32: "max_iter",  # major iteration limit reached
    33: "max_iter",  # the superbasics limit is too small
    34: "timeout",  # time limit reached
    41: "error",  # current point cannot be improved
    42: "error",  # singular basis
    43: "error",  # cannot satisfy the general constraints
    44: "error",  # ill-conditioned null-space basis
    45: "error",  # unable to compute acceptable LU factors
    51: "error",  # incorrect objective derivatives
    52: "error",  # incorrect constraint derivatives
    61: "error",  # undefined function at the first feasible point
    62: "error",  # undefined function at the initial point
    63: "error",  # unable to proceed into undefined region
    71: "error",  # terminated during function evaluation
    74: "error",  # terminated from monitor routine
    81: "error",  # work arrays must have at least 500 elements
    82: "error",  # not enough character storage
    83: "error",  # not enough integer storage
    84: "error",  # not enough real storage
    91: "error",  # invalid input argument
    141: "error",  # wrong number of basic variables
    142: "error",  # error in basis package
}


def _check(status_of, table):
    got = {code: status_of(*code) if isinstance(code, tuple) else status_of(code) for code in table}
    assert set(got.values()) <= set(STATUSES)
    assert got == table


def test_ipopt_return_statuses():
    from solvers.ipopt import status_of

    _check(status_of, IPOPT)


def test_slsqp_exit_modes():
    from solvers.slsqp import status_of

    _check(status_of, SLSQP)


def test_sqpmethod_return_statuses():
    from solvers.casadi_sqp import status_of

    _check(status_of, SQPMETHOD)


def test_snopt_info_codes():
    pytest.importorskip("pydrake")
    from solvers.snopt import status_of

    _check(status_of, SNOPT)
