"""User-facing errors.

A :class:`UserError` is a problem the user can fix (bad input, missing data,
unknown scene). The CLI prints its message as one line and exits non-zero,
without a traceback unless ``runtime.debug=true``.
"""


class UserError(Exception):
    """An error caused by input or configuration; the message says what, where and how to fix."""


class StageFailed(Exception):
    """A stage stopped on a problem detected in its own computation (e.g. NaN during optimisation)."""
