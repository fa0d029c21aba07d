"""Python's warnings, as the command prints them: one line each on stderr."""

import contextlib
import sys
import warnings


@contextlib.contextmanager
def warning_lines(command: str):
    """Python's warnings, while inside, as one line each on stderr, named by `command`."""
    with warnings.catch_warnings():
        warnings.showwarning = lambda message, *_: print(f"phongfit {command}: warning: {message}", file=sys.stderr)
        yield
