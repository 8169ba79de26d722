"""
``reindex``: write a finalized copy of a log whose recorder was killed (``ros2 bag reindex``).

Run::

    ros2 run gradnmpc_ros reindex runs/killed.mcap              # -> runs/killed-reindexed.mcap
    ros2 run gradnmpc_ros reindex runs/killed.mcap -o runs/fixed.mcap --overwrite

A recorder stopped by SIGKILL (or a full disk, a power cut) leaves a file without summary and
footer: ``plot`` and ``replay --allow-truncated`` read it, but general MCAP readers (the ``mcap``
library's ``make_reader``, rosbags' ``AnyReader``) refuse it. The copy holds every complete
record of the original (schemas, channels with their offered QoS, messages with their log and
publish times, the parameter metadata) followed by chunk and message indexes, statistics, a
summary and a footer, so every reader opens it in full. The original is never modified; the
copy is written to a temporary file and renamed into place only when it is complete.

Exit status: 0 written, 2 with one error line (unreadable input, existing output).
"""

import argparse
import os
from pathlib import Path
import sys
from typing import List, Optional

from gradnmpc_ros.logs.mcap_io import LogError, LogReader, LogWriteError, LogWriter


def default_output(path: Path) -> Path:
    """Return ``<stem>-reindexed.mcap`` next to ``path``."""
    return path.with_name(f'{path.stem}-reindexed.mcap')


def _new_temporary(output: Path) -> Path:
    """
    Create an empty hidden file beside ``output`` and return its path.

    Created as any new file is, mode 0666 less the umask (0644 by default), which the renamed
    copy keeps: ``tempfile.mkstemp`` would make it 0600, readable by its owner only, unlike
    every other log.
    """
    while True:
        path = output.parent / f'.{output.name}.{os.urandom(4).hex()}'
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return path


def reindex(source, output, overwrite: bool = False) -> LogReader:
    """
    Copy every complete record of ``source`` into a finalized log at ``output``.

    Returns the reader of the source (``truncated`` and ``problem`` say what was cut off).

    Raises
    ------
    LogError
        If the source cannot be read (see :class:`LogReader`).
    LogWriteError
        If the output exists (and ``overwrite`` is false) or cannot be written.

    """
    output = Path(output)
    log = LogReader(source, allow_truncated=True)
    if output.exists() and not overwrite:
        raise LogWriteError(output, 'exists already (--overwrite replaces it)')
    if output.resolve() == Path(source).resolve():
        raise LogWriteError(output, 'is the input; write the copy to another file')
    temporary = _new_temporary(output)
    try:
        with LogWriter(temporary, overwrite=True, max_chunk_age=0,
                       library=f'gradnmpc_ros reindex ({log.check.library})') as writer:
            for topic, info in log.channels.items():
                writer.add_channel(topic, info.type_name, info.qos, definition=info.definition)
            for name, data in log.metadata:
                writer.add_metadata(name, data)
            for raw in log.raw_messages():
                writer.write(raw.topic, raw.log_time_ns, raw.data, raw.publish_time_ns)
        os.replace(temporary, output)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return log


def main(args: Optional[List[str]] = None) -> int:
    """Run ``reindex``; 0 when the copy is written, 2 with one error line otherwise."""
    parser = argparse.ArgumentParser(
        prog='reindex', description='Write a finalized copy (indexes, statistics, summary) of '
        'a gradnmpc_ros MCAP log whose recorder was killed.',
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog='examples:\n'
        '  ros2 run gradnmpc_ros reindex runs/killed.mcap     # -> runs/killed-reindexed.mcap\n'
        '  ros2 run gradnmpc_ros reindex runs/killed.mcap -o runs/fixed.mcap --overwrite\n'
        '  ros2 run gradnmpc_ros plot runs/killed-reindexed.mcap -o figs')
    parser.add_argument('log', metavar='FILE.mcap', help='the cut-off (or any) log')
    parser.add_argument('-o', '--output', metavar='NEW.mcap',
                        help='copy to write (default: <stem>-reindexed.mcap next to the log)')
    parser.add_argument('--overwrite', action='store_true', help='replace an existing output')
    options = parser.parse_args(sys.argv[1:] if args is None else args)
    source = Path(options.log)
    output = Path(options.output) if options.output else default_output(source)
    try:
        log = reindex(source, output, options.overwrite)
    except (LogError, LogWriteError) as exc:
        print(f'reindex: error: {exc}', file=sys.stderr)
        return 2
    state = f'cut off ({log.problem})' if log.truncated else 'complete'
    print(f'reindex: wrote {output}: {log.message_count} messages on {len(log.channels)} '
          f'topics from {source}, which was {state}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
