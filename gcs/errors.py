"""Errors of the ground-control link, each with what went wrong and how to fix it.

``LinkError`` covers everything about reaching the vehicle (no vehicle on the URL, health gates
that never pass, a link that stays down). ``UploadRejected`` carries the vehicle's result code
and the MAVSDK call that failed, as MAVSDK's own errors do. The CLI prints ``str(exc)`` as one
line and exits 2 (``gcs.cli.fail``).
"""

from __future__ import annotations


class LinkError(Exception):
    """The vehicle could not be reached or did not become ready; the message says what to try."""


class UploadRejected(LinkError):
    """The vehicle refused (or garbled) a mission, fence or command.

    ``result`` is the vehicle's / MAVSDK's result name (e.g. ``TOO_MANY_MISSION_ITEMS``),
    ``call`` the operation (e.g. ``upload_mission``).
    """

    def __init__(self, result: str, call: str, detail: str = ""):
        self.result = str(result)
        self.call = call
        self.detail = detail
        hint = _HINTS.get(self.result, "")
        text = f"{call} rejected by the vehicle: {self.result}"
        if detail:
            text += f" ({detail})"
        if hint:
            text += f"; {hint}"
        super().__init__(text)


class VerifyMismatch(LinkError):
    """What the vehicle holds after an upload differs from what was sent."""


_HINTS = {
    "TOO_MANY_MISSION_ITEMS": "the vehicle has no room for this many items: lower "
                              "[vehicle] max_mission_items in the mission file so the plan "
                              "is split into smaller sorties",
    "UNSUPPORTED": "the autopilot does not support an item: try --gimbal mount or --frame amsl",
    "INVALID_ARGUMENT": "an item has a value the vehicle does not accept",
    "TIMEOUT": "no answer in time: check the link (URL, port, radio)",
    "NO_SYSTEM": "no vehicle: check the URL and that the vehicle is running",
    "DENIED": "the vehicle refused the operation (check its status text)",
}
