"""Exceptions raised by scenarios; every message says what was expected and what was given."""


class ScenarioError(ValueError):
    """A scenario that cannot be read, validated or resolved; the message lists every problem."""


class ConfigurationError(ScenarioError):
    """A valid scenario whose settings cannot be combined (an override, a study value, a key
    that contradicts another)."""
