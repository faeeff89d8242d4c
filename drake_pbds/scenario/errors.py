"""The errors a user caused, which every command prints as one line
``error: <message>`` and exits with status 2 (never a traceback)."""


class UserError(Exception):
    """Bad input from the user: an argument, an output folder, a file."""


class ConfigError(UserError, ValueError):
    """A scenario file or value is wrong; the message says where and why."""
