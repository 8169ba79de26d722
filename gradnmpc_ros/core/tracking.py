"""
The reference a running controller follows: when it started, where the ticks are on it.

The controller node takes references from messages (:mod:`gradnmpc_ros.ros.reference_input`);
this is the part without ROS. A :class:`Tracking` holds the active
:class:`~gradnmpc_ros.core.reference.Reference` and its time zero on the clock of the ticks
(the state stamps: the node clock, simulated time under ``use_sim_time`` or in lockstep), turns
each tick's time into t_k on the reference's own clock (the ``t`` of
``GradientNMPC.step(x, pending, t)``, which plans against r(t_k + (d + M) ts)), and says how far
along it the robot is ("tracking 412 of 1200 points, error 0.012"; "reached end").

Time zero is a given start (a message's header stamp), or else the time of the first tick after
the reference was set. Timer ticks take t_k = tau_k - t_0 from the tick's state time tau_k. Ticks
that answer states (lockstep) count: t_k = t_1 + j ts, j ticks after the first at t_1, so a
lockstep run plans at the very times the offline ``closed_loop`` does (t_0 + k ts, bit for bit);
the count restarts from tau_k - t_0 when it has drifted from it by more than half a period (a
state that was not answered).
"""

import math

__all__ = ['Tracking']


class Tracking:
    """
    The active reference of a controller and its clock.

    Parameters
    ----------
    ts : float
        The tick period [s].
    counted : bool
        Count the ticks (lockstep: each tick is one period of the plant) rather than take each
        tick's time.

    """

    def __init__(self, ts, counted=False):
        self.ts = float(ts)
        self.counted = bool(counted)
        self.source = ''
        self._restart(None, None)

    def _restart(self, reference, start):
        """Take ``reference`` (None: none) from time zero ``start``, with no tick on it yet."""
        self.reference = reference
        self.start = start                # t_0 on the tick clock [s]; None: the first tick's
        self.error = None                 # |x - r(t_k)| of the last tick (angles wrapped)
        self.time = None                  # t_k of the last tick on the reference's clock [s]
        self.ended = False                # the last tick was at or past the reference's end
        self._count = None                # (t_1, j): the counted clock

    @property
    def active(self):
        """Return whether a reference is being followed."""
        return self.reference is not None

    def follow(self, reference, source, start=None):
        """
        Replace the reference at once; ``start`` [s] is its time zero (None: the next tick).

        Returns the line to say.
        """
        self.source = source
        self._restart(reference, start)
        first, last = reference.start_time, reference.end_time
        when = 'from the next tick' if start is None else f'from t = {start:.9g} s'
        return (f'{source}: tracking {len(reference)} points over {last - first:.6g} s '
                f'({first:.6g} .. {last:.6g} s) {when}')

    def cancel(self):
        """Stop following; return whether a reference was followed."""
        was = self.active
        self._restart(None, None)
        return was

    def tick_time(self, tau):
        """
        Return t_k for a tick whose state is of time ``tau`` [s], or None when not tracking.

        The first tick after :meth:`follow` without a start takes ``tau`` as time zero.
        """
        if self.reference is None:
            return None
        tau = float(tau)
        if self.start is None:
            self.start = tau
        elapsed = tau - self.start
        if self.counted:
            if self._count is not None:
                origin, ticks = self._count
                counted = origin + ticks * self.ts
                if abs(counted - elapsed) <= 0.5 * self.ts:
                    self._count = (origin, ticks + 1)
                    return counted
            self._count = (elapsed, 1)
        return elapsed

    def ticked(self, t, error):
        """
        Note the tick at t_k = ``t`` and its tracking error; return a line to say, or None.

        The line is said once, when the reference reaches its end (its last point is the goal
        from then on).
        """
        self.time, self.error = float(t), float(error)
        ended = t >= self.reference.end_time
        newly = ended and not self.ended
        self.ended = ended
        if not newly:
            return None
        goal = [round(float(v), 6) for v in self.reference.goal]
        return (f'{self.source}: reached the end of the reference ({len(self.reference)} '
                f'points); holding its last point {goal}')

    def progress(self):
        """Return the /diagnostics text of the tracking, or None when not tracking."""
        if self.reference is None:
            return None
        count = len(self.reference)
        if self.time is None:
            return f'tracking {count} points: waiting for the first tick'
        error = '' if self.error is None or not math.isfinite(self.error) else \
            f', error {self.error:.3g}'
        if self.ended:
            return f'reached end of the {count} points{error}'
        return f'tracking {self.reference.index(self.time)} of {count} points{error}'
