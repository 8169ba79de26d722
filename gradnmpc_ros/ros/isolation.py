"""
A ROS domain of a run's own, so that no other run on the machine can interfere with it.

The tools that bring nodes up and watch them (``experiment``, and through it ``paper``,
``replay --what-if``, the benchmarks) run them on a *private domain*: a ``ROS_DOMAIN_ID`` that
no other process of this machine holds, with discovery limited to the machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``). Another ``sim`` on the user's domain, or a second
experiment, then never reaches the run's topics, its ``/clock``, ``/diagnostics`` or
``/parameter_events``, and the run's logs keep their plain topic names (``/state``).

The IDs come from :data:`PRIVATE_DOMAINS` (215-232: above the Linux ephemeral ports, which the
DDS ports of domains 102-214 fall into, and apart from the low IDs labs and the test suite use).
A domain is held by binding an abstract Unix socket named after it: the name is freed when the
process ends, however it ends, and it lives in the network namespace, which is where DDS over
localhost could meet another run. To watch a private run, join it:
``ROS_DOMAIN_ID=<id> ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ros2 topic echo /state``.
"""

import os
import socket

#: Domain IDs handed out to private runs.
PRIVATE_DOMAINS = range(215, 233)
_LOCK_NAME = 'gradnmpc_ros-domain-{}'


class NoFreeDomain(RuntimeError):
    """Every private domain is held by another run of this machine."""


class PrivateDomain:
    """
    A private ROS domain, held until :meth:`release` (or the process ends).

    Attributes
    ----------
    domain_id : int
        The ID held.
    environ : dict
        The variables that put a process on it (``ROS_DOMAIN_ID``,
        ``ROS_AUTOMATIC_DISCOVERY_RANGE``; ``ROS_STATIC_PEERS`` emptied).

    """

    def __init__(self, domain_id, lock):
        self.domain_id = domain_id
        self._lock = lock
        self.environ = {'ROS_DOMAIN_ID': str(domain_id),
                        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': ''}

    def describe(self):
        """Return the line a tool prints: where it runs and how to join."""
        return (f'ROS_DOMAIN_ID {self.domain_id} (private, localhost; to watch: '
                f'ROS_DOMAIN_ID={self.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST '
                f'ros2 topic echo /state)')

    def apply(self, env=None):
        """Set the variables in ``env`` (default ``os.environ``); return ``env``."""
        env = os.environ if env is None else env
        env.update(self.environ)
        return env

    def release(self):
        """Give the domain back (idempotent)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self):
        """Return the held domain."""
        return self

    def __exit__(self, *exc):
        """Release the domain."""
        self.release()


def hold(domain_id):
    """Return the socket that holds ``domain_id``, or None if another process holds it."""
    lock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        lock.bind('\0' + _LOCK_NAME.format(domain_id))
    except OSError:
        lock.close()
        return None
    return lock


def private_domain(start=None):
    """
    Hold a free private domain and return it as a :class:`PrivateDomain`.

    The search starts at an ID derived from the process id (``start`` overrides it), so that
    runs started together seldom try the same one first.

    Raises
    ------
    NoFreeDomain
        If every ID of :data:`PRIVATE_DOMAINS` is held.

    """
    count = len(PRIVATE_DOMAINS)
    first = os.getpid() % count if start is None else int(start) % count
    for offset in range(count):
        domain_id = PRIVATE_DOMAINS[(first + offset) % count]
        lock = hold(domain_id)
        if lock is not None:
            return PrivateDomain(domain_id, lock)
    raise NoFreeDomain(f'every private ROS domain ({PRIVATE_DOMAINS.start}-'
                       f'{PRIVATE_DOMAINS.stop - 1}) is held by another run on this machine; '
                       'wait for one to end')
