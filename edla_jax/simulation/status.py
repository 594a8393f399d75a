"""Named status codes: how a trajectory (or an ascent, or an optimisation) ended.

Errors inside traced code are values, not exceptions: a result carries an ``int32`` code
per trajectory, which vmaps, saves to files and compares like any integer. The codes are
the members of an :class:`enum.IntEnum` per domain (diffrax's ``RESULTS`` is the model),
each with a message; ``Status(code)`` names a code, ``Status.x`` is comparable with an
array of codes (``traj.status == TrajectoryStatus.altitude_reached``), and
:meth:`StatusEnumeration.error_if` is the opt-in ``throw`` of the functions that return
them.
"""

from __future__ import annotations

import enum

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

__all__ = ["STATUS_CODES", "STATUS_NAMES", "AscentStatus", "StatusEnumeration", "TrajectoryStatus"]


class StatusEnumeration(enum.IntEnum):
    """Base of the status enumerations: integer codes with a message each.

    Members are declared as ``name = (code, "message")``.
    """

    message: str

    def __new__(cls, value: int, message: str = ""):
        member = int.__new__(cls, value)
        member._value_ = value
        member.message = message
        return member

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The members' names, in code order."""
        return tuple(m.name for m in sorted(cls, key=int))

    @classmethod
    def name_of(cls, code: ArrayLike) -> str:
        """The name of one code (``unknown_<code>`` for a code no member has)."""
        value = int(np.asarray(code))
        try:
            return cls(value).name
        except ValueError:
            return f"unknown_{value}"

    @classmethod
    def failures(cls) -> tuple[StatusEnumeration, ...]:
        """The members that mean the computation failed (what :meth:`error_if` raises on)."""
        return ()

    @classmethod
    def error_if(cls, x, code: Array):
        """``x``, with a runtime error (``equinox.error_if``, so under ``jit`` too) when
        ``code`` is one of :meth:`failures`; the error's text is the member's message."""
        failures = cls.failures()
        if not failures:
            return x
        code = jnp.asarray(code)
        failure_codes = jnp.asarray([int(f) for f in failures], dtype=code.dtype)
        failed = jnp.isin(code, failure_codes)
        which = jnp.argmax(code[..., None] == failure_codes, axis=-1)
        messages = tuple(f"{cls.__name__}.{f.name}: {f.message}" for f in failures)
        return eqx.branched_error_if(x, failed, which, messages)


class TrajectoryStatus(StatusEnumeration):
    """How an entry trajectory ended (the first event reached ends it)."""

    altitude_reached = (0, "reached the final altitude")
    speed_reached = (1, "reached the final speed")
    max_time = (2, "ran to the maximum time without reaching a terminal condition")
    skip_out = (3, "skipped out of the atmosphere")
    non_finite = (4, "stopped on a non-finite state")
    solver_failure = (5, "stopped: the integrator's step budget (max_steps) ran out")
    invalid_input = (6, "a dispersed input fell outside its physical range (a mass, area, radius, speed or "
                        "coefficient that must be positive)")

    @classmethod
    def failures(cls):
        return (cls.non_finite, cls.solver_failure, cls.invalid_input)

    @classmethod
    def at_end(cls, event_code, final_state):
        """The status of a fixed-step flight from the code of the event that ended its
        loop (-1: none, so the time ran out) and its final state (non-finite: non_finite)."""
        code = jnp.where(event_code < 0, jnp.asarray(cls.max_time, dtype=jnp.int32), event_code)
        return jnp.where(jnp.all(jnp.isfinite(final_state)), code, cls.non_finite).astype(jnp.int32)


class AscentStatus(StatusEnumeration):
    """How a staged ascent ended."""

    burnout = (0, "the last stage burnt all its propellant")
    orbit_cutoff = (1, "the last stage cut off at the circular speed of its altitude")
    crashed = (2, "fell back below the launch altitude")
    non_finite = (3, "stopped on a non-finite state")
    solver_failure = (4, "stopped: the integrator's step budget (max_steps) ran out")

    @classmethod
    def failures(cls):
        return (cls.non_finite, cls.solver_failure)


#: Names of the trajectory status codes, in code order (``STATUS_NAMES[code]``).
STATUS_NAMES: tuple[str, ...] = TrajectoryStatus.names()
#: Code of each trajectory status name.
STATUS_CODES: dict[str, int] = {m.name: int(m) for m in TrajectoryStatus}
