"""The rig's failures, under linkwright's one exception root.

`ServoError` and its subclasses mean the bench work ran and could not go on
(exit status 1); bad arguments and files raise `synthesis.errors.InputError` (2).
"""

from __future__ import annotations

from linkwright.synthesis.errors import LinkwrightError


class ServoError(LinkwrightError):
    """The servo, or the bus to it, did not do what the rig needs."""


class CommunicationError(ServoError):
    """No valid status packet came back (timeout, corrupt packet, port gone)."""


class ModelMismatchError(ServoError):
    """The servo answered a ping with a model number the rig has no control table for."""


class HardwareFaultError(ServoError):
    """The servo reports a Hardware Error Status (overload, overheating, input voltage...)."""


class PacketError(ServoError):
    """The servo answered with an error in its status packet (access, range, ...)."""

    def __init__(self, message: str, error_byte: int) -> None:
        super().__init__(message)
        self.error_byte = error_byte


class RunStoppedError(ServoError):
    """A bench run ended before it completed; the message is the one-line reason.
    ``exit_status``: 1, or the signal's (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP) when one
    stopped it."""

    def __init__(self, reason: str, exit_status: int = 1) -> None:
        super().__init__(reason)
        self.exit_status = exit_status


class PortLostError(CommunicationError):
    """The serial port itself failed (adapter unplugged, virtual servo gone)."""
