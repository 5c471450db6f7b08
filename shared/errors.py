"""Errors every entry point reports the same way."""

__all__ = ["UsageError"]


class UsageError(Exception):
    """A command line or input the user can fix; printed without a traceback, exit 2."""
