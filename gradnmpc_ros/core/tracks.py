"""
References as data: the ``reference:`` section of a config, and the shapes it can name.

A config's ``reference`` section has the form of a ROS parameter section (``ros__parameters``
with scalars and flat lists, so the ROS parameter parser accepts the file and no node reads it),
parsed here without ROS by :func:`reference_from_config`. ``kind`` says what follows:

``path`` (unicycle)
    ``poses``: flat x, y pairs; ``speed`` [m/s]; optional ``accel`` [m/s^2] (0: none),
    ``bound_fraction``, ``corner_angle`` [rad], ``resolution`` [m], ``laps`` (a closed path
    driven that many times). Timed along its arc length by
    :func:`~gradnmpc_ros.core.reference.path_reference`.
``lemniscate`` (unicycle)
    A figure-8 path, Gerono's lemniscate x = (w/2) sin s, y = h sin s cos s for s in
    [0, 2 pi], from ``width`` and ``height`` [m] with ``points`` samples; then as ``path``.
``states`` (any model)
    ``times`` [s] and ``states`` (flat, n per time), optional ``inputs`` (flat, m per time).
``sinusoid`` (any model)
    x_i(t) = offset_i + rate_i t + amplitude_i sin(2 pi frequency t + phase_i), sampled every
    ``ts`` for ``duration`` [s] (``offset``, ``rate``, ``amplitude``, ``phase``: n each).

``states`` and ``sinusoid`` accept ``feedforward: model``: the inputs are then the least-squares
solution of g(x_i) u_i = (x_{i+1} - x_i) / (t_{i+1} - t_i) on the model's continuous-time
g(x) of eq. (1) (:func:`model_inputs`).

How well a run tracked is measured the same way by ``experiment`` and
``benchmarks/tracking.py``: :func:`tracking_error` (the position for the unicycle, the whole
state otherwise) after :func:`first_lap_end` (the first lap, period or segment, while the
robot catches the reference from its start).
"""

import math

import numpy as np

from .reference import path_reference, Reference, wrap_angles

__all__ = ['first_lap_end', 'KINDS', 'lemniscate', 'model_inputs', 'path_poses',
           'reference_from_config', 'tracking_error']

KINDS = ('path', 'lemniscate', 'states', 'sinusoid')

_KEYS = {
    'path': {'poses', 'speed', 'accel', 'bound_fraction', 'corner_angle', 'resolution', 'laps'},
    'lemniscate': {'width', 'height', 'points', 'speed', 'accel', 'bound_fraction',
                   'corner_angle', 'resolution', 'laps'},
    'states': {'times', 'states', 'inputs', 'feedforward'},
    'sinusoid': {'duration', 'offset', 'rate', 'amplitude', 'frequency', 'phase',
                 'feedforward'},
}


def lemniscate(width, height, points):
    """
    Return Gerono's lemniscate, a figure-8 of ``width`` x ``height``, as (points, 2) positions.

    x = (w / 2) sin s, y = h sin s cos s = (h / 2) sin 2s, s from 0 to 2 pi: it starts at the
    centre heading atan2(2 h, w) and closes there.
    """
    s = np.linspace(0.0, 2.0 * math.pi, int(points))
    return np.column_stack([0.5 * width * np.sin(s), height * np.sin(s) * np.cos(s)])


def model_inputs(model, times, states):
    """
    Return feedforward inputs (N, m) for states at times, by least squares on g(x), eq. (1).

    u_i minimises |g(x_i) u - (x_{i+1} - x_i) / (t_{i+1} - t_i)|; the last row is u_d. Angle
    states should be unwrapped (a :class:`Reference` does it). Only for models with a
    continuous-time form.
    """
    if not model.has_continuous:
        raise ValueError(f"reference refused: feedforward 'model' needs a continuous-time "
                         f"model, '{model.name}' is discrete-time")
    times, states = np.asarray(times, dtype=float), np.asarray(states, dtype=float)
    inputs = np.tile(model.equilibrium_input, (len(times), 1))
    rates = np.diff(states, axis=0) / np.diff(times)[:, None]
    for i, rate in enumerate(rates):
        g = model.continuous_jacobians(states[i], model.equilibrium_input)[1]
        inputs[i] = np.linalg.lstsq(g, rate, rcond=None)[0]
    return inputs


def reference_from_config(model, section, u_max=None, ts=None):
    """
    Build the :class:`~gradnmpc_ros.core.reference.Reference` a config's section describes.

    Parameters
    ----------
    model : Model
        The controller's model.
    section : dict
        The ``reference`` section, with or without its ``ros__parameters`` level.
    u_max : None or array_like
        The controller's input bounds (paths are slowed to stay within them).
    ts : None or float
        Sampling period of a ``sinusoid`` (the model's ts when None).

    Returns
    -------
    Reference

    Raises
    ------
    ValueError
        One line: an unknown kind or key, a missing key, or a reference the core refuses.

    """
    if not isinstance(section, dict):
        raise ValueError('reference section must be a mapping')
    section = section.get('ros__parameters', section)
    kind = section.get('kind')
    if kind not in KINDS:
        raise ValueError(f"reference kind must be one of {', '.join(KINDS)} (got {kind!r})")
    unknown = sorted(set(section) - _KEYS[kind] - {'kind'})
    if unknown:
        raise ValueError(f'reference ({kind}): unknown keys {unknown} (known: '
                         f'{sorted(_KEYS[kind])})')
    n, m = model.state_dim, model.input_dim
    if kind in ('path', 'lemniscate'):
        poses = path_poses(section)
        accel = section.get('accel', 0.0)
        return path_reference(model, poses, _get(section, 'speed'), u_max=u_max,
                              bound_fraction=section.get('bound_fraction', 0.8),
                              corner_angle=section.get('corner_angle', 0.5),
                              resolution=section.get('resolution', 0.01),
                              accel=accel if accel else None)
    if kind == 'states':
        times = np.asarray(_get(section, 'times'), dtype=float)
        states = _rows(section, 'states', n)
        inputs = _rows(section, 'inputs', m) if section.get('inputs') else None
    else:
        step = model.ts if ts is None else float(ts)
        times = np.arange(0.0, float(_get(section, 'duration')) + 0.5 * step, step)
        phase = 2.0 * math.pi * float(_get(section, 'frequency')) * times[:, None]
        states = (_vector(section, 'offset', n) + _vector(section, 'rate', n) * times[:, None]
                  + _vector(section, 'amplitude', n)
                  * np.sin(phase + _vector(section, 'phase', n)))
        inputs = None
    feedforward = section.get('feedforward', 'none')
    if feedforward not in ('none', 'model'):
        raise ValueError(f"reference ({kind}): feedforward must be 'none' or 'model' "
                         f'(got {feedforward!r})')
    if feedforward == 'model':
        if inputs is not None:
            raise ValueError(f"reference ({kind}): give inputs or feedforward 'model', not both")
        unwrapped = Reference(model, times, states)  # checked and unwrapped first
        inputs = model_inputs(model, unwrapped.times, unwrapped.states)
    return Reference(model, times, states, inputs)


def path_poses(section):
    """
    Return the (x, y) poses of a ``path`` or ``lemniscate`` section, its ``laps`` in a row.

    Raises ValueError (one line) for missing keys, poses not in pairs, laps < 1.
    """
    section = section.get('ros__parameters', section)
    if section['kind'] == 'path':
        poses = _rows(section, 'poses', 2)
    else:
        poses = lemniscate(_get(section, 'width'), _get(section, 'height'),
                           section.get('points', 2001))
    laps = int(section.get('laps', 1))
    if laps < 1:
        raise ValueError(f"reference ({section['kind']}): laps must be >= 1 (got {laps})")
    return np.vstack([poses] + [poses[1:]] * (laps - 1))


def first_lap_end(reference, section):
    """
    Return the time from which a run's tracking error counts: after the first lap or segment.

    A path of several ``laps``: from ``end_time / laps`` (the second lap on); a ``sinusoid``:
    after its first period (1 / ``frequency``); otherwise (one lap, a ``states`` reference)
    from the reference's second time (after its first segment).
    """
    section = section.get('ros__parameters', section)
    if section['kind'] in ('path', 'lemniscate') and int(section.get('laps', 1)) > 1:
        return reference.start_time + (reference.end_time - reference.start_time) / \
            int(section['laps'])
    if section['kind'] == 'sinusoid':
        return reference.start_time + 1.0 / float(section['frequency'])
    return float(reference.times[min(1, len(reference) - 1)])


def tracking_error(model, states, targets):
    """
    Return |x - r| per row of ``states`` and ``targets`` (..., n).

    The position (x, y) for the unicycle (its heading follows from the path), the whole state
    otherwise, angles modulo 2 pi (``Model.angular_states``).
    """
    difference = wrap_angles(np.asarray(states, dtype=float) - targets, model.angular_states)
    if model.name == 'unicycle':
        difference = difference[..., :2]
    return np.linalg.norm(difference, axis=-1)


def _get(section, key):
    if key not in section:
        raise ValueError(f"reference ({section['kind']}): missing key '{key}'")
    return section[key]


def _rows(section, key, width):
    """Return a flat list of numbers as rows of ``width``."""
    values = np.asarray(_get(section, key), dtype=float).ravel()
    if values.size == 0 or values.size % width:
        raise ValueError(f"reference ({section['kind']}): {key} must hold {width} numbers per "
                         f'row (got {values.size} numbers)')
    return values.reshape(-1, width)


def _vector(section, key, size):
    values = np.asarray(section.get(key, [0.0] * size), dtype=float).ravel()
    if values.size != size:
        raise ValueError(f"reference ({section['kind']}): {key} must have {size} values "
                         f'(got {values.size})')
    return values
