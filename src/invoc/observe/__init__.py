"""Observations from measured data: samples, smoothing splines, inputs, files.

Nobody observes a continuous trajectory.  This package turns what is measured
(noisy samples of some channels, at discrete times, in CSV or NPZ files) into
the continuous observations the IOC methods take (section 2.4.3):

- :class:`Samples`: raw samples of some channels ``x1..xn, u1..um``.
- :func:`from_samples`: a C2 :class:`~invoc.Trajectory` by cubic smoothing
  splines per channel (GCV by default, exact interpolation at
  ``smoothing=0``), recovering unobserved inputs from the dynamics.
- :func:`recover_inputs`: least-squares inputs from states and their
  derivatives, ``min_u ||xdot - f(t, x, u)||``.
- :func:`sample_trajectory`, :func:`add_noise`: seeded sampling and noise
  for experiments.
- :func:`read_observations`, :func:`read_samples`, :func:`write_observations`:
  CSV and NPZ files, validated, with errors naming file, line and column.
"""

from .inputs import InputRecoveryError, recover_inputs
from .io import ObservationFileError, read_observations, read_samples, write_observations
from .samples import Samples, channel_names, from_samples, parse_channel
from .sampling import add_noise, sample_times, sample_trajectory
from .splines import ChannelSplines, smooth_channels, smoothing_scores

__all__ = [
    "Samples",
    "from_samples",
    "smooth_channels",
    "smoothing_scores",
    "ChannelSplines",
    "recover_inputs",
    "InputRecoveryError",
    "sample_trajectory",
    "add_noise",
    "sample_times",
    "channel_names",
    "parse_channel",
    "read_observations",
    "read_samples",
    "write_observations",
    "ObservationFileError",
]
