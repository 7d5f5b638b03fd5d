"""The project's exception tree.

Every message says what was wrong and how to fix it: which file, key or value, and what is
allowed. The CLI prints ``str(exc)`` as one line and exits non-zero.
"""


class PlanningError(Exception):
    """Base class of everything the planning package raises on purpose."""


class InputError(PlanningError):
    """Bad input: a file, key or value that is not allowed.

    ``source`` names the file (or "mission"), ``key`` the offending key or field.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        self.detail = message
        prefix = ""
        if source:
            prefix += f"{source}: "
        if key:
            prefix += f"{key}: "
        super().__init__(prefix + message)

    def at(self, source: str) -> "InputError":
        """The same error, naming ``source`` (a file) where it was raised without one."""
        return InputError(self.detail, source=self.source or source, key=self.key)


class InfeasiblePlan(PlanningError):
    """The request cannot be met safely; the message says which constraint and why."""
