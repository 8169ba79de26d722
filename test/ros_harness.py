"""
Test harness: an isolated ROS graph, the installed executables, child processes and a probe node.

Tests start the executables that the colcon build installed, resolved the way ``ros2 run`` does
(the prefix on ``AMENT_PREFIX_PATH`` holding the package marker, then
``<prefix>/lib/gradnmpc_ros/<exe>``), as separate processes in their own process group, and talk to
them over real DDS on a random domain restricted to localhost.

Typical use (the fixtures ``ros_env`` and ``probe`` come from ``conftest.py``)::

    def test_sim_publishes_state(probe):
        states = probe.collect('state', JointState)
        with NodeProcess('sim', params={'model': 'unicycle'}) as sim:
            probe.wait_for(lambda: len(states) >= 3, 20, 'three states from sim', alive=[sim])
"""

import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref

PACKAGE = 'gradnmpc_ros'
REPO = pathlib.Path(__file__).resolve().parents[1]
INSTALL_BASE = REPO / 'install'
INSTALL_PREFIX = INSTALL_BASE / PACKAGE
MARKER = pathlib.Path('share', 'ament_index', 'resource_index', 'packages', PACKAGE)

_ENV_KEYS = ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH', 'PATH', 'LD_LIBRARY_PATH')
_isolated = {}
_isolated_lock = threading.Lock()
_processes = weakref.WeakSet()


class NotBuiltError(FileNotFoundError):
    """An executable or the package marker is missing: the package was not built."""


def _prepend(value, entries):
    """Return the path list ``value`` with ``entries`` in front, without duplicates."""
    items = [str(e) for e in entries] + (value.split(os.pathsep) if value else [])
    out = []
    for item in items:
        if item and item not in out:
            out.append(item)
    return os.pathsep.join(out)


def _colcon_environ(base):
    """Return the variables that sourcing the colcon ``install/setup.bash`` sets (or {})."""
    setup = INSTALL_BASE / 'setup.bash'
    if not setup.is_file():
        return {}
    done = subprocess.run(
        ['bash', '-c', 'source "$1" >/dev/null 2>&1 && env -0', 'bash', str(setup)],
        env=base, capture_output=True, timeout=60, check=False)
    if done.returncode != 0:
        return {}
    env = dict(item.split('=', 1) for item in done.stdout.decode().split('\0') if '=' in item)
    return {key: env[key] for key in _ENV_KEYS if key in env}


DOMAINS = range(1, 201)


def worker_index(environ=None):
    """Return this pytest process's index among pytest-xdist workers (``gw3`` -> 3; 0 serially)."""
    worker = (os.environ if environ is None else environ).get('PYTEST_XDIST_WORKER', '')
    return int(worker[2:]) if worker.startswith('gw') and worker[2:].isdigit() else 0


def choose_base_domain(workers, environ=None):
    """
    Return the first of the ``workers`` consecutive ROS domains of a test session.

    Parameters
    ----------
    workers : int
        How many pytest processes run tests (pytest-xdist workers, or 1 serially).
    environ : dict or None
        Where ``GRADNMPC_TEST_DOMAIN`` is read (default ``os.environ``).

    Returns
    -------
    int
        ``GRADNMPC_TEST_DOMAIN`` if set, else random such that all ``workers`` domains lie in
        :data:`DOMAINS`.

    Raises
    ------
    ValueError
        If ``GRADNMPC_TEST_DOMAIN`` is not an integer or its ``workers`` domains leave 0..232.

    """
    text = (os.environ if environ is None else environ).get('GRADNMPC_TEST_DOMAIN', '').strip()
    if not text:
        return random.SystemRandom().randint(DOMAINS.start, DOMAINS.stop - max(1, workers))
    try:
        base = int(text)
    except ValueError:
        raise ValueError('GRADNMPC_TEST_DOMAIN must be a ROS domain id, got %r' % text) from None
    if not 0 <= base <= base + workers - 1 <= 232:
        raise ValueError('GRADNMPC_TEST_DOMAIN=%d with %d worker(s) needs domains %d..%d; ROS '
                         'domain ids are 0..232' % (base, workers, base, base + workers - 1))
    return base


def process_domain(environ=None):
    """
    Return the ROS domain of this pytest process: the session's base domain plus its worker index.

    The base is ``GRADNMPC_TEST_DOMAIN``; ``conftest.py`` sets it (at random) when it is unset,
    before pytest-xdist starts its workers, so that worker ``gwN`` gets base + N and no two
    workers share a domain.

    Returns
    -------
    int
        The value for ``ROS_DOMAIN_ID``.

    """
    environ = os.environ if environ is None else environ
    workers = int(environ.get('PYTEST_XDIST_WORKER_COUNT', '1') or 1)
    return choose_base_domain(workers, environ) + worker_index(environ)


def isolated_environ():
    """
    Return the variables of this session's isolated ROS environment (computed once).

    ``ROS_DOMAIN_ID`` is :func:`process_domain`;
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is ``LOCALHOST``; ``ROS_LOG_DIR`` is a fresh temp dir;
    ``AMENT_PREFIX_PATH``, ``PYTHONPATH`` and ``PATH`` are what sourcing the colcon
    ``install/setup.bash`` gives, with the venv (``sys.prefix``) on ``AMENT_PREFIX_PATH`` and its
    ``bin`` on ``PATH``.

    Returns
    -------
    dict of str to str
        The variables to put into ``os.environ`` and into every child's environment.

    """
    with _isolated_lock:
        if _isolated:
            return dict(_isolated)
        domain = str(process_domain())
        base = dict(os.environ)
        base['AMENT_PREFIX_PATH'] = _prepend(base.get('AMENT_PREFIX_PATH', ''), [sys.prefix])
        base['PATH'] = _prepend(base.get('PATH', ''), [pathlib.Path(sys.executable).parent])
        env = {key: base[key] for key in ('AMENT_PREFIX_PATH', 'PATH')}
        env.update(_colcon_environ(base))
        # The repo root makes the sources importable even before a build (tests import them).
        env['PYTHONPATH'] = _prepend(env.get('PYTHONPATH', base.get('PYTHONPATH', '')), [REPO])
        env['AMENT_PREFIX_PATH'] = _prepend(env['AMENT_PREFIX_PATH'], [])
        env.update({
            'ROS_DOMAIN_ID': domain,
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'ROS_LOG_DIR': tempfile.mkdtemp(prefix='gradnmpc_roslog_'),
            'PYTHONUNBUFFERED': '1',
            'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
        })
        _isolated.update(env)
        return dict(_isolated)


def apply_isolated_environ():
    """Put the isolated environment into ``os.environ`` and return the previous values."""
    env = isolated_environ()
    previous = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    for key in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS'):
        previous.setdefault(key, os.environ.pop(key, None))
    return previous


def restore_environ(previous):
    """Undo :func:`apply_isolated_environ` given the values it returned."""
    for key, value in previous.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def process_gone(pid):
    """Return whether no process with this pid runs any more (a zombie counts as gone)."""
    try:
        state = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return True
    return state == 'Z'


def package_prefix(env=None):
    """
    Return the first ``AMENT_PREFIX_PATH`` prefix holding the package marker, like ``ros2 run``.

    Parameters
    ----------
    env : dict or None
        Environment to read ``AMENT_PREFIX_PATH`` from; default the isolated environment.

    Returns
    -------
    pathlib.Path
        The install prefix of the package.

    Raises
    ------
    NotBuiltError
        If no prefix holds the marker.

    """
    env = isolated_environ() if env is None else env
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in prefixes:
        if (pathlib.Path(prefix) / MARKER).is_file():
            return pathlib.Path(prefix)
    raise NotBuiltError(
        'package %s is not built: no prefix on AMENT_PREFIX_PATH (%s) holds %s; '
        'run scripts/bootstrap' % (PACKAGE, os.pathsep.join(prefixes) or 'empty', MARKER))


def executable(name):
    """
    Return the installed executable ``name``, resolved the way ``ros2 run gradnmpc_ros`` does.

    Parameters
    ----------
    name : str
        Executable name from the package's entry points, e.g. ``'sim'``.

    Returns
    -------
    pathlib.Path
        ``<prefix>/lib/gradnmpc_ros/<name>``.

    Raises
    ------
    NotBuiltError
        If the package or the executable is not installed (the message says what to run).

    """
    prefix = package_prefix()
    path = prefix / 'lib' / PACKAGE / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        found = sorted(p.name for p in (prefix / 'lib' / PACKAGE).glob('*'))
        raise NotBuiltError(
            'executable %r not found at %s (installed: %s); check setup.py entry points and run '
            'scripts/bootstrap' % (name, path, ', '.join(found) or 'none'))
    return path


def _param_text(value):
    """Return a ``-p name:=value`` value as the ROS command-line (YAML) parser reads it."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_param_text(v) for v in value) + ']'
    if isinstance(value, str):
        return json.dumps(value) if _needs_quotes(value) else value
    raise TypeError('unsupported parameter value %r of type %s' % (value, type(value).__name__))


def _needs_quotes(text):
    """Return whether a string would be read by YAML as something other than that string."""
    import yaml
    try:
        return not isinstance(yaml.safe_load(text), str) or yaml.safe_load(text) != text
    except yaml.YAMLError:
        return True


class NodeProcess:
    """
    A child process running an installed executable (or a given command), as a context manager.

    The child runs ``<lib>/<exe> [args] --ros-args -r __ns:=NS -r __node:=NAME -p k:=v ...
    [ros_args]`` in its own session (process group) with the isolated environment, stdout and
    stderr going to one temp file. Leaving the ``with`` block stops the group (:meth:`stop`).

    Parameters
    ----------
    exe : str, path-like or sequence of str
        Executable name (resolved by :func:`executable`), a path, or a full command prefix such as
        ``[sys.executable, 'script.py']``.
    args : sequence of str
        Arguments before ``--ros-args``.
    ros_args : sequence of str
        Extra ROS arguments after the generated ones.
    params : dict or None
        Parameters passed as ``-p name:=value``.
    namespace, name : str or None
        Remap the node namespace (``__ns``) and name (``__node``).
    env : dict or None
        Extra environment variables for the child (on top of the isolated environment).

    """

    def __init__(self, exe, args=(), ros_args=(), params=None, namespace=None, name=None,
                 env=None):
        if isinstance(exe, str) and os.sep not in exe:
            command = [str(executable(exe))]
        elif isinstance(exe, (str, os.PathLike)):
            command = [os.fspath(exe)]
        else:
            command = [os.fspath(part) for part in exe]
        ros = []
        if namespace is not None:
            ros += ['-r', '__ns:=' + (namespace if namespace.startswith('/') else '/' + namespace)]
        if name is not None:
            ros += ['-r', '__node:=' + name]
        for key, value in (params or {}).items():
            ros += ['-p', '%s:=%s' % (key, _param_text(value))]
        ros += [str(a) for a in ros_args]
        self.command = command + [str(a) for a in args] + (['--ros-args'] + ros if ros else [])
        self.env = dict(os.environ)
        self.env.update(isolated_environ())
        self.env.update(env or {})
        self.proc = None
        self._log = None
        self.log_path = None

    def start(self):
        """Start the child in a new session; return self."""
        if self.proc is not None:
            raise RuntimeError('process already started: %s' % self)
        fd, path = tempfile.mkstemp(prefix='gradnmpc_proc_', suffix='.log')
        self.log_path = pathlib.Path(path)
        self._log = os.fdopen(fd, 'wb')
        self.proc = subprocess.Popen(
            self.command, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
            env=self.env, start_new_session=True)
        _processes.add(self)
        return self

    def __enter__(self):
        """Start the child."""
        return self.start()

    def __exit__(self, exc_type, exc, tb):
        """Stop the group; print the output so pytest shows it for a failing test."""
        self.stop()
        text = self.output()
        print('----- output of %s (exit %s) -----\n%s' % (
            ' '.join(self.command), self.returncode, text[-20000:]))
        return False

    @property
    def pid(self):
        """Process id of the child (also its process group id)."""
        return self.proc.pid

    @property
    def returncode(self):
        """Exit status (negative: killed by that signal), or None while running."""
        return None if self.proc is None else self.proc.poll()

    def alive(self):
        """Return whether the child is running."""
        return self.proc is not None and self.proc.poll() is None

    def output(self):
        """Return the child's stdout and stderr so far, as text."""
        if self.log_path is None:
            return ''
        try:
            return self.log_path.read_text(errors='replace')
        except FileNotFoundError:
            return ''

    def assert_alive(self, what='running'):
        """Raise AssertionError with the child's output unless it is still running."""
        if not self.alive():
            raise AssertionError('%s: %s exited with %s before %s; output:\n%s' % (
                self.command[0], ' '.join(self.command[1:]), self.returncode, what,
                self.output()[-8000:]))

    def wait(self, timeout=60):
        """
        Wait for the child to exit by itself and return its exit status.

        Raises
        ------
        AssertionError
            If it is still running after ``timeout`` seconds (the group is then stopped).

        """
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError('%s did not exit within %ss; output:\n%s' % (
                ' '.join(self.command), timeout, self.output()[-8000:])) from None

    def _group_exists(self):
        """Return whether any process of the child's group is left."""
        try:
            os.killpg(self.proc.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def stop(self, sig=signal.SIGINT, timeout=10):
        """
        Send ``sig`` to the child's process group, wait, then SIGKILL what is left.

        Returns
        -------
        int or None
            The child's exit status.

        """
        if self.proc is None:
            return None
        deadline = time.monotonic() + timeout
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        while self._group_exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        if self._group_exists() or self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.proc.returncode

    def __repr__(self):
        """Show the command and the state."""
        state = 'not started' if self.proc is None else (
            'pid %d running' % self.proc.pid if self.alive() else 'exit %s' % self.returncode)
        return '<NodeProcess %s (%s)>' % (' '.join(self.command), state)


def stop_all():
    """Stop every NodeProcess still running (used at the end of the session)."""
    for proc in list(_processes):
        proc.stop(timeout=5)


def _python_value(value):
    """Return the Python value of an rcl_interfaces ParameterValue (None if not set)."""
    from rclpy.parameter import parameter_value_to_python
    from rcl_interfaces.msg import ParameterType
    if value.type == ParameterType.PARAMETER_NOT_SET:
        return None
    result = parameter_value_to_python(value)
    if value.type in (ParameterType.PARAMETER_BYTE_ARRAY, ParameterType.PARAMETER_BOOL_ARRAY,
                      ParameterType.PARAMETER_INTEGER_ARRAY, ParameterType.PARAMETER_DOUBLE_ARRAY,
                      ParameterType.PARAMETER_STRING_ARRAY):
        result = list(result)
    return result


class Probe:
    """
    A test's own rclpy node, spun by an executor in a daemon thread.

    Parameters
    ----------
    name : str
        Node name prefix (a unique suffix is added).
    context : rclpy.context.Context or None
        The rclpy context (default: the global one, initialised by the ``ros_env`` fixture).

    """

    _count = 0

    def __init__(self, name='probe', context=None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        Probe._count += 1
        self._rclpy = rclpy
        self.node = rclpy.create_node('%s_%d_%d' % (name, os.getpid(), Probe._count),
                                      context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._subscriptions = []
        self._clients = {}
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._spin, name='probe-spin', daemon=True)
        self._thread.start()

    def _spin(self):
        """Spin until :meth:`destroy` or the context's shutdown."""
        from rclpy.executors import ExternalShutdownException
        try:
            while not self._stopping.is_set() and self.executor.context.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass

    def collect(self, topic, msg_type, qos=1000, with_info=False):
        """
        Subscribe to ``topic`` and return the list that received messages are appended to.

        Parameters
        ----------
        topic : str
            Topic name (relative names resolve in the root namespace).
        msg_type : type
            Message class, e.g. ``sensor_msgs.msg.JointState``.
        qos : int or rclpy.qos.QoSProfile
            History depth or a full profile (use a matching durability for latched topics).
        with_info : bool
            Append ``(message, info)`` pairs, ``info`` being rmw's message info as a dict
            (``source_timestamp``: the writer's send time, ``publication_sequence_number``...).

        Returns
        -------
        list
            Messages in arrival order; appended from the spin thread (list.append is atomic).

        """
        received = []
        callback = (lambda msg, info: received.append((msg, info))) if with_info else \
            received.append
        sub = self.node.create_subscription(msg_type, topic, callback, qos)
        with self._lock:
            self._subscriptions.append(sub)
        return received

    def publisher(self, topic, msg_type, qos=10):
        """Create and return a publisher of ``msg_type`` on ``topic``."""
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_for(self, predicate, timeout=30.0, what=None, alive=()):
        """
        Wait until ``predicate()`` is truthy and return its value.

        Parameters
        ----------
        predicate : callable
            Polled every 10 ms; exceptions propagate.
        timeout : float
            Deadline in seconds (wall clock). The defaults here are wide, for a loaded machine
            and parallel workers (60 s to match a node that starts up): a passing test never
            waits them out.
        what : str or None
            What is awaited, for the failure message.
        alive : iterable of NodeProcess
            Processes that must keep running meanwhile; if one exits the wait fails at once with
            its output.

        Raises
        ------
        AssertionError
            On timeout (naming ``what``) or when a process in ``alive`` exited.

        """
        what = what or getattr(predicate, '__name__', repr(predicate))
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            for proc in alive:
                proc.assert_alive(what)
            if time.monotonic() >= deadline:
                raise AssertionError('timed out after %.1fs waiting for %s' % (timeout, what))
            time.sleep(0.01)

    def wait_for_subscription(self, publisher, count=1, timeout=60.0):
        """Wait until ``publisher`` is matched by at least ``count`` subscriptions."""
        self.wait_for(lambda: publisher.get_subscription_count() >= count, timeout,
                      '%d subscription(s) on %s' % (count, publisher.topic_name))

    def wait_for_publisher(self, topic, count=1, timeout=60.0):
        """Wait until ``topic`` has at least ``count`` publishers in the graph."""
        self.wait_for(lambda: self.node.count_publishers(topic) >= count, timeout,
                      '%d publisher(s) on %s' % (count, topic))

    def _client(self, srv_type, name):
        """Return a cached service client."""
        key = (srv_type, name)
        with self._lock:
            if key not in self._clients:
                self._clients[key] = self.node.create_client(srv_type, name)
            return self._clients[key]

    def call(self, srv_type, name, request, timeout=30.0):
        """
        Call service ``name`` with ``request`` and return the response.

        Raises
        ------
        AssertionError
            If the service does not appear or answer within ``timeout`` seconds.

        """
        deadline = time.monotonic() + timeout
        client = self._client(srv_type, name)
        self.wait_for(client.service_is_ready, timeout, 'service %s' % name)
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(max(0.0, deadline - time.monotonic())):
            try:
                client.remove_pending_request(future)
            except (AttributeError, KeyError):
                pass
            raise AssertionError('service %s did not answer within %.1fs' % (name, timeout))
        if future.exception() is not None:
            raise future.exception()
        return future.result()

    @staticmethod
    def _service(node, service):
        """Return a node's parameter service name, e.g. ``/robot1/controller/set_parameters``."""
        return node.rstrip('/') + '/' + service

    def _parameter_values(self, node, names, timeout):
        """Return the raw ParameterValue messages of ``names`` from ``node``'s service."""
        from rcl_interfaces.srv import GetParameters
        response = self.call(GetParameters, self._service(node, 'get_parameters'),
                             GetParameters.Request(names=list(names)), timeout)
        return list(response.values)

    def get_parameters(self, node, names, timeout=30.0):
        """
        Get parameters of ``node`` (its name, with namespace if any) through its service.

        Returns
        -------
        dict
            Parameter name to Python value (None if the node does not have it).

        """
        names = list(names)
        values = self._parameter_values(node, names, timeout)
        if len(values) != len(names):
            # rclpy answers nothing at all when one name is undeclared: ask one by one.
            values = [(self._parameter_values(node, [n], timeout) or [None])[0] for n in names]
        return {n: None if v is None else _python_value(v) for n, v in zip(names, values)}

    def set_parameters(self, node, values, timeout=30.0):
        """
        Set parameters of ``node`` through its ``set_parameters`` service (as ``ros2 param set``).

        Parameters
        ----------
        node : str
            Node name, with namespace if any (``'controller'``, ``'/robot1/controller'``).
        values : dict
            Name to value; types follow the Python values (float -> double, list of float ->
            double array). An empty list takes the type of the parameter's current value.
            An ``rclpy.parameter.Parameter`` value is sent as it is.
        timeout : float
            Seconds to wait for the service and for its answer.

        Returns
        -------
        list of rcl_interfaces.msg.SetParametersResult
            One per parameter, in order: ``successful`` and ``reason``.

        """
        from rclpy.parameter import Parameter
        from rcl_interfaces.srv import SetParameters
        empty = [k for k, v in values.items() if isinstance(v, (list, tuple)) and len(v) == 0]
        kinds = {}
        if empty:
            raw = [(self._parameter_values(node, [k], timeout) or [None])[0] for k in empty]
            kinds = {k: Parameter.Type(v.type) for k, v in zip(empty, raw) if v is not None}
        params = []
        for key, value in values.items():
            if isinstance(value, Parameter):
                params.append(value.to_parameter_msg())
            elif key in empty:
                kind = kinds.get(key, Parameter.Type.NOT_SET)
                if kind == Parameter.Type.NOT_SET:
                    kind = Parameter.Type.DOUBLE_ARRAY
                params.append(Parameter(key, kind, []).to_parameter_msg())
            else:
                params.append(Parameter(key, value=value).to_parameter_msg())
        response = self.call(SetParameters, self._service(node, 'set_parameters'),
                             SetParameters.Request(parameters=params), timeout)
        return list(response.results)

    def destroy(self):
        """Stop the spin thread, then the executor, and destroy the node."""
        # The thread ends first: an executor shut down under a spin that is still waking up
        # raised in that thread (its guard condition gone: "'NoneType' object has no attribute
        # 'trigger'", seen at load 12).
        self._stopping.set()
        self._thread.join(30)   # a loaded machine may take a while to run the last callback
        self.executor.shutdown(timeout_sec=30)
        self.node.destroy_node()


def expected_backend(env=None):
    """
    Return the backend a controller started with ``env`` (default: this process's) reports.

    Written out here from the rule, not taken from the code under test: ``GRADNMPC_BACKEND=numpy``
    sends a built-in model to numpy and says so, else numba if it is installed.
    """
    env = os.environ if env is None else env
    if env.get('GRADNMPC_BACKEND', '').strip().lower() == 'numpy':
        return 'numpy (GRADNMPC_BACKEND=numpy)'
    import importlib.util
    return 'numba' if importlib.util.find_spec('numba') else 'numpy (numba not installed)'
