"""Errors that mpswarp raises for bad input and failed runs."""


class SceneError(ValueError):
    """A scene that cannot be simulated, refused before any kernel runs.

    Attributes:
        field: Dotted path of the offending scene field (``"tank.max"``, ``"fluid[1].min"``).
        reason: What is wrong with it.
    """

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)


class SimulationError(RuntimeError):
    """A run stopped by a check on the device (margin, escaped particle, NaN).

    Attributes:
        check: Which check stopped it: ``"margin"``, ``"escaped"`` or ``"nan"``; None where not
            given.
    """

    def __init__(self, message: str, check: str | None = None):
        self.check = check
        super().__init__(message)
