"""
Running a sweep: local processes by default, or an existing Dask cluster; progress; resume.

Rows are appended to the CSV as cases finish (in whatever order they finish); the case_id column
says which case a row is. A row depends only on its case (except the wall-clock columns), so a
local run and a cluster run of one sweep give the same rows.
"""

import concurrent.futures
from dataclasses import dataclass
import multiprocessing
import os
import sys
import time
import uuid

from .case import BaselineUnavailable, columns, run_case
from .results import ResultsFile
from .spec import SweepError

__all__ = ['default_jobs', 'Progress', 'run_sweep', 'SweepSummary']


@dataclass
class SweepSummary:
    """What a call of :func:`run_sweep` did."""

    total: int
    already_done: int
    ran: int
    refused: int
    failed: int
    seconds: float

    @property
    def complete(self):
        """Whether every case of the sweep now has a row."""
        return self.already_done + self.ran == self.total


def default_jobs():
    """Return how many local cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class Progress:
    """
    A progress line with rate and ETA: tqdm when installed (and ``style`` allows), else plain.

    ``style`` is 'auto' (tqdm if importable, else plain), 'bar' (tqdm), 'plain' (a line every
    ``every`` seconds and at the end) or 'none'.
    """

    def __init__(self, total, initial=0, style='auto', stream=None, every=5.0):
        self.total, self.count, self.initial = total, initial, initial
        stream = sys.stderr if stream is None else stream
        self.style, self.stream, self.every = style, stream, every
        self.started = self.last_print = time.monotonic()
        self._bar = None
        if style in ('auto', 'bar'):
            try:
                from tqdm import tqdm
            except ImportError:
                if style == 'bar':
                    raise SweepError('--progress bar needs tqdm (pip install tqdm)') from None
                self.style = 'plain'
            else:
                self.style = 'bar'
                self._bar = tqdm(total=total, initial=initial, unit='case', file=stream,
                                 dynamic_ncols=True, smoothing=0.1)

    def update(self):
        """Count one more finished case."""
        self.count += 1
        if self._bar is not None:
            self._bar.update(1)
        elif self.style == 'plain':
            now = time.monotonic()
            if now - self.last_print >= self.every or self.count == self.total:
                self.last_print = now
                print(self.line(now), file=self.stream, flush=True)

    def line(self, now=None):
        """Return 'sweep: 12/48 cases (25%), 2.1 cases/s, ETA 17 s'."""
        now = time.monotonic() if now is None else now
        ran, left = self.count - self.initial, self.total - self.count
        rate = ran / max(now - self.started, 1e-9)
        eta = f'{left / rate:.0f} s' if rate > 0 else '?'
        percent = 100.0 * self.count / self.total if self.total else 100.0
        return (f'sweep: {self.count}/{self.total} cases ({percent:.0f}%), '
                f'{rate:.3g} cases/s, ETA {eta}')

    def close(self):
        """Finish the bar."""
        if self._bar is not None:
            self._bar.close()


def run_sweep(sweep, output, jobs=None, scheduler=None, fresh=False, progress='auto',
              log=None):
    """
    Run the cases of ``sweep`` that ``output`` (CSV) does not hold yet, appending their rows.

    Parameters
    ----------
    sweep : Sweep
        The parsed sweep file.
    output : path-like
        The CSV; an existing one of the same sweep is resumed (its cases are not run again).
    jobs : int or None
        Local worker processes (default: the cores this process may use; 1 runs in-process).
    scheduler : str or None
        Address of a running Dask distributed scheduler: run the cases there instead.
    fresh : bool
        Replace an existing ``output``.
    progress : {'auto', 'bar', 'plain', 'none'}
        The progress display (see :class:`Progress`).
    log : file or None
        Where the progress and the notes go (default: stderr).

    Returns
    -------
    SweepSummary

    """
    started = time.monotonic()
    log = sys.stderr if log is None else log
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise SweepError(f'--jobs must be >= 1 (got {jobs})')
    client = _connect(scheduler) if scheduler else None
    try:
        return _run(sweep, output, jobs, client, fresh, progress, log, started)
    finally:
        if client is not None:
            client.close()


def _run(sweep, output, jobs, client, fresh, progress, log, started):
    scheduler = client.scheduler.address if client is not None else None
    with ResultsFile(output, columns(sweep.state_labels), fresh) as results:
        already = sum(case['case_id'] in results.done for case in sweep.cases)
        todo = [case for case in sweep.cases if case['case_id'] not in results.done]
        refused = 0
        if not scheduler and any(case['controller'] == 'ipopt' for case in todo):
            from .ipopt import available
            if not available():
                ipopt = [case for case in todo if case['controller'] == 'ipopt']
                refused = len(ipopt)
                todo = [case for case in todo if case['controller'] != 'ipopt']
                print(f'sweep: {refused} ipopt cases refused: casadi is not installed '
                      '(pip install casadi)', file=log)
        where = f'scheduler {scheduler}' if scheduler else f'{min(jobs, max(len(todo), 1))} ' \
            'local process(es)'
        note = ', dropped a partial last row' if results.dropped else ''
        print(f'sweep {sweep.name}: {len(sweep.cases)} cases, {already} already in {output}'
              f'{note}; running {len(todo)} on {where}', file=log)
        bar = None if progress == 'none' else Progress(
            len(sweep.cases) - refused, already, progress, log)
        failed = ran = 0
        cases = _dask_cases(todo, client) if client else _local_cases(todo, jobs)
        try:
            for case, row, problem in cases:
                if problem is not None:
                    if isinstance(problem, BaselineUnavailable):
                        refused += 1
                    else:
                        failed += 1
                    print(f"sweep: case {case['case']} ({case['case_id']}) not run: "
                          f"{' '.join(str(problem).split())}", file=log)
                    continue
                results.append(row)
                ran += 1
                if bar is not None:
                    bar.update()
        finally:
            cases.close()  # now, not when the garbage collector gets to it: stops the workers
            if bar is not None:
                bar.close()
    return SweepSummary(len(sweep.cases), already, ran, refused, failed,
                        time.monotonic() - started)


def _safe(case):
    """Run a case in a worker; return (case, row, None) or (case, None, exception)."""
    try:
        return case, run_case(case), None
    except (BaselineUnavailable, ImportError, ValueError, TypeError, RuntimeError) as exc:
        return case, None, exc


def _local_cases(todo, jobs):
    """Yield (case, row, problem) as cases finish on local processes (in-process for 1 job)."""
    if jobs == 1 or len(todo) <= 1:
        for case in todo:
            yield _safe(case)
        return
    context = multiprocessing.get_context('spawn')
    from gradnmpc_ros.processes import stop_with_parent
    # a worker stops with this process, even if it is killed (SIGKILL)
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=min(jobs, len(todo)),
                                                  mp_context=context,
                                                  initializer=stop_with_parent,
                                                  initargs=(os.getpid(),))
    try:
        futures = [pool.submit(_safe, case) for case in todo]
        for future in concurrent.futures.as_completed(futures):
            yield future.result()
    except BaseException:  # Ctrl-C, SIGTERM, or a caller that stopped reading (GeneratorExit)
        # the cases under way would run to their end first: stop them, their rows are lost
        for process in list((pool._processes or {}).values()):  # noqa: SLF001
            process.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _connect(scheduler):
    """Return a Dask client of the scheduler at this address; SweepError (one line) if not."""
    try:
        from distributed import Client
    except ImportError:
        raise SweepError("--scheduler needs dask.distributed (pip install 'dask[distributed]')"
                         ) from None
    try:
        return Client(scheduler, timeout='10s', set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f'--scheduler {scheduler}: cannot connect: '
                         f"{' '.join(str(exc).split())}") from None


def _dask_cases(todo, client):
    """Yield (case, row, problem) as cases finish on the Dask cluster of ``client``."""
    from distributed import as_completed
    token = uuid.uuid4().hex[:8]
    futures = [client.submit(_safe, case, key=f"gradnmpc-sweep-{case['case_id']}-{token}",
                             pure=False) for case in todo]
    for future in as_completed(futures, loop=client.loop):
        yield future.result()
        future.release()
