"""
Long closed loops that several test files check, computed once and shared through pytest's cache.

The README's saturated rows (thousands of ticks) are checked by test_closed_loop, test_readme and
test_paper, each in whichever pytest-xdist worker picks the test up. :func:`closed_loop` is the
core's :func:`~gradnmpc_ros.closed_loop` for a fresh
:class:`~gradnmpc_ros.GradientNMPC` on a built-in model, with its result kept on disk (under
pytest's cache directory, ``.pytest_cache/d/gradnmpc_core_runs``) and a file lock per run, so that
a worker that needs a run another worker is computing waits for it instead of computing it again.

A run is found again by its key: every setting of the controller as it reads back, the model's
name and ts, x0, the noise and its seed, and a fingerprint of what could change the numbers:
the source of the whole ``gradnmpc_ros`` package (a deliberate break or a mutant is a new key),
the numpy and numba versions, the CPU, and the environment variables that choose kernels and
rounding (``GRADNMPC_BACKEND``, ``NUMBA_*``, ``OPENBLAS_*``...). A shorter run is the prefix
of a longer one (tick k depends on ticks before it only); a longer noise-free run resumes the
stored one from its last state with its controller as it was then (pickled), which gives what
one uninterrupted run gives (test_shared_runs checks both).

Without pytest's cache (``-p no:cacheprovider``, as in the mutation runs) the runs are kept in
memory for the process only. ``pytest --cache-clear`` (or ``GRADNMPC_TEST_SHARED_RUNS=off``,
which computes every run afresh) starts over.
"""

import contextlib
import dataclasses
import fcntl
import hashlib
import importlib.metadata
import inspect
import io
import os
import pathlib
import pickle
import platform

from gradnmpc_ros import closed_loop as core_closed_loop, GradientNMPC, Trajectory
import numpy as np

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / 'gradnmpc_ros'
#: Where the runs are kept; set by conftest.py from pytest's cache (None: in memory).
DIRECTORY = None
#: Above this many bytes the least recently used runs are deleted.
LIMIT = 300 * 2 ** 20
ENVIRONMENT = ('GRADNMPC_BACKEND', 'NUMBA_', 'OPENBLAS_', 'GOTO', 'OMP_', 'MKL_', 'NPY_')
_PER_TICK = tuple(f.name for f in dataclasses.fields(Trajectory)
                  if f.name not in ('times', 'states', 'goal'))
_memory = {}
_fingerprint = []


def fingerprint():
    """Return a hash of what, besides a run's settings, decides its numbers (computed once)."""
    if not _fingerprint:
        digest = hashlib.sha256()
        for path in sorted(PACKAGE.rglob('*.py')):
            digest.update(str(path.relative_to(PACKAGE)).encode() + b'\0' + path.read_bytes())
        versions = [np.__version__, platform.machine(), platform.python_version()]
        for name in ('numba', 'llvmlite'):
            try:
                versions.append(importlib.metadata.version(name))
            except importlib.metadata.PackageNotFoundError:
                versions.append('-')
        try:
            cpu = [line for line in pathlib.Path('/proc/cpuinfo').read_text().splitlines()
                   if line.startswith(('model name', 'flags'))][:2]
        except OSError:
            cpu = [platform.processor()]
        settings = sorted(f'{k}={v}' for k, v in os.environ.items() if k.startswith(ENVIRONMENT))
        digest.update(repr((versions, cpu, settings)).encode())
        _fingerprint.append(digest.hexdigest())
    return _fingerprint[0]


def _plain(value):
    """Return a setting as a hashable plain value (arrays and lists as tuples of floats)."""
    if isinstance(value, (np.ndarray, list, tuple)):
        return tuple(float(v) for v in np.ravel(value))
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def run_key(model, controller, x0, process_noise, seed):
    """
    Return the key of a run, or None if it cannot be shared.

    Only a fresh GradientNMPC (never stepped) on a built-in model (gradnmpc_ros.core.systems)
    is shared: then its settings, read back from the controller itself, the model's (its
    attributes: ts) and the plant's decide the run.
    """
    if type(controller) is not GradientNMPC or controller.last is not None:
        return None
    if type(model).__module__ != 'gradnmpc_ros.core.systems' or model is not controller.model:
        return None
    names = [n for n in inspect.signature(GradientNMPC).parameters if n != 'model']
    try:
        settings = [(name, _plain(getattr(controller, name))) for name in names]
    except AttributeError:  # a setting that does not read back: not shared
        return None
    described = repr((type(model).__name__, model.name, sorted(vars(model).items()), settings,
                      _plain(x0), float(process_noise), int(seed), fingerprint()))
    return hashlib.sha256(described.encode()).hexdigest()[:32]


@contextlib.contextmanager
def _locked(key):
    """Hold the run's file lock (across pytest-xdist workers) while the block runs."""
    if DIRECTORY is None:
        yield
        return
    pathlib.Path(DIRECTORY).mkdir(parents=True, exist_ok=True)
    with open(pathlib.Path(DIRECTORY) / f'{key}.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _load(key):
    """Return the stored (trajectory, pickled controller) of a run, or None."""
    if DIRECTORY is None:
        return _memory.get(key)
    path = pathlib.Path(DIRECTORY) / f'{key}.npz'
    try:
        with np.load(path) as stored:
            arrays = {name: stored[name] for name in stored.files}
    except (OSError, ValueError, EOFError):  # absent, or cut short: computed again
        return None
    os.utime(path)   # recently used
    controller = arrays.pop('controller').tobytes()
    return Trajectory(**arrays), controller


def _store(key, traj, controller):
    """Keep a run (atomically: written aside, then renamed); drop the least recently used."""
    pickled = pickle.dumps(controller)
    if DIRECTORY is None:
        _memory[key] = traj, pickled
        return
    directory = pathlib.Path(DIRECTORY)
    buffer = io.BytesIO()
    np.savez(buffer, controller=np.frombuffer(pickled, dtype=np.uint8), **vars(traj))
    partial = directory / f'{key}.{os.getpid()}.part'
    partial.write_bytes(buffer.getvalue())
    os.replace(partial, directory / f'{key}.npz')
    runs = sorted(directory.glob('*.npz'), key=lambda p: p.stat().st_mtime, reverse=True)
    total = 0
    for path in runs:
        total += path.stat().st_size
        if total > LIMIT:
            path.unlink(missing_ok=True)


def prefix(traj, steps):
    """Return the first ``steps`` ticks of a trajectory."""
    fields = {name: getattr(traj, name)[:steps] for name in _PER_TICK}
    return Trajectory(times=traj.times[:steps + 1], states=traj.states[:steps + 1],
                      goal=traj.goal, **fields)


def joined(first, then, ts):
    """Return the run ``first`` continued by ``then`` (which starts at its last state)."""
    fields = {name: np.concatenate([getattr(first, name), getattr(then, name)])
              for name in _PER_TICK}
    states = np.concatenate([first.states, then.states[1:]])
    return Trajectory(times=np.arange(len(states)) * ts, states=states, goal=first.goal,
                      **fields)


def closed_loop(model, controller, x0, steps, process_noise=0.0, seed=0):
    """
    Return the core's closed loop of these arguments, shared with other tests that run it.

    A run that cannot be shared (see :func:`run_key`) is computed as it is. A shared one is
    read from the cache if a run at least this long is there, else computed (a noise-free one
    resumed from a shorter stored run) and stored. The caller's ``controller`` is stepped only
    when this process computes the run from its start.
    """
    key = None
    if os.environ.get('GRADNMPC_TEST_SHARED_RUNS', '').strip().lower() != 'off':
        key = run_key(model, controller, x0, process_noise, seed)
    if key is None:
        return core_closed_loop(model, controller, x0, steps, process_noise, seed)
    with _locked(key):
        stored = _load(key)
        if stored is not None and len(stored[0].times) > steps:
            return prefix(stored[0], steps)
        if stored is not None and process_noise == 0.0:
            done, resumed = stored[0], pickle.loads(stored[1])
            rest = core_closed_loop(model, resumed, done.states[-1], steps - len(done.inputs))
            traj, controller = joined(done, rest, model.ts), resumed
        else:
            traj = core_closed_loop(model, controller, x0, steps, process_noise, seed)
        _store(key, traj, controller)
        return traj
