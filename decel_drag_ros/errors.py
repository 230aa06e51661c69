"""
The package's exceptions: one hierarchy under :class:`DecelDragError`.

Imports nothing from the package, so every layer may raise and catch them.
"""


class DecelDragError(Exception):
    """Base class of the errors this package raises for its users."""


class CliError(DecelDragError):
    """A user-facing error: printed as one line, exit status 2 (or ``status``)."""

    def __init__(self, message: str, status: int = 2):
        super().__init__(message)
        self.status = status
