"""The one exception type for bad user input: the CLI turns it into one line and exit code 2."""


class OpalInputError(ValueError):
    """Bad input from the user (file, setting, name, start...). The message names the problem."""
