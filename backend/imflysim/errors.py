"""The IMFlySim error hierarchy.

Every error a user can cause derives from :class:`IMFlySimError`; the API maps each
class to one HTTP status in one place (``api/errors.py``) and the CLI to exit codes.
"""

from __future__ import annotations


class IMFlySimError(Exception):
    """Base class of every error IMFlySim raises on purpose."""


class ScenarioError(IMFlySimError):
    """A scenario file or body is invalid.

    ``problems`` is a list of ``(field_path, message)``; ``source`` names the file
    (or ``"<request>"``) so the message says what and where.
    """

    def __init__(self, source: str, problems: list[tuple[str, str]]):
        self.source = source
        self.problems = problems
        lines = [f"{source}: {path}: {msg}" if path else f"{source}: {msg}" for path, msg in problems]
        super().__init__("\n".join(lines))


class ModelError(IMFlySimError):
    """An aircraft model cannot be found or loaded."""


class SimStateError(IMFlySimError):
    """A control action is not valid in the simulation's current state."""


class NotFoundError(IMFlySimError):
    """A node or other named object does not exist."""


class FileFormatError(IMFlySimError):
    """A mission or parameter file is invalid; nothing was pushed.

    ``problems`` is a list of ``(where, message)`` — ``where`` names the line and
    field (``line 3, field lat``) or the JSON path — like :class:`ScenarioError`.
    """

    def __init__(self, source: str, problems: list[tuple[str, str]]):
        self.source = source
        self.problems = problems
        lines = [f"{source}: {where}: {msg}" if where else f"{source}: {msg}" for where, msg in problems]
        super().__init__("\n".join(lines))


class NotAuthenticated(IMFlySimError):
    """Access tokens are configured and the request carries none that is valid."""


class Forbidden(IMFlySimError):
    """The caller's role does not reach this action, or the node is another camp's."""


class TooLarge(IMFlySimError):
    """A request body or message is larger than its limit; nothing was changed."""


class TooMany(IMFlySimError):
    """A client holds too many streams, or sends messages faster than allowed."""


class CameraUnavailable(IMFlySimError):
    """A camera cannot render on this machine (no headless OpenGL/EGL); the message names what is missing."""


class FlightLogError(FileFormatError):
    """A recorded flight log (validation data) is missing, truncated or corrupted.

    Same shape as :class:`FileFormatError`: ``source`` is the file, each problem names
    the row (1-based, the header is row 1) and the column.
    """
