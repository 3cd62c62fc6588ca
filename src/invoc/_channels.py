"""Channel names: ``x1..xn`` for the states, ``u1..um`` for the inputs, in that order.

One definition for files, samples, trajectories and the errors-in-variables
method.  A leaf module (it imports nothing of invoc), so that any module can
use it without an import cycle.
"""

from __future__ import annotations

import re

__all__ = ["channel_names", "parse_channel", "costate_names"]

_CHANNEL = re.compile(r"^([xu])([1-9][0-9]*)$")


def parse_channel(name: str) -> tuple[str, int]:
    """Split a channel name into its kind and zero-based index.

    ``"x3" -> ("x", 2)``, ``"u1" -> ("u", 0)``.

    Raises
    ------
    ValueError
        If ``name`` is not of the form ``x<i>`` or ``u<i>`` with ``i >= 1``.
    """
    match = _CHANNEL.match(str(name))
    if match is None:
        raise ValueError(f"channel name {name!r} is not of the form 'x<i>' or 'u<i>' "
                         "(i = 1, 2, ...)")
    return match.group(1), int(match.group(2)) - 1


def channel_names(n_states: int, n_inputs: int) -> tuple[str, ...]:
    """All channel names of a problem in the canonical order ``x1..xn, u1..um``."""
    return (tuple(f"x{i + 1}" for i in range(n_states))
            + tuple(f"u{j + 1}" for j in range(n_inputs)))


def costate_names(n_states: int) -> tuple[str, ...]:
    """The costate columns ``p1..pn`` of a trajectory file."""
    return tuple(f"p{i + 1}" for i in range(n_states))
