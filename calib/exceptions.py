"""Exceptions raised by calib.

Every error that bad input can cause derives from :class:`CalibError`; the command line turns it
into a one-line ``error: ...`` message and exit code 2. The leaves keep the offending values as
attributes so that callers can react to them programmatically.
"""

from __future__ import annotations

from collections.abc import Iterable


class CalibError(Exception):
    """Root of every error calib raises on bad input or a failed calibration."""


class InputFileError(CalibError):
    """A file is missing, unreadable or not in the expected format."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class URDFError(CalibError):
    """The URDF cannot be used: malformed, hostile (DTD/entities) or without a usable chain."""


class UnknownRobotError(CalibError):
    """``--robot NAME`` names no robot that calib knows."""

    def __init__(self, name: str, known: Iterable[str]) -> None:
        self.name = name
        self.known = sorted(known)
        super().__init__(f"unknown robot {name!r}; known robots: {', '.join(self.known)}")


class UnknownFrameError(CalibError):
    """A frame (tool) name is not a link of the robot, or not a usable one."""

    def __init__(self, name: str, valid: Iterable[str], reason: str = "is not a link of the robot") -> None:
        self.name = name
        self.valid = list(valid)
        super().__init__(f"frame {name!r} {reason}; valid names: {', '.join(self.valid)}")


class UnknownJointError(CalibError):
    """Joint names in the data do not match the robot."""

    def __init__(self, names: Iterable[str], valid: Iterable[str], reason: str = "unknown") -> None:
        self.names = list(names)
        self.valid = list(valid)
        super().__init__(
            f"{reason} joint name(s) {', '.join(map(repr, self.names))}; "
            f"valid joint names: {', '.join(self.valid)}"
        )


class DataError(CalibError):
    """Measurement data are inconsistent (shapes, non-finite values, too few poses...)."""


class IdentificationError(CalibError):
    """The identification failed (divergence, non-finite values, insane solution)."""


class ArgumentError(CalibError, TypeError, ValueError):
    """A Python API argument of the wrong type or shape (``calib.identify(robot, "m.npz")``, a
    ``tool_offset`` of two values); the message says what to pass. Also a ``TypeError`` and a
    ``ValueError``, what such a mistake raised before."""


class UnknownSessionError(CalibError, KeyError):
    """A session name that the calibration does not have (also a ``KeyError``)."""

    def __init__(self, name: object, known: Iterable[str]) -> None:
        self.name = name
        self.known = list(known)
        super().__init__(f"no session {name!r} in this calibration; pass one of: "
                         f"{', '.join(map(repr, self.known)) or 'none: it has one instrument frame (give no session)'}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class OutputExistsError(CalibError):
    """The output path exists and ``force`` was not given (the message says ``force=True``; the
    command line's says ``--force``, :meth:`for_command_line`)."""

    def __init__(self, path: object, hint: str = "pass force=True to replace it") -> None:
        self.path = str(path)
        super().__init__(f"{self.path} already exists; {hint}")

    def for_command_line(self) -> str:
        return f"{self.path} already exists; use --force to replace it"


class JointLimitError(DataError):
    """A joint value of the data lies outside the joint's URDF limits (refused with ``--strict``)."""

    def __init__(self, joint: str, value: float, lower: float, upper: float, row: int | None = None,
                 unit: str = "rad", where: str | None = None) -> None:
        self.joint = joint
        self.value = float(value)
        self.lower = float(lower)
        self.upper = float(upper)
        self.row = row  # 0-based pose index
        if where is None and row is not None:
            where = f"pose {row + 1} (index {row})"
        where = "" if where is None else f" at {where}"
        super().__init__(
            f"joint {joint!r} = {self.value:.6g} {unit}{where} is outside its limits "
            f"[{self.lower:.6g}, {self.upper:.6g}] {unit}"
        )


class OutputError(CalibError):
    """The output path cannot be written safely (it is an input, a folder holding the current
    folder, a symbolic link, a folder where a file is expected...)."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class ExportError(CalibError):
    """A calibration cannot be exported in the format asked for (``calib export``): a robot the
    format cannot describe (a kinematics file of ur_description for a robot that is not its UR arm),
    or an option that does not apply."""


class CalibWarning(UserWarning):
    """A result that may be wrong without calib being sure (the Python API's form of the command
    line's ``warning: ...`` lines): a calibration's joint-space terms used beyond what its campaign
    covered, for instance (:meth:`calib.Calibration.extrapolation`)."""
