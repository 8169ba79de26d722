"""
The errors of the log format: one class per thing that can be wrong with a log file.

Reading raises a :class:`LogError` (a ValueError: the file's content is bad) naming the path and
the reason; writing raises a :class:`LogWriteError` (an OSError: the file system said no); a
message type without a ``.msg`` file in the ament index is a :class:`SchemaError`.
"""

from pathlib import Path


class LogError(ValueError):
    """A log file cannot be read; the message names the path and the reason."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{self.path}: {reason}')


class LogMissingError(LogError):
    """The path does not exist or is not a regular file."""


class LogEmptyError(LogError):
    """The file has zero bytes."""


class NotMcapError(LogError):
    """The file does not start with the MCAP magic bytes."""


class LogCorruptError(LogError):
    """A record is malformed, a chunk fails its CRC or does not decompress."""


class LogProfileError(LogError):
    """The MCAP header names a profile other than ``ros2``."""


class LogTruncatedError(LogError):
    """The file ends before its footer (the writer was killed or the disk filled)."""


class LogSummaryError(LogError):
    """The footer is present but the summary section is missing or unreadable."""


class SchemaError(LookupError):
    """A message type's ``.msg`` definition cannot be found in the ament index."""


class LogWriteError(OSError):
    """The log cannot be created or written (unwritable path, full disk, closed writer)."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{self.path}: {reason}')


class LogExistsError(LogWriteError, FileExistsError):
    """The output file exists and overwriting was not asked for."""


def corrupt_record(path, offset: int, reason: str) -> LogCorruptError:
    """Return the error of a malformed record that starts at byte ``offset`` of ``path``."""
    return LogCorruptError(path, f'corrupt record at byte {offset}: {reason}')
