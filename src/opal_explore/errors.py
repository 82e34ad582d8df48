"""The exception types the CLI knows: bad user input (one line, exit code 2) and a run that
cannot go on (one line, exit code 1)."""


class OpalInputError(ValueError):
    """Bad input from the user (file, setting, name, start...). The message names the problem."""


class OpalRunError(RuntimeError):
    """A run stopped on purpose, e.g. a model query failed under ``--llm-on-error fail``."""
