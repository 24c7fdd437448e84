"""The run's log file handler (``conf/hydra/job_logging/pipeline.yaml``): a full disk never breaks a run.

Python's ``logging.FileHandler`` prints a ``--- Logging error ---`` traceback for every record it cannot
write (a full disk, a read-only or vanished folder). This one opens the file at the first record and, on
the first failed write, closes it, says so once on the console (as a warning log line, stdout) and keeps
quiet from then on; the run goes on and its own errors stay one line.
"""

from __future__ import annotations

import logging


class TolerantFileHandler(logging.FileHandler):
    """A ``FileHandler`` (opened lazily) that turns itself off at its first failed write."""

    def __init__(self, filename, mode: str = "a", encoding: str | None = None, errors: str | None = None):
        super().__init__(filename, mode=mode, encoding=encoding, delay=True, errors=errors)
        self.failed: BaseException | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.failed is not None:
            return
        try:
            super().emit(record)
            self.flush()
        except RecursionError:
            raise
        except Exception as e:  # OSError (ENOSPC, EROFS, ...) from open, write or flush
            self._fail(e)

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802  (logging's name)
        import sys

        self._fail(sys.exc_info()[1] or OSError("unknown error"))

    def _fail(self, e: BaseException) -> None:
        if self.failed is not None:
            return
        self.failed = e
        try:
            if self.stream is not None:
                self.stream.close()
        except Exception:
            pass
        self.stream = None
        from pipeline.errors import describe

        logging.getLogger("pipeline").warning("the log file %s cannot be written (%s); logging to the console only",
                                              self.baseFilename, describe(e))
