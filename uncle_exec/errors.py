"""Errors that reach a user as a message, not a traceback."""


class UserError(Exception):
    """Bad input from the user (a file, a flag, a value). The CLI prints the message and exits with 2."""


class ConfigError(UserError):
    """A scenario / profile / experiment file failed validation.

    The message names the file, the key and what was expected.
    """
