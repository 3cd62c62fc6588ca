"""The two protocols of the chapter-2 comparison: the dissertation's, and ours.

A :class:`Protocol` says everything about how Table 2.1 runs the methods
that is a choice rather than the method itself: the options each IOC
method gets, how the predictions behind the feature and trajectory errors
are solved, and how the elastica's true weights are drawn.  The experiments
take one explicitly (``protocol=``); nothing here is a global switch.

``DISSERTATION`` follows the text of chapter 2 (seed, sections 2.1 and 2.3):

- Mombaur: MATLAB ``fminsearch`` over ``c`` itself (standard Nelder-Mead
  coefficients 1, 2, 0.5, 0.5; ``fminsearch``'s initial simplex, each
  component of ``c_0`` increased by 5%; ``TolX = TolFun = 1e-4``) from a
  random ``c_0``;
- Abbeel and Ng: the max-margin QP without ``c >= 0``, from a random
  ``c^(0)`` (figure 2.2's RANDOMVECTOR);
- Ratliff: the loss measured on state and input and scaled so that it rises
  to 1 away from the observation ("increase gradually to 1", around eq.
  2.17): ``w_L = 1 / (tf - t0)`` on the time integral;
- every forward solve of the bi-level methods, and every prediction, from a
  neutral initial guess (the collocation solver's default: a straight line
  between the boundary conditions, inputs zero), never from the observation;
  predictions by collocation alone (no refinement by the indirect method);
  the LQR's predictions, and its inner forward problems in Mombaur's and
  Abbeel and Ng's methods, solved exactly (the Riccati solution in closed
  form), which takes no initial guess;
- the elastica's true weights: each component uniform on [0, 1], then the
  vector divided by its first component.

``IMPROVED`` is the library's defaults: each of its departures is listed,
with the measurement that justified it, in ``docs/results/README.md``.

Both keep the residual method's ``p(tf) = 0`` for free-end problems (our
addition: the dissertation's problem 2.34 leaves ``z(tf)`` free), and both
solve the bi-level methods' inner forward problems by collocation on
:data:`INNER_LOOP_FORWARD`'s mesh (the predictions keep the library's),
except where the forward problem is linear-quadratic with constant
coefficients (the LQR): there Mombaur's and Abbeel and Ng's inner forward
problems are solved exactly (:data:`EXACT_LQ_FORWARD`, the closed form of
``method="riccati"``), which, like the LQR's predictions, takes no initial
guess, so the dissertation's neutral start and the improved protocol's warm
start do not arise.  Ratliff's loss-augmented problems are not
linear-quadratic (the loss is not quadratic and depends on the
observation) and stay on collocation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..forward import default_method, lq_from_problem

__all__ = ["Protocol", "DISSERTATION", "IMPROVED", "PROTOCOLS", "get_protocol",
           "INNER_LOOP_FORWARD", "BILEVEL_METHODS", "EXACT_LQ_FORWARD", "EXACT_LQ_METHODS",
           "has_exact_forward"]

#: ``forward_options`` of the bi-level methods' inner forward solves, under
#: both protocols: collocation on 10 intervals of degree 8 (the library's
#: default is 30).  An inner solve only has to rank candidate weights: its
#: solutions agree with the indirect method's (Riccati's for the LQR) to a
#: trajectory error below 1e-6 on the chapter-2 systems, a hundredth of
#: Mombaur's ``TolFun = 1e-4`` (``tests/experiments/test_protocols.py``:
#: ``test_inner_loop_mesh_is_accurate``; measured 1e-12 LQR, 2e-8 unicycle,
#: 5e-14 elastica on trial 0), at a third of the CPU time per solve (LQR
#: 11 vs 32 ms, unicycle 33 vs 98 ms, elastica 11 vs 23 ms; and Mombaur's
#: whole Table 2.1 unit: LQR 13 vs 31 s, unicycle 11 vs 23 s, elastica 28
#: vs 99 s CPU on trial 0 under the dissertation protocol, with identical
#: parameter errors to 3 digits).  The predictions behind the feature and
#: trajectory errors keep the library's mesh.
INNER_LOOP_FORWARD = {"intervals": 10}
BILEVEL_METHODS = ("mombaur", "abbeel", "ratliff")

#: ``forward_options`` of the inner forward solves of :data:`EXACT_LQ_METHODS`
#: where the problem is linear-quadratic with constant coefficients (Table
#: 2.1's LQR), under both protocols: the exact closed-form solve (no initial
#: guess, no mesh).  Its trajectories are exact at every time; ``n_samples``
#: only sets the pieces of their quadrature.  Measured on LQR trials 0-9 at
#: the true and 5 perturbed weights each (factors U(0.5, 2)): with 41 samples
#: the trajectory, feature and Mombaur-evaluator errors agree with 2001
#: samples to 3e-16, 5e-12 and 2e-11 (relative; 31 samples: 3e-16, 3e-10,
#: 1e-9); CPU per inner solve on trial 0's weights: see
#: ``dev-notes/issue-11.md`` (session 5, helper 11L).
EXACT_LQ_FORWARD = {"method": "riccati", "n_samples": 41}
#: The bi-level methods whose forward problem is the problem itself (Ratliff
#: solves loss-augmented problems, which are not linear-quadratic).
EXACT_LQ_METHODS = ("mombaur", "abbeel")


def has_exact_forward(problem) -> bool:
    """Whether ``problem`` is linear-quadratic with constant coefficients (for
    every weight vector: all basis functions active), so that
    ``method="riccati"`` solves it in closed form."""
    try:
        lq = lq_from_problem(problem, np.ones(problem.n_basis))
    except ValueError:
        return False
    return not lq.time_varying

#: How predictions are solved under the improved protocol: the most exact
#: forward method for each system, warm-started from the observation, so that
#: the trajectory and feature errors measure the learned weights and not the
#: forward solver's discretization or a local minimum.
_IMPROVED_PREDICTIONS = {"lqr": {"method": "riccati"}, "walkthrough": {"method": "riccati"},
                         "unicycle": {"method": "indirect"},
                         "elastica": {"method": "indirect"}}
#: The dissertation's predictions: a collocation solve from the neutral guess.
_DISSERTATION_PREDICTIONS = {"lqr": {"method": "riccati"},
                             "walkthrough": {"method": "riccati"},
                             "unicycle": {"method": "collocation", "warm_start": None},
                             "elastica": {"method": "collocation", "warm_start": None}}


@dataclass(frozen=True)
class Protocol:
    """How the chapter-2 experiments run the methods.

    Attributes
    ----------
    name : str
    method_options : dict
        Options of :func:`invoc.fit` by method (on top of the seed and the
        quick-mode caps).
    prediction_options : dict
        ``forward_options`` of :func:`invoc.metrics.predict` by system.  A
        ``warm_start`` key set to None means a neutral initial guess (the
        observation is the default warm start of ``predict``).
    elastica_weights : {"first_one", "divide_by_first"}
        How :func:`invoc.systems.elastica_trial` draws the true weights.
    ratliff_loss_per_horizon : bool
        Set Ratliff's ``loss_weight`` to ``1 / (tf - t0)`` of the problem,
        so that the loss rises to 1.
    bilevel_forward : dict
        ``forward_options`` of the bi-level methods where the problem's
        forward method is collocation (default :data:`INNER_LOOP_FORWARD`).
    exact_lq_forward : dict
        ``forward_options`` of :data:`EXACT_LQ_METHODS` where the problem is
        linear-quadratic with constant coefficients (default
        :data:`EXACT_LQ_FORWARD`); it replaces ``bilevel_forward`` there.
    """

    name: str
    method_options: dict = field(default_factory=dict)
    prediction_options: dict = field(default_factory=dict)
    elastica_weights: str = "first_one"
    ratliff_loss_per_horizon: bool = False
    bilevel_forward: dict = field(default_factory=lambda: dict(INNER_LOOP_FORWARD))
    exact_lq_forward: dict = field(default_factory=lambda: dict(EXACT_LQ_FORWARD))

    def options(self, method: str, problem) -> dict:
        """The protocol's options of ``method`` on ``problem``."""
        opts = dict(self.method_options.get(method, {}))
        if method in BILEVEL_METHODS and default_method(problem) == "collocation":
            inner = (self.exact_lq_forward if method in EXACT_LQ_METHODS
                     and has_exact_forward(problem) else self.bilevel_forward)
            opts["forward_options"] = {**inner, **opts.get("forward_options", {})}
        if method == "ratliff" and self.ratliff_loss_per_horizon:
            if problem.tf is None:
                raise ValueError("the per-horizon Ratliff loss needs a fixed final time")
            opts["loss_weight"] = 1.0 / (problem.tf - problem.t0)
        return opts

    def predictions(self, system: str) -> dict:
        """``forward_options`` of the predictions on ``system``."""
        return dict(self.prediction_options[system])


DISSERTATION = Protocol(
    name="dissertation",
    method_options={
        "mombaur": {"parametrization": "weights", "adaptive": False, "simplex_step": 0.05,
                    "tol": 1e-4, "forward_warm_start": "none"},
        "abbeel": {"nonnegative": False, "forward_warm_start": "none"},
        "ratliff": {"loss_channels": "state_input", "forward_warm_start": "none"},
    },
    prediction_options=_DISSERTATION_PREDICTIONS,
    elastica_weights="divide_by_first",
    ratliff_loss_per_horizon=True)

IMPROVED = Protocol(name="improved", prediction_options=_IMPROVED_PREDICTIONS)

PROTOCOLS = {p.name: p for p in (DISSERTATION, IMPROVED)}


def get_protocol(protocol: "str | Protocol") -> Protocol:
    """A :class:`Protocol` from its name (or itself)."""
    if isinstance(protocol, Protocol):
        return protocol
    try:
        return PROTOCOLS[protocol]
    except KeyError:
        raise ValueError(f"protocol must be one of {tuple(PROTOCOLS)}, got {protocol!r}"
                         ) from None
