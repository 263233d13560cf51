"""Exceptions and warnings raised by kalibrot-pin.

Every error the package raises on bad input is a :class:`KalibrotError`. The
subclasses also inherit the builtin a caller would expect (``ValueError``,
``KeyError``, ``FileNotFoundError``), so ``except ValueError`` keeps working.
Messages name the file, row, column or parameter at fault and what was expected.
"""

from __future__ import annotations

from collections.abc import Iterable


class KalibrotError(Exception):
    """Base class of every error raised by kalibrot-pin on bad input."""


class ModelError(KalibrotError, ValueError):
    """A robot model (DH table, base or tool transform, limits) is malformed."""


class ConventionError(ModelError):
    """An unknown DH convention or an invalid per-link variant was requested."""


class DatasetError(KalibrotError, ValueError):
    """A measurement file or array is malformed (names the file, row and column)."""


class InsufficientData(DatasetError):
    """The data are too few or too degenerate for a measurement to determine anything.

    One seating of a socket, two contacts with a plane: the message names the source, the
    label or rows and what the measurement needs. The command line exits 3 ("nothing
    identified") and writes nothing.
    """


class ProblemError(KalibrotError, ValueError):
    """A calibration problem is inconsistent (mask, weights, bounds, data)."""


class PlanningError(ProblemError):
    """A measurement campaign cannot be planned (no feasible candidate, too few configurations)."""


class URDFError(KalibrotError, ValueError):
    """A URDF file cannot be read or does not describe the requested serial chain."""


class FrameNotFound(KalibrotError, KeyError):
    """A frame, link or joint name does not exist; the message lists valid names."""

    def __init__(self, name: str, available: Iterable[str], kind: str = "frame") -> None:
        self.name = name
        self.available = tuple(available)
        shown = ", ".join(self.available[:40])
        more = "" if len(self.available) <= 40 else f", ... ({len(self.available)} in all)"
        super().__init__(f"unknown {kind} {name!r}; available: {shown}{more}")

    def __str__(self) -> str:  # KeyError would add quotes around the message
        return str(self.args[0])


class SolverNotFound(KalibrotError, ValueError):
    """An unknown solver name was requested; the message lists the valid ones."""


class OutputError(KalibrotError, OSError):
    """An output path is invalid (equal to an input, exists without ``force``)."""


class KalibrotWarning(UserWarning):
    """Base class of the warnings issued by kalibrot-pin."""


class RankDeficientWarning(KalibrotWarning):
    """The data cannot identify some of the requested parameters."""


class DataWarning(KalibrotWarning):
    """Something in the data looks suspicious (ignored column, unit slip, outliers)."""


__all__ = [
    "ConventionError",
    "DataWarning",
    "DatasetError",
    "FrameNotFound",
    "InsufficientData",
    "KalibrotError",
    "KalibrotWarning",
    "ModelError",
    "OutputError",
    "PlanningError",
    "ProblemError",
    "RankDeficientWarning",
    "SolverNotFound",
    "URDFError",
]
