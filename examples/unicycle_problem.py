"""A problem file for ``invoc fit``: the kinematic unicycle of eq. (2.48).

``invoc fit DATA --problem examples/unicycle_problem.py`` executes this file
(it is Python code, so only use problem files you trust) and takes the
``OptimalControlProblem`` named ``problem``; ``FILE.py:NAME`` picks another
name.  Channel names given here (``state_names``, ``input_names``) may be used
as column names in the data files.
"""

import casadi as ca

from invoc import OptimalControlProblem

problem = OptimalControlProblem(
    # state (px, py, heading), input turn rate; unit forward speed
    dynamics=lambda t, x, u: [ca.cos(x[2]), ca.sin(x[2]), u[0]],
    # cost c^T [px^2, py^2, heading^2, turn_rate^2]: drive to the origin, heading 0
    basis=lambda t, x, u: [x[0] ** 2, x[1] ** 2, x[2] ** 2, u[0] ** 2],
    n_states=3, n_inputs=1, tf=10.0, terminal="free",
    state_names=["px", "py", "heading"], input_names=["turn_rate"],
    basis_names=["px^2", "py^2", "heading^2", "turn_rate^2"], name="unicycle")
