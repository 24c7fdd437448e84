"""User-facing errors.

A :class:`UserError` is a problem the user can fix (bad input, missing data,
unknown scene). The CLI prints its message as one line and exits non-zero,
without a traceback unless ``runtime.debug=true``.
"""


class UserError(Exception):
    """An error caused by input or configuration; the message says what, where and how to fix."""


class StageFailed(Exception):
    """A stage stopped on a problem detected in its own computation (e.g. NaN during optimisation)."""


class StageError(StageFailed):
    """Any failure inside a stage but a UserError (a StageFailed, an OSError such as a full disk, a bug), as one line.

    The message names the stage, the file where the cause names one, and the cause; the CLI
    prints it and exits 3 (the full traceback only with ``runtime.debug=true``).
    """

    def __init__(self, stage: str, message: str):
        super().__init__(f"stage {stage}: {message}")
        self.stage = stage

    @classmethod
    def from_exception(cls, stage: str, exc: BaseException, hint: str = "") -> "StageError":
        return cls(stage, describe(exc) + (f"; {hint}" if hint else ""))


def describe(exc: BaseException) -> str:
    """One line for an exception: its type, the file it names (OSError) and its message."""
    if isinstance(exc, OSError) and exc.strerror:
        files = [f for f in (exc.filename, exc.filename2) if f]
        where = f" ({' -> '.join(map(str, files))})" if files else ""
        return f"{type(exc).__name__}: {exc.strerror}{where}"
    msg = " ".join(str(exc).split()) or "(no message)"
    if len(msg) > 300:
        msg = msg[:297] + "..."
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    where = f" at {tb.tb_frame.f_code.co_filename.rsplit('/', 1)[-1]}:{tb.tb_lineno}" if tb is not None else ""
    return f"{type(exc).__name__}: {msg}{where}"
