"""The errors a user can cause, as one family the command line reports without a traceback.

``EnqueryError`` is what the CLI's error boundary turns into one ``error: ...`` line and exit
code 2; every subclass's message names the file or argument and what is wrong with it. Anything
else reaching the boundary is a bug in enquery and is reported as one.
"""

from __future__ import annotations


class EnqueryError(Exception):
    """A problem with the user's input: a file, a folder, an argument or a config value."""


class InvalidInputError(EnqueryError, ValueError):
    """An argument or config value outside what the function accepts (a ``ValueError``, so
    callers that catch ``ValueError`` keep working)."""
