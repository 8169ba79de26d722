"""
The machine a benchmark ran on, said above and below its table: date, CPU model, cores, load.

The project's machines are shared VMs: an absolute time or rate says as much about the other
work on the host as about the code. Every benchmark prints :func:`header` first and
:func:`footer` last, so a table on doc/measured.md carries when and where it was taken and how
busy the machine was (the load average at the start and at the end), and the page states the
ratios each table holds to an anchor timed in the same run.
"""

import datetime
import os
import platform
import sys


def cpu_model():
    """Return the CPU's model name (``/proc/cpuinfo``; the platform's name elsewhere)."""
    try:
        with open('/proc/cpuinfo') as info:
            for line in info:
                if line.startswith('model name'):
                    return line.partition(':')[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or 'unknown CPU'


def load():
    """Return the 1, 5 and 15 minute load averages as text (``'-'`` where there are none)."""
    try:
        return ', '.join(f'{value:.1f}' for value in os.getloadavg())
    except OSError:
        return '-'


def header(argv=None):
    """Return the line above a table: the command, the date, the CPU, its cores, the load."""
    argv = sys.argv if argv is None else argv
    command = ' '.join([f'benchmarks/{os.path.basename(argv[0])}'] + list(argv[1:]))
    now = datetime.datetime.now(datetime.timezone.utc)
    return (f'`{command}`: {now:%Y-%m-%d %H:%M} UTC, {cpu_model()}, {os.cpu_count()} cores, '
            f'load average {load()} (1, 5, 15 min) at the start')


def footer():
    """Return the line below a table: the load average at the end."""
    return f'load average {load()} at the end'


def measured(main):
    """Run a benchmark's ``main()`` between :func:`header` and :func:`footer`; its exit status."""
    print(header(), flush=True)
    try:
        return main()
    finally:
        print(footer(), flush=True)
