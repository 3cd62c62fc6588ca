"""The quadrotor of chapter 5 and appendix A.

Frames and signs are those of :mod:`invoc.systems.quadrotor.model` (z down,
gravity ``+g`` along z, thrust ``u4 > 0`` along the body's ``-z``, ZYX Euler
angles, state order A.9, inputs A.10).

* :func:`problem`: eq. (A.6) with the A.8 parameters and the 16 features of
  eq. (5.11);
* :func:`from_flat_outputs`, :func:`flat_trajectory`: differential flatness
  from motion-capture samples of position and yaw (section 5.2.1);
* :class:`Vehicle`, :func:`mismatched_vehicle`, :class:`Gusts`: the
  simulated "true" vehicle (rotor lag, parameter errors, drag, wind);
* :class:`HierarchicalController`, :class:`PositionLQR`, :class:`PDPolicy`:
  the controller of appendix A.1, and :func:`simulate`, the closed loop.
"""

from .control import (HierarchicalController, OpenLoopAttitude, PDPolicy, PositionLQR,
                      attitude_setpoints, double_integrator_gains, lqr_gain)
from .flatness import FlatOutputSplines, flat_map, flat_trajectory, from_flat_outputs
from .model import (BASIS_NAMES, INPUT_NAMES, NOMINAL, STATE_NAMES, QuadrotorParameters,
                    actuator_bounds, dynamics, euler_rate_matrix, hover_guess, hover_input, hover_state, mixing_matrix,
                    problem, rotation)
from .simulate import Flight, simulate
from .vehicle import MISMATCH, Gusts, Vehicle, mismatched_vehicle, nominal_vehicle

__all__ = ["problem", "from_flat_outputs", "flat_trajectory", "flat_map", "FlatOutputSplines",
           "QuadrotorParameters", "NOMINAL", "STATE_NAMES", "INPUT_NAMES", "BASIS_NAMES",
           "dynamics", "rotation", "euler_rate_matrix", "hover_state", "hover_input", "hover_guess",
           "mixing_matrix", "actuator_bounds", "Vehicle", "Gusts", "MISMATCH", "nominal_vehicle",
           "mismatched_vehicle", "HierarchicalController", "PositionLQR", "PDPolicy",
           "OpenLoopAttitude", "attitude_setpoints", "lqr_gain", "double_integrator_gains",
           "Flight", "simulate"]
