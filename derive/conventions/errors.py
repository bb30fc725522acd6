"""The command line's exit statuses and the one error type for bad input.

Every error a user can cause (a bad geometry file, a bad option, an output path that may not be
written) is a :class:`UsageError` whose message names the input; the command line prints it on
one line and exits with :data:`EXIT_BAD_INPUT`, having changed nothing on disk.
"""

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(ValueError):
    """Bad input; the message names it (an option, a file, a key)."""
