"""
What to track: a reference r(t) of states (and optionally feedforward inputs) sampled at the ticks.

The paper stabilizes one state x_d; Algorithm 1 extends to tracking by replacing x_d in the
predicted state error (6) with the reference at the end of the horizon,
e_{k,M} = phi_M(x_k, u_{k,M}) - r(t_k + M ts) (see :class:`~gradnmpc_ros.core.nmpc.GradientNMPC`).

A :class:`Reference` is built from states at known times (linear interpolation between them,
angles unwrapped first so that a heading passing pi does not swing the wrong way round), or for
the unicycle from a geometric path by :func:`path_reference`: the path is time-parameterised along
its arc length at a speed, the heading is the path's direction, and the speed is lowered where the
curvature would ask more turning rate than the bound on omega allows; at a corner the reference
stops and turns in place. Before its first time a reference is its first point; after its last
time it is its last point, the goal where the robot parks.
"""

import math

import numpy as np

__all__ = ['MAX_REFERENCE_POINTS', 'REFERENCE_LIMIT', 'Reference', 'path_reference',
           'wrap_angles']

#: Most points a reference may have (a longer one is refused: it is a mistake or an attack).
MAX_REFERENCE_POINTS = 100_000
#: Largest |value| of a reference's times, states and inputs.
REFERENCE_LIMIT = 1e9

TWO_PI = 2.0 * math.pi


def wrap_angles(error, angular):
    """
    Return ``error`` with its angular components brought into [-pi, pi] by multiples of 2 pi.

    Parameters
    ----------
    error : ndarray, shape (..., n)
        State differences.
    angular : tuple of int
        Indices of the angle states (``Model.angular_states``).

    Returns
    -------
    ndarray, shape (..., n)
        A copy; a component already within [-pi, pi] is unchanged bit for bit (it is shifted
        by round(e / 2 pi) 2 pi = 0).

    """
    error = np.array(error, dtype=float)
    for i in angular:
        error[..., i] -= TWO_PI * np.round(error[..., i] / TWO_PI)
    return error


class Reference:
    """
    A reference r(t): states at known times, linearly interpolated; optionally feedforward inputs.

    Parameters
    ----------
    model : Model
        The model whose states (and inputs) the reference gives; its ``angular_states`` are
        unwrapped along the reference (np.unwrap) before interpolation.
    times : array_like, shape (N,)
        Strictly increasing times [s], finite, N from 1 to MAX_REFERENCE_POINTS. One point is a
        goal held from its time on.
    states : array_like, shape (N, n)
        r(times[i]); finite, within +-REFERENCE_LIMIT and in the model's domain.
    inputs : None or array_like, shape (N, m)
        Feedforward: ``inputs[i]`` is the input that drives the model from ``states[i]`` towards
        ``states[i + 1]``, held from ``times[i]`` to ``times[i + 1]`` (zero-order hold, as the
        discrete model (3) applies its input); the last row is not used (after the end, u_d).

    Raises
    ------
    ValueError
        One line naming what is wrong: shapes, NaN or infinite values, values beyond
        REFERENCE_LIMIT, times that do not increase, too many points, a state outside the
        model's domain.

    """

    def __init__(self, model, times, states, inputs=None):
        n, m = model.state_dim, model.input_dim
        times = _array('times', times, 1)
        count = len(times)
        if count == 0:
            raise ValueError('reference refused: it has no points')
        if count > MAX_REFERENCE_POINTS:
            raise ValueError(f'reference refused: {count} points, at most '
                             f'{MAX_REFERENCE_POINTS} are accepted')
        states = _array('states', states, 2)
        if states.shape != (count, n):
            raise ValueError(f'reference refused: states have shape {states.shape}, expected '
                             f"({count}, {n}) for {count} times and model '{model.name}' "
                             f"({', '.join(model.state_labels)})")
        if inputs is not None:
            inputs = _array('inputs', inputs, 2)
            if inputs.shape != (count, m):
                raise ValueError(f'reference refused: inputs have shape {inputs.shape}, expected '
                                 f"({count}, {m}) for {count} times and model '{model.name}' "
                                 f"({', '.join(model.input_labels)})")
        steps = np.diff(times)
        if np.any(steps <= 0.0):
            i = int(np.flatnonzero(steps <= 0.0)[0])
            raise ValueError(f'reference refused: times must increase, but times[{i + 1}] = '
                             f'{times[i + 1]:g} follows times[{i}] = {times[i]:g}')
        outside = [i for i in range(count) if not model.in_domain(states[i])]
        if outside:
            raise ValueError(f'reference refused: states[{outside[0]}] = '
                             f'{states[outside[0]].tolist()} is outside the domain of model '
                             f"'{model.name}'")
        self.angular = tuple(getattr(model, 'angular_states', ()))
        for i in self.angular:
            states[:, i] = np.unwrap(states[:, i])
        self.model_name = model.name
        self.state_dim, self.input_dim = n, m
        self.times, self.states, self.inputs = times, states, inputs
        for array in (times, states, inputs):
            if array is not None:
                array.setflags(write=False)

    def __len__(self):
        """Return N, the number of points."""
        return len(self.times)

    @property
    def start_time(self):
        """Return the first time [s]."""
        return float(self.times[0])

    @property
    def end_time(self):
        """Return the last time [s]; from it on the reference is its last point."""
        return float(self.times[-1])

    @property
    def goal(self):
        """Return the last point, where the reference ends (shape (n,))."""
        return self.states[-1].copy()

    def state(self, t):
        """
        Return r(t), shape (n,): linear interpolation, the first point before, the last after.

        Between two equal points the result is that point bit for bit (a + w (b - a) with
        b - a = 0), so a constant reference is the set-point x_d exactly.
        """
        times, states = self.times, self.states
        if t <= times[0]:
            return states[0].copy()
        if t >= times[-1]:
            return states[-1].copy()
        i = int(np.searchsorted(times, t, side='right')) - 1
        weight = (t - times[i]) / (times[i + 1] - times[i])
        return states[i] + weight * (states[i + 1] - states[i])

    def feedforward(self, t):
        """
        Return the feedforward input at ``t`` (shape (m,)), or None where there is none.

        None when the reference has no inputs, and from ``end_time`` on (the controller then
        uses u_d, the input that holds the goal, eq. (4)). Before the start: the first input.
        """
        if self.inputs is None or t >= self.times[-1]:
            return None
        i = max(int(np.searchsorted(self.times, t, side='right')) - 1, 0)
        return self.inputs[i].copy()

    def horizon_targets(self, now, delay, horizon, ts, u_d):
        """
        Return what a tick at t_k = ``now`` with d = ``delay`` pending inputs aims at.

        r(t_k + (d + M) ts) (the predicted error's target, eq. (6)), r(t_k), the feedforward
        input at t_k + (d + M) ts (None where there is none) and the inputs at
        t_k + (d + j) ts, j = 0 .. M - 1, with ``u_d`` where there is none (None without
        inputs): the base of the initial sequence.
        """
        end = now + (delay + horizon) * ts
        base = None
        if self.inputs is not None:
            rows = [self.feedforward(now + (delay + j) * ts) for j in range(horizon)]
            base = np.array([u_d if row is None else row for row in rows])
        return self.state(end), self.state(now), self.feedforward(end), base

    def index(self, t):
        """Return how many points lie at or before ``t`` (the progress along the reference)."""
        return int(np.searchsorted(self.times, t, side='right'))

    def check_model(self, model):
        """Raise ValueError unless this reference fits ``model``'s state and input sizes."""
        if (self.state_dim, self.input_dim) != (model.state_dim, model.input_dim):
            raise ValueError(f"reference refused: it was built for model '{self.model_name}' "
                             f'(n={self.state_dim}, m={self.input_dim}), the controller has '
                             f"'{model.name}' (n={model.state_dim}, m={model.input_dim})")

    def __repr__(self):
        """Size and time span."""
        return (f'<Reference {self.model_name!r} {len(self)} points, t = {self.start_time:g} .. '
                f'{self.end_time:g} s{", with inputs" if self.inputs is not None else ""}>')


def advance_clock(clock, t, ts):
    """
    Return (t_k, the clock for the next tick) of the reference clock ``clock`` = (t_0, j).

    t_k = t_0 + j ts after j ticks without a time since t_0 (the reference's start, or the
    last ``t`` given), counted so that it does not drift; a given ``t`` restarts it there.
    """
    if t is not None:
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f'reference time t must be finite (got {t})')
        clock = (t, 0)
    origin, ticks = clock
    return origin + ticks * ts, (origin, ticks + 1)


def path_reference(model, poses, speed, u_max=None, bound_fraction=0.8, corner_angle=0.5,
                   resolution=0.01, accel=None, start_time=0.0):
    """
    Time-parameterise a geometric path of poses for the unicycle along its arc length.

    The path is the polyline through ``poses`` (x, y), resampled to pieces of at most
    ``resolution``. The heading is the path's direction: at a vertex where the direction turns
    by at most ``corner_angle`` it is the mean of the two directions (a smooth curve), at a
    sharper vertex (a corner) the reference stops and turns in place. Each piece of length ds
    turning by dtheta takes dt = max(ds / v_cap, |dtheta| / omega_cap), with
    v_cap = min(speed, bound_fraction v_max) and omega_cap = bound_fraction omega_max
    (without a bound on omega, v_cap / resolution: a turn of 1 rad takes one piece's drive),
    so the feedforward (ds / dt, dtheta / dt) stays within ``bound_fraction`` of ``u_max`` and the
    speed drops to omega_cap / curvature where the curvature demands it. With ``accel`` the
    speed also changes by at most ``accel`` [m/s^2] (a forward and a backward pass over the
    pieces), starting and ending at rest. A third column of ``poses`` (yaw) is used only at the
    last pose: the reference ends by turning in place to it.

    Parameters
    ----------
    model : Model
        A unicycle (states x, y, theta; inputs v, omega).
    poses : array_like, shape (N, 2) or (N, 3)
        The path's points (x, y[, yaw]) in metres (and radians), N >= 1; consecutive equal
        points are dropped. One pose is a goal.
    speed : float
        Cruise speed [m/s], > 0.
    u_max : None or array_like, shape (2,)
        The controller's bounds (v_max, omega_max); None or inf leaves a channel free.
    bound_fraction : float
        Share of u_max the feedforward may use (0 < f <= 1), leaving the rest for correction.
    corner_angle : float
        Turn [rad] between two pieces above which a vertex is a corner.
    resolution : float
        Longest piece [m] after resampling.
    accel : None or float
        Largest change of speed [m/s^2]; None for none (the speed jumps).
    start_time : float
        Time of the first point [s].

    Returns
    -------
    Reference
        With feedforward inputs (v, omega).

    """
    if tuple(model.state_labels[:3]) != ('x', 'y', 'theta') or model.input_dim != 2:
        raise ValueError('path_reference is for the unicycle (x, y, theta; v, omega), not '
                         f"model '{model.name}'")
    poses = _array('poses', poses, 2)
    if poses.shape[1:] not in ((2,), (3,)) or len(poses) == 0:
        raise ValueError(f'path refused: poses have shape {poses.shape}, expected (N, 2) or '
                         '(N, 3), N >= 1')
    if len(poses) > MAX_REFERENCE_POINTS:
        raise ValueError(f'path refused: {len(poses)} poses, at most {MAX_REFERENCE_POINTS} '
                         'are accepted')
    speed = _positive('speed', speed)
    fraction = _positive('bound_fraction', bound_fraction)
    if fraction > 1.0:
        raise ValueError(f'path refused: bound_fraction must be in (0, 1] (got {fraction:g})')
    corner_angle = _positive('corner_angle', corner_angle)
    resolution = _positive('resolution', resolution)
    accel = math.inf if accel is None else _positive('accel', accel)
    start_time = float(start_time)
    bounds = np.full(2, math.inf) if u_max is None or np.size(u_max) == 0 else \
        np.broadcast_to(np.asarray(u_max, dtype=float), (2,))
    v_cap = min(speed, fraction * bounds[0])
    omega_cap = fraction * bounds[1]
    if not math.isfinite(omega_cap):  # no bound on omega: corners turn as fast as it drives
        omega_cap = v_cap / resolution
    points = _resampled(poses[:, :2], resolution)
    if len(points) == 1:  # a goal: the pose with its yaw (0 without one)
        yaw = poses[-1, 2] if poses.shape[1] == 3 else 0.0
        return Reference(model, [start_time], [[points[0, 0], points[0, 1], yaw]])
    headings = _vertex_headings(points, corner_angle)
    final_yaw = poses[-1, 2] if poses.shape[1] == 3 else None
    xy, theta = [], []
    for point, (arrive, depart) in zip(points, headings):
        xy.append(point)
        theta.append(arrive)
        if depart != arrive:  # a corner: turn in place
            xy.append(point)
            theta.append(depart)
    theta = np.unwrap(np.array(theta))
    xy = np.array(xy)
    if final_yaw is not None:
        end = theta[-1] + math.remainder(final_yaw - theta[-1], TWO_PI)
        if end != theta[-1]:
            xy = np.vstack([xy, xy[-1]])
            theta = np.append(theta, end)
    lengths = np.hypot(*np.diff(xy, axis=0).T)
    turns = np.diff(theta)
    durations = _durations(lengths, turns, v_cap, omega_cap, accel)
    times = start_time + np.concatenate([[0.0], np.cumsum(durations)])
    states = np.column_stack([xy, theta])
    inputs = np.zeros((len(times), 2))
    if len(durations):
        inputs[:-1, 0] = lengths / durations
        inputs[:-1, 1] = turns / durations
    return Reference(model, times, states, inputs)


def _resampled(points, resolution):
    """Return the polyline through ``points`` without repeats, pieces cut to <= resolution."""
    keep = np.concatenate([[True], np.any(np.diff(points, axis=0) != 0.0, axis=1)])
    points = points[keep]
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:]):
        pieces = max(1, math.ceil(math.hypot(*(b - a)) / resolution))
        out.append(a + (b - a) * (np.arange(1, pieces + 1) / pieces)[:, None])
    return np.vstack(out)


def _vertex_headings(points, corner_angle):
    """(arrival, departure) heading at each point: equal on a smooth curve, apart at a corner."""
    delta = np.diff(points, axis=0)
    directions = np.unwrap(np.arctan2(delta[:, 1], delta[:, 0]))
    headings = [(directions[0], directions[0])]
    for before, after in zip(directions[:-1], directions[1:]):
        if abs(after - before) > corner_angle:
            headings.append((before, after))
        else:
            mean = 0.5 * (before + after)
            headings.append((mean, mean))
    headings.append((directions[-1], directions[-1]))
    return headings


def _durations(lengths, turns, v_cap, omega_cap, accel):
    """
    Time of each piece: the slower of driving at the capped speed and turning at omega_cap.

    The speed of a piece is min(v_cap, omega_cap ds / |dtheta|); with a finite ``accel`` the
    speeds at the vertices are limited by v^2 <= v_prev^2 + 2 accel ds both ways from rest,
    and a piece between vertex speeds w0 and w1 takes 2 ds / (w0 + w1).
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        caps = np.where(np.abs(turns) > 0.0, omega_cap * lengths / np.abs(turns), math.inf)
    caps = np.minimum(caps, v_cap)
    turning = np.where(np.abs(turns) > 0.0, np.abs(turns) / omega_cap, 0.0)
    if not math.isfinite(accel):
        with np.errstate(divide='ignore', invalid='ignore'):
            driving = np.where(lengths > 0.0, lengths / caps, 0.0)
        return np.maximum(driving, turning)
    vertex = np.empty(len(lengths) + 1)
    vertex[0] = vertex[-1] = 0.0
    vertex[1:-1] = np.minimum(caps[:-1], caps[1:])
    for i in range(len(lengths)):
        vertex[i + 1] = min(vertex[i + 1], math.sqrt(vertex[i] ** 2 + 2.0 * accel * lengths[i]))
    for i in range(len(lengths) - 1, -1, -1):
        vertex[i] = min(vertex[i], math.sqrt(vertex[i + 1] ** 2 + 2.0 * accel * lengths[i]))
    with np.errstate(divide='ignore', invalid='ignore'):
        driving = np.where(lengths > 0.0, 2.0 * lengths / (vertex[:-1] + vertex[1:]), 0.0)
    return np.maximum(driving, turning)


def _array(name, value, ndim):
    """Return ``value`` as floats of ``ndim`` dimensions, finite, within REFERENCE_LIMIT."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'reference refused: {name} are not numbers') from None
    if array.ndim != ndim:
        raise ValueError(f'reference refused: {name} must have {ndim} dimension'
                         f"{'s' if ndim > 1 else ''} (got shape {array.shape})")
    if not np.all(np.isfinite(array)):
        raise ValueError(f'reference refused: {name} contain NaN or infinite values')
    if np.any(np.abs(array) > REFERENCE_LIMIT):
        raise ValueError(f'reference refused: {name} have values beyond '
                         f'+-{REFERENCE_LIMIT:g}')
    return array


def _positive(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'path refused: {name} must be a number (got {value!r})') from None
    if not value > 0.0:
        raise ValueError(f'path refused: {name} must be positive (got {value:g})')
    return value
