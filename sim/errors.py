"""Exceptions raised by sim."""


class SimError(Exception):
    """Base class of every error raised by sim."""


class UnknownNameError(SimError, KeyError):
    """A preset, model or scenario name that does not exist; the message lists the choices."""

    def __str__(self) -> str:                     # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""
