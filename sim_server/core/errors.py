"""The core's small exception hierarchy; shells turn these into reason strings at their boundary."""

from protocol.errors import AamcmError

__all__ = ["AamcmError", "ActionError", "ConfigError", "ScenarioError", "StackError"]


class ConfigError(AamcmError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class ScenarioError(AamcmError, ValueError):
    """A scenario file is malformed; the message names the file, the line and the problem."""


class StackError(AamcmError, ValueError):
    """A stack command is unknown or malformed; nothing was changed."""


class ActionError(AamcmError, ValueError):
    """An action is out of range, of the wrong shape, or for an aircraft that is not flying."""
