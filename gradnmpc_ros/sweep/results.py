"""
The results table: CSV, one row per case, appended as cases finish, resumable after a kill.

Each row is written with one ``write`` to a file opened for appending, so a killed sweep leaves
complete rows and at most one partial last line; opening the file again drops that line and
reports the finished cases, which a resumed sweep skips. Floats are written with ``repr``
(shortest round trip), so two runs of a case give the same text bit for bit.
"""

import csv
import io
import math
import os
import pathlib

from .spec import SweepError

__all__ = ['format_value', 'read_rows', 'ResultsFile']


def format_value(value):
    """Return a cell's text: '' for None, repr for floats (inf for unbounded), str otherwise."""
    if value is None:
        return ''
    if isinstance(value, bool):
        return 'True' if value else 'False'
    if isinstance(value, float):
        return 'inf' if math.isinf(value) and value > 0 else repr(value)
    return str(value)


class ResultsFile:
    """
    A sweep's CSV, open for appending rows.

    Parameters
    ----------
    path : path-like
    columns : sequence of str
        The header; an existing file must have exactly this header.
    fresh : bool
        Start over: an existing file is replaced.

    Attributes
    ----------
    done : set of str
        case_id of every complete row already in the file.
    dropped : int
        1 when a partial last line (a kill in mid-write) was removed, else 0.

    """

    def __init__(self, path, columns, fresh=False):
        self.path = pathlib.Path(path)
        self.columns = tuple(columns)
        self.done = set()
        self.dropped = 0
        if self.path.exists() and not fresh:
            self._resume()
        else:
            try:
                if self.path.parent != pathlib.Path(''):
                    self.path.parent.mkdir(parents=True, exist_ok=True)
                self.path.write_text(self._line(self.columns))
            except OSError as exc:
                raise SweepError(f'{self.path}: cannot write: {exc.strerror}') from None
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def _resume(self):
        try:
            data = self.path.read_bytes()
        except OSError as exc:
            raise SweepError(f'{self.path}: cannot read: {exc.strerror}') from None
        end = data.rfind(b'\n') + 1
        if end < len(data):
            self.dropped = 1
        text = data[:end].decode('utf-8', errors='replace')
        reader = csv.reader(io.StringIO(text))
        header = next(reader, None)
        if header is None:
            self.path.write_text(self._line(self.columns))
            return
        if tuple(header) != self.columns:
            raise SweepError(f"{self.path}: its columns are not this sweep's (another model or "
                             'an older version); pass --fresh to start over or another --output')
        for row in reader:
            if len(row) == len(self.columns):
                self.done.add(row[1])
        if self.dropped:
            os.truncate(self.path, end)

    def _line(self, values):
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator='\n').writerow(values)
        return buffer.getvalue()

    def append(self, row):
        """Write one row (a dict with every column) in a single write."""
        line = self._line([format_value(row[key]) for key in self.columns]).encode()
        os.write(self._fd, line)
        self.done.add(row['case_id'])

    def close(self):
        """Close the file."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# Columns that stay text: a case id of hex digits may read as a number ('0123...', '12e4...').
TEXT = ('case_id',)


def read_rows(*paths):
    """Read sweep CSVs into a list of dicts, numbers parsed ('' -> None); later files append."""
    rows = []
    for path in paths:
        try:
            with open(path, newline='') as stream:
                for row in csv.DictReader(stream):
                    rows.append({key: value if key in TEXT else _parse(value)
                                 for key, value in row.items()})
        except OSError as exc:
            raise SweepError(f'{path}: cannot read: {exc.strerror}') from None
        except csv.Error as exc:
            raise SweepError(f'{path}: not a sweep CSV: {exc}') from None
    return rows


def _parse(text):
    if text is None or text == '':
        return None
    if text in ('True', 'False'):
        return text == 'True'
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text
