"""
Child processes of the tools: each in its own process group, stopped by group, none left behind.

Every tool that starts processes (``experiment``, ``paper``, ``replay --what-if``, ``fleet
--processes``) starts them with :func:`start`: the child leads a new session (a Ctrl-C in the
terminal reaches only the tool, which stops its children in the order it needs), and it is asked
to stop with SIGTERM by the kernel the moment the tool dies (``PR_SET_PDEATHSIG``), so a child
does not outlive a tool killed with SIGKILL. :func:`stop` signals the groups, waits, and
SIGKILLs whatever is left of each group, the leader's own children included. :class:`Child` is
one node process of a tool with its output in a file, and :func:`executable` finds a node's
executable in the ament index, as ``ros2 run`` does.

On SIGINT or SIGTERM a tool stops its children and exits ``128 + signal`` (130 for Ctrl-C, 143
for SIGTERM), as a shell reports a process killed by that signal, after one line saying so and
without a traceback: :func:`interruptible`, or :class:`Interrupted` and :func:`raise_on_signals`.
:func:`end_program` ends a finished program without the interpreter's slow teardown.
Nothing here imports rclpy.
"""

import atexit
import ctypes
import ctypes.util
import os
import pathlib
import signal
import subprocess
import sys
import time

#: the signals a tool treats as a request to stop
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_PR_SET_PDEATHSIG = 1
PACKAGE = 'gradnmpc_ros'


def exit_code(signum):
    """Return the exit status of a tool stopped by ``signum``: 130 for SIGINT, 143 for SIGTERM."""
    return 128 + int(signum)


class Interrupted(KeyboardInterrupt):
    """
    SIGINT or SIGTERM arrived: ``signum`` says which (a KeyboardInterrupt, caught as one).

    Parameters
    ----------
    signum : int
        The signal received.

    """

    def __init__(self, signum=signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self):
        """Return the tool's exit status: 130 (SIGINT) or 143 (SIGTERM)."""
        return exit_code(self.signum)


def _raise_interrupted(signum, frame):
    """Signal handler: raise :class:`Interrupted` in the main thread."""
    raise Interrupted(signum)


def raise_on_signals():
    """Make SIGINT and SIGTERM raise :class:`Interrupted`; return the previous handlers."""
    return {sig: signal.signal(sig, _raise_interrupted) for sig in STOP_SIGNALS}


def ignore_signals():
    """Ignore SIGINT and SIGTERM (while stopping the children); return the previous handlers."""
    return {sig: signal.signal(sig, signal.SIG_IGN) for sig in STOP_SIGNALS}


def restore_signals(previous):
    """Put back the handlers returned by :func:`raise_on_signals` or :func:`ignore_signals`."""
    for sig, handler in previous.items():
        signal.signal(sig, handler)


def interruptible(name, body, *args, note=''):
    """
    Return ``body(*args)``; on SIGINT or SIGTERM meanwhile, one line and 130 or 143 instead.

    The line is ``<name>: interrupted (SIGINT)`` and ``note`` after a semicolon, if given
    (what was kept); ``body`` stops its own children as :class:`Interrupted` passes through.
    """
    previous = raise_on_signals()
    try:
        return body(*args)
    except Interrupted as stop:
        print(f'{name}: interrupted ({signal.Signals(stop.signum).name})'
              + (f'; {note}' if note else ''), file=sys.stderr)
        return stop.exit_code
    finally:
        restore_signals(previous)


class SignalFlag:
    """
    What SIGINT and SIGTERM set, for tools that stop between steps: an event and the signal.

    Parameters
    ----------
    event : threading.Event
        Set by the handler (waited on by the tool's loop).

    """

    def __init__(self, event):
        self.event = event
        self.signum = None

    def install(self):
        """Make SIGINT and SIGTERM set the event and remember the signal."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.signum is None:
            self.signum = signum
        self.event.set()

    @property
    def exit_code(self):
        """Return 130 or 143 after a signal, None before."""
        return None if self.signum is None else exit_code(self.signum)


def _prctl():
    """Return libc's ``prctl`` (looked up once, before any fork), or None where there is none."""
    global _PRCTL
    if _PRCTL is None:
        try:
            _PRCTL = ctypes.CDLL(ctypes.util.find_library('c'), use_errno=True).prctl
        except (OSError, AttributeError, TypeError):
            _PRCTL = False
    return _PRCTL or None


_PRCTL = None


def stop_with_parent(parent):
    """
    Ask the kernel for SIGTERM when this process's parent (pid ``parent``) dies.

    Called in a child: between fork and exec (:func:`start`), or first thing in a worker of a
    process pool (its ``initializer``). If the parent died already, stop at once.
    """
    prctl = _prctl()
    if prctl is None:
        return
    prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)


def _death_signal_setter():
    """Return the ``preexec_fn`` that makes a child stop with this process (None if no prctl)."""
    if _prctl() is None:
        return None
    parent = os.getpid()
    # between fork and exec only async-signal-safe work: the library was looked up above
    return lambda: stop_with_parent(parent)


def start(argv, **popen):
    """
    Start ``argv`` as the leader of a new session, stopped (SIGTERM) if this process dies.

    Parameters
    ----------
    argv : sequence
        The command (items are passed through ``str``).
    **popen
        Passed to :class:`subprocess.Popen` (``stdout``, ``env``, ...).

    Returns
    -------
    subprocess.Popen
        The child; its pid is its process group id.

    """
    return subprocess.Popen([str(item) for item in argv], start_new_session=True,
                            preexec_fn=_death_signal_setter(), **popen)


def signal_group(process, sig):
    """Send ``sig`` to the process group led by ``process`` (nothing if it is gone)."""
    try:
        os.killpg(process.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def stop(processes, timeout, sig=signal.SIGINT):
    """
    Send ``sig`` to every group at once, wait up to ``timeout`` s in all, SIGKILL the rest.

    Whatever is left in a group after its leader exited (a grandchild) is killed too.

    Parameters
    ----------
    processes : sequence of subprocess.Popen
        Children started with :func:`start`.
    timeout : float
        Seconds for all of them together.
    sig : int
        The polite signal.

    Returns
    -------
    list of int
        Their exit statuses, in order.

    """
    for process in processes:
        if process.poll() is None:
            signal_group(process, sig)
    deadline = time.monotonic() + timeout
    for process in processes:
        try:
            process.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        signal_group(process, signal.SIGKILL)
        process.wait()
    return [process.returncode for process in processes]


def end_program(code, as_program=True):
    """
    Return ``code``; as the program itself (``as_program``), exit with it at once instead.

    A node stops in about 0.2 s, then the interpreter's teardown took 1.1-1.9 s more (measured
    on the 2-core machine: a process that had loaded numba kernels, freeing LLVM's compiled
    code; 0.4 s without), long past the 2 s in which a tool must have stopped its children.
    Once every node is destroyed and rclpy shut down nothing is left to tear down: the exit
    handlers run, the output is flushed and the process ends (``os._exit``). Called in-process
    (tests, a caller's own ``main``), it only returns ``code``.
    """
    if not as_program:
        return code
    atexit._run_exitfuncs()  # noqa: SLF001 - what a normal exit would run first
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code if isinstance(code, int) else 1)


def package_prefix(env=None):
    """Return the AMENT_PREFIX_PATH entry that holds the package marker, as ros2 run does."""
    env = os.environ if env is None else env
    for prefix in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        marker = pathlib.Path(prefix, 'share', 'ament_index', 'resource_index', 'packages',
                              PACKAGE)
        if prefix and marker.is_file():
            return pathlib.Path(prefix)
    raise FileNotFoundError(f'package {PACKAGE} not found on AMENT_PREFIX_PATH (build it and '
                            'source install/setup.bash)')


def executable(name, env=None):
    """Return ``<prefix>/lib/gradnmpc_ros/<name>`` (FileNotFoundError naming it if missing)."""
    path = package_prefix(env) / 'lib' / PACKAGE / name
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'executable {path} is missing (rebuild the package)')
    return path


class Child:
    """One node process in its own process group (:func:`gradnmpc_ros.processes.start`)."""

    def __init__(self, name, argv, log_dir):
        self.name = name
        self.log_path = pathlib.Path(log_dir, f'{name}.log')
        self._log = open(self.log_path, 'wb')
        self.process = start(argv, stdout=self._log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL)

    def alive(self):
        """Whether the process still runs."""
        return self.process.poll() is None

    def stop(self, timeout=10.0):
        """SIGINT the group, wait, then SIGKILL; return the exit code."""
        return stop_children([self], timeout)[0]

    def tail(self, lines=5):
        """Return the last lines of the process output."""
        try:
            text = self.log_path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join(text[-lines:])


def stop_children(children, timeout=10.0):
    """
    SIGINT every child's group at once, wait up to ``timeout`` s in all, SIGKILL the rest.

    Returns their exit codes in order.
    """
    codes = stop([child.process for child in children], timeout)
    for child in children:
        child._log.close()
    return codes
