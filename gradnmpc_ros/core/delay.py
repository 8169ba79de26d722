"""
Actuation delay: which commands already sent act on the plant before the next one does.

A sampled plant steps at t_j + i ts (i = 1, 2, ...) after the state x_j it measured at t_j, each
step with the latest command that has reached it. A controller that ticks on its own timer reads
x_j some time after t_j, and its command reaches the plant only after the compute and transport
time (plus any actuator latency), so the first plant steps after x_j still run on commands sent
earlier. :meth:`CommandHistory.pending` lists those inputs, in order; the controller applies them
to x_j through the model (``GradientNMPC.step(x, pending)``) and plans from the state its own
command will act on, the way an MPC with actuation latency does. :class:`DelayWindow` is the
controller's use of it: when the plant measured the state, when the command goes out, how long
it takes to act.

No ROS here: times are seconds on whatever clock the caller uses for both stamps and sends.
"""

import bisect

import numpy as np

__all__ = ['CommandHistory', 'DelayWindow']


class CommandHistory:
    """
    The commands sent lately, with their send times.

    Parameters
    ----------
    hold : array_like, shape (m,)
        The input in effect before the first recorded command (u_d).
    max_steps : int
        At most this many pending inputs are returned (a state older than max_steps ts is the
        watchdog's business, not a delay to bridge).
    keep : float
        Commands older than this many seconds before the newest are forgotten.

    """

    def __init__(self, hold, max_steps=50, keep=2.0):
        self._hold = np.array(hold, dtype=float)
        self.max_steps = int(max_steps)
        self.keep = float(keep)
        self.clear()

    def clear(self):
        """Forget every command: the plant is taken to hold u_d."""
        self._times = []
        self._inputs = []
        self._before = self._hold.copy()

    def record(self, time, u):
        """Note that ``u`` was sent at ``time`` [s]; times must not decrease."""
        time = float(time)
        if self._times and time < self._times[-1]:
            self.clear()  # the clock jumped back (a restarted simulated time): start over
        self._times.append(time)
        self._inputs.append(np.array(u, dtype=float))
        cut = bisect.bisect_left(self._times, time - self.keep)
        if cut:
            self._before = self._inputs[cut - 1]
            del self._times[:cut], self._inputs[:cut]

    def applied_at(self, step_time, latency):
        """Return the input the plant uses at ``step_time``: the latest that arrived before."""
        index = bisect.bisect_left(self._times, step_time - latency)
        return self._inputs[index - 1] if index else self._before

    def pending(self, state_time, now, ts, latency=0.0):
        """
        List the inputs applied after the state of ``state_time``, before a command sent ``now``.

        Parameters
        ----------
        state_time : float
            When the plant measured the state (its stamp) [s].
        now : float
            When the next command is sent [s].
        ts : float
            The plant's sampling period [s].
        latency : float
            From sending a command to the plant using it [s] (transport, actuator).

        Returns
        -------
        ndarray, shape (d, m)
            One input per plant step t_j + i ts <= now + latency, i = 1 .. d, each the latest
            command that reached the plant before that step (d <= max_steps; 0 rows when the
            command is in time for the next step).

        """
        arrival = now + latency
        steps = int(np.floor((arrival - state_time) / ts + 1e-9))
        steps = min(max(steps, 0), self.max_steps)
        rows = [self.applied_at(state_time + i * ts, latency) for i in range(1, steps + 1)]
        return np.array(rows, dtype=float).reshape(steps, self._hold.size)


class DelayWindow:
    """
    The actuation delay of a timer tick: the commands that act on the plant before this one.

    Parameters
    ----------
    u_d : array_like, shape (m,)
        The input in effect before the first command.
    ts : float
        The sampling period [s].
    simulated : callable
        ``simulated() -> bool``: whether the node clock is simulated time.
    lockstep : bool
        Ticks answer states (``tick_on_state``): a state tick plans from the state it answers.
    compensation : bool
        ``delay_compensation``: plan from the state the command will act on.
    actuation_delay : float
        From sending a command to the plant using it [s], beyond the tick's own time.

    """

    def __init__(self, u_d, ts, simulated, lockstep=False, compensation=False,
                 actuation_delay=0.0):
        self.history = CommandHistory(u_d)
        self.ts = float(ts)
        self.lockstep = bool(lockstep)
        self.compensation = bool(compensation)
        self.actuation_delay = float(actuation_delay)
        self.measured_at = None           # when the plant measured the latest state [s]
        self._simulated = simulated

    def measured(self, stamp_ns, now):
        """
        Keep when the plant measured the state taken ``now`` [s], stamped ``stamp_ns`` [ns].

        The stamp is taken when it is plausible on the node clock (not ahead of now, not older
        than a second; on simulated time up to a tick ahead, as when the simulator's /clock for
        it is still on its way); otherwise the receipt time stands in for it.
        """
        measured = stamp_ns * 1e-9
        ahead = 1e-3 + (self.ts if self._simulated() else 0.0)
        self.measured_at = measured if now - 1.0 <= measured <= now + ahead else now

    def send_time(self, now):
        """
        Return the time of this tick's command: now, on simulated time no earlier than the state.

        A sim-time tick runs on the state's arrival, which can come before the /clock of its
        time (the simulator sends the state first): the command answers that time.
        """
        if self.measured_at is not None and self._simulated():
            return max(now, self.measured_at)
        return now

    def pending(self, sent, last_tick_time=None):
        """
        List the commands already sent that the plant applies before this tick's (at ``sent``).

        The command goes out after this tick's computation: the last tick's whole time
        (``last_tick_time`` [s], as /diagnostics counts it) stands in for it, plus
        ``actuation_delay``; on simulated time the clock waits for the plant, so wall compute
        time does not count. None when nothing is compensated.
        """
        if self.lockstep or not self.compensation or self.measured_at is None:
            return None
        simulated = self._simulated()
        compute = last_tick_time if last_tick_time is not None and not simulated else 0.0
        return self.history.pending(self.measured_at, sent, self.ts,
                                    compute + self.actuation_delay)
