"""Exceptions raised by cdfbench; every one derives from :class:`CdfbenchError`."""

from __future__ import annotations

import difflib


def did_you_mean(name: str, known) -> str:
    """' (did you mean 'x'?)' for the closest of ``known``, or '' if none is close."""
    close = difflib.get_close_matches(str(name), sorted(known), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


class CdfbenchError(Exception):
    """Root of all errors cdfbench raises on purpose."""


class ScenarioError(CdfbenchError):
    """A scenario (file or object) is malformed: says where and why."""


class UnknownName(CdfbenchError, KeyError):
    """A registry lookup missed; the message lists the known names."""

    def __init__(self, kind: str, name: str, known):
        known = sorted(known)
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        self.kind, self.name, self.known = kind, name, known
        super().__init__(f"{kind} '{name}' not in {known}.{hint}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return self.args[0]

    def __reduce__(self):  # sent back whole from a worker process (its args are the message)
        return type(self), (self.kind, self.name, self.known)


class NotApplicable(CdfbenchError):
    """The controller, or the solver asked of it, is not defined for the scenario's system
    (the grid records "not_applicable", not a failure)."""


class ParameterError(CdfbenchError, ValueError):
    """A controller parameter outside its range; the message names the controller, the
    parameter, the range and the value given."""


class ControllerError(CdfbenchError):
    """A controller met input it cannot work with (NaN state, malformed QP)."""


class InfeasibleQP(ControllerError):
    """Raised only by controllers built with ``strict=True``; keeps the evidence."""

    def __init__(self, problem, t: float, x, message: str = "QP infeasible"):
        self.problem, self.t, self.x, self.message = problem, t, x, message
        super().__init__(f"{message} at t={t:.4g}, x={list(map(float, x))}")

    def __reduce__(self):  # sent back whole from a worker process
        return type(self), (self.problem, self.t, self.x, self.message)


class ResultsError(CdfbenchError):
    """A results file that cannot be resumed (written by another version, or corrupt)."""
