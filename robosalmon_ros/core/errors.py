"""Exceptions raised by the RoboSalmon core.

Every error the core raises on bad input derives from :class:`RoboSalmonError`, so callers (the
command line, the ROS nodes) can catch one type, log its message and keep their last safe state.
"""

import math


class RoboSalmonError(Exception):
    """Base class of every error raised by the core."""


class ParameterError(RoboSalmonError, ValueError):
    """A model, controller or guidance parameter is missing, non-finite or out of range."""


class ScenarioError(RoboSalmonError, ValueError):
    """A scenario or mission file is malformed: unknown key, wrong type or invalid value.

    Attributes:
        key: dotted path of the offending key (``controller.pid.kp``), or '' for the whole file.
    """

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f'{key}: {message}' if key else message)


class GuidanceError(RoboSalmonError, ValueError):
    """A waypoint list is unusable: empty, non-finite, repeated points or legs too short."""


class IdentificationError(RoboSalmonError, RuntimeError):
    """Model identification could not fit a model (no response, or an ill-conditioned fit)."""


def _check(owner: object, label: str, names: tuple[str, ...], lower: float | None,
           strict: bool) -> None:
    for name in names:
        value = getattr(owner, name)
        finite = math.isfinite(value)
        if lower is None:
            ok = finite
            need = 'finite'
        elif strict:
            ok = finite and value > lower
            need = f'finite and > {lower:g}'
        else:
            ok = finite and value >= lower
            need = f'finite and >= {lower:g}'
        if not ok:
            raise ParameterError(f'{label} {name} must be {need}, got {value!r}')


def require_finite(owner: object, label: str, *names: str) -> None:
    """Raise ParameterError unless every named attribute of ``owner`` is finite."""
    _check(owner, label, names, None, False)


def require_positive(owner: object, label: str, *names: str) -> None:
    """Raise ParameterError unless every named attribute is finite and > 0."""
    _check(owner, label, names, 0.0, True)


def require_non_negative(owner: object, label: str, *names: str) -> None:
    """Raise ParameterError unless every named attribute is finite and >= 0."""
    _check(owner, label, names, 0.0, False)
