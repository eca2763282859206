"""The one base of marbctl's errors: a failure the command line reports as one message.

Every error a user can cause or meet (a bad experiment file, a database that cannot be used, an
executor that cannot start) derives from :class:`MarbctlError`; ``marbctl`` prints its message
to stderr and exits with status 1, without a traceback. Anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations


class MarbctlError(Exception):
    """A failure marbctl reports by its message alone."""
