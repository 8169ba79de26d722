"""
The model protocol, the registry of named models and the adapter for user models.

A model is the discrete-time system x_{k+1} = f(x_k, u_k) of Wen & Jung, eq. (3), with its
analytic Jacobians A = df/dx and B = df/du (used by the sensitivity recursion (13)-(14)).
Driftless models come from a continuous-time g(x) discretized by the finite difference (2).
"""

import importlib
import inspect

import numpy as np

__all__ = ['Model', 'ModelError', 'get_model', 'model_names', 'register_model']


class ModelError(ValueError):
    """A model that cannot be built, raised, or returned wrong shapes or non-finite values."""


def describe_error(error):
    """Return an exception as one line: its type and its message (line breaks folded)."""
    text = ' '.join(str(error).split())
    return f'{type(error).__name__}: {text}' if text else type(error).__name__


class Model:
    """
    Base class of a discrete-time model x_{k+1} = f(x_k, u_k), Wen & Jung eq. (3).

    Subclasses set ``name``, ``state_labels``, ``input_labels`` and ``ts`` and implement
    :meth:`continuous` and :meth:`continuous_jacobians` (driftless models, discretized by
    eq. (2)), or override :meth:`f` and :meth:`jacobians` directly (discrete-time models, with
    ``has_continuous = False``). Every method accepts leading batch dimensions: ``x`` of shape
    ``(..., n)`` and ``u`` of shape ``(..., m)``.
    """

    name = 'model'
    state_labels = ()
    input_labels = ()
    #: Indices of the states that are angles [rad]: a reference unwraps them, and the tracking
    #: error takes them modulo 2 pi (:mod:`~gradnmpc_ros.core.reference`).
    angular_states = ()
    has_continuous = True
    batched = True

    def __init__(self, ts=0.01):
        ts = float(ts)
        if not np.isfinite(ts) or ts <= 0.0:
            raise ModelError(f"model '{self.name}': ts must be a positive number of seconds "
                             f'(got {ts})')
        self.ts = ts

    @property
    def state_dim(self):
        """Return n, the number of states."""
        return len(self.state_labels)

    @property
    def input_dim(self):
        """Return m, the number of inputs."""
        return len(self.input_labels)

    @property
    def equilibrium_input(self):
        """Input u_d that holds the goal, eq. (4); zero for driftless systems."""
        return np.zeros(self.input_dim)

    @property
    def default_goal(self):
        """Desired state x_d when none is given: the origin."""
        return np.zeros(self.state_dim)

    def in_domain(self, x):
        """Whether state ``x`` lies in the model's valid domain (everywhere by default)."""
        return bool(np.all(np.isfinite(x)))

    def continuous(self, x, u):
        """Continuous-time right-hand side xdot = g(x) u, eq. (1)."""
        raise NotImplementedError(f"model '{self.name}' has no continuous-time form")

    def continuous_jacobians(self, x, u):
        """Jacobians of :meth:`continuous`: (d xdot/dx (..., n, n), d xdot/du (..., n, m))."""
        raise NotImplementedError(f"model '{self.name}' has no continuous-time Jacobians")

    def f(self, x, u):
        """
        Next state by the finite difference x + ts g(x) u, eq. (2).

        Parameters
        ----------
        x : array_like, shape (..., n)
            States.
        u : array_like, shape (..., m)
            Inputs.

        Returns
        -------
        ndarray, shape (..., n)

        """
        x = np.asarray(x, dtype=float)
        return x + self.ts * self.continuous(x, u)

    def jacobians(self, x, u):
        """Return A = I + ts dg/dx (..., n, n) and B = ts g(x) (..., n, m), the Jacobians of f."""
        jx, ju = self.continuous_jacobians(x, u)
        return np.eye(self.state_dim) + self.ts * jx, self.ts * ju

    def rollout(self, x0, inputs):
        """
        States x_0 .. x_M under an input sequence, the map phi of eq. (6).

        Parameters
        ----------
        x0 : ndarray, shape (..., n)
            Initial state (batch dimensions broadcast against those of ``inputs``).
        inputs : ndarray, shape (..., M, m)
            Inputs u_1 .. u_M of the sequence (5).

        Returns
        -------
        ndarray, shape (..., M + 1, n)
            The predicted states; the last row is phi_M(x0, inputs).

        """
        inputs = np.asarray(inputs, dtype=float)
        batch = inputs.shape[:-2]
        states = np.empty(batch + (inputs.shape[-2] + 1, self.state_dim))
        states[..., 0, :] = x0
        for j in range(inputs.shape[-2]):
            states[..., j + 1, :] = self.f(states[..., j, :], inputs[..., j, :])
        return states

    def check_state(self, x, what='state'):
        """Return ``x`` as floats of shape (n,), or raise ValueError saying what is wrong."""
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{what} for model '{self.name}' is not numeric: {x!r}") from None
        if arr.shape != (self.state_dim,):
            raise ValueError(
                f"{what} has shape {arr.shape}, model '{self.name}' expects "
                f"({self.state_dim},): {', '.join(self.state_labels)}")
        if not np.isfinite(arr).all():
            bad = [lab for lab, v in zip(self.state_labels, arr) if not np.isfinite(v)]
            raise ValueError(f"{what} is not finite in {', '.join(bad)}: {arr.tolist()}")
        return arr

    def check_input(self, u, what='input'):
        """Return ``u`` as floats of shape (m,), or raise ValueError saying what is wrong."""
        try:
            arr = np.asarray(u, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{what} for model '{self.name}' is not numeric: {u!r}") from None
        if arr.shape != (self.input_dim,):
            raise ValueError(
                f"{what} has shape {arr.shape}, model '{self.name}' expects "
                f"({self.input_dim},): {', '.join(self.input_labels)}")
        if not np.isfinite(arr).all():
            raise ValueError(f'{what} is not finite: {arr.tolist()}')
        return arr

    def __repr__(self):
        """Name, dimensions and sampling period."""
        return (f'<{type(self).__name__} {self.name!r} n={self.state_dim} m={self.input_dim} '
                f'ts={self.ts}>')


def central_difference_jacobians(func, x, u, name='model'):
    """
    Jacobians of ``func(x, u)`` at one point by central finite differences.

    The step for each coordinate is eps**(1/3) * max(1, |value|), the usual balance of
    truncation and rounding error for a central difference.

    Returns
    -------
    (ndarray (n, n), ndarray (n, m))

    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    base = np.cbrt(np.finfo(float).eps)

    def columns(point, shift):
        cols = []
        for i in range(point.size):
            h = base * max(1.0, abs(point[i]))
            plus, minus = point.copy(), point.copy()
            plus[i] += h
            minus[i] -= h
            cols.append((shift(plus) - shift(minus)) / (2.0 * h))
        return np.stack(cols, axis=-1)

    jac_x = columns(x, lambda p: np.asarray(func(p, u), dtype=float))
    jac_u = columns(u, lambda p: np.asarray(func(x, p), dtype=float))
    return jac_x, jac_u


class UserModel(Model):
    """
    Adapter that turns any object with ``f`` and its dimensions into a :class:`Model`.

    The object needs ``f(x, u)`` (one state, one input) and ``state_dim``/``input_dim`` (or
    ``n``/``m``). Optional: ``jacobians(x, u)`` returning (A, B), ``continuous(x, u)``, ``ts``,
    ``state_labels``, ``input_labels``, ``angular_states``, ``equilibrium_input``,
    ``default_goal``, ``in_domain(x)``. Missing Jacobians fall back to central finite
    differences. Every call is checked: wrong shapes or non-finite values, and an exception of
    any kind raised by the user's code, raise :class:`ModelError` naming the model and the method.
    """

    batched = False

    def __init__(self, spec, name):
        self.name = name
        self._spec = spec
        n = getattr(spec, 'state_dim', getattr(spec, 'n', None))
        m = getattr(spec, 'input_dim', getattr(spec, 'm', None))
        if not callable(getattr(spec, 'f', None)) or n is None or m is None:
            raise ModelError(f"model '{name}' must give f(x, u) and state_dim/input_dim "
                             f'(or n/m); got {type(spec).__name__}')
        try:
            n, m = int(n), int(m)
        except (TypeError, ValueError):
            raise ModelError(f"model '{name}': dimensions must be integers "
                             f'(got n={n!r}, m={m!r})') from None
        if n < 1 or m < 1:
            raise ModelError(f"model '{name}': dimensions must be positive (got n={n}, m={m})")
        self.state_labels = tuple(getattr(spec, 'state_labels', None)
                                  or (f'x{i + 1}' for i in range(n)))
        self.input_labels = tuple(getattr(spec, 'input_labels', None)
                                  or (f'u{i + 1}' for i in range(m)))
        if (len(self.state_labels), len(self.input_labels)) != (n, m):
            raise ModelError(f"model '{name}': {len(self.state_labels)} state labels and "
                             f'{len(self.input_labels)} input labels for n={n}, m={m}')
        angular = tuple(getattr(spec, 'angular_states', None) or ())
        if not all(isinstance(i, int) and 0 <= i < n for i in angular):
            raise ModelError(f"model '{name}': angular_states must be state indices "
                             f'0..{n - 1} (got {angular!r})')
        self.angular_states = angular
        self.has_continuous = callable(getattr(spec, 'continuous', None))
        super().__init__(getattr(spec, 'ts', 0.01))

    @property
    def equilibrium_input(self):
        """u_d of the user model (zero unless it gives one)."""
        return self._vector(getattr(self._spec, 'equilibrium_input', None),
                            self.input_dim, 'equilibrium_input')

    @property
    def default_goal(self):
        """x_d of the user model (the origin unless it gives one)."""
        return self._vector(getattr(self._spec, 'default_goal', None),
                            self.state_dim, 'default_goal')

    def _vector(self, value, size, what):
        if value is None:
            return np.zeros(size)
        return self._checked(value, (size,), what)

    def _call(self, func, what, *args):
        """Call user code; any exception it raises becomes a ModelError naming the model."""
        try:
            return func(*args)
        except ModelError:
            raise
        except Exception as error:  # user code may fail in any way
            raise ModelError(f"model '{self.name}': {what} raised {describe_error(error)}") \
                from None

    def _checked(self, value, shape, what):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as error:
            raise ModelError(f"model '{self.name}': {what} returned a non-numeric value "
                             f'({describe_error(error)})') from None
        if arr.shape != shape:
            raise ModelError(f"model '{self.name}': {what} returned shape {arr.shape}, "
                             f'expected {shape}')
        if not np.isfinite(arr).all():
            raise ModelError(f"model '{self.name}': {what} returned non-finite values "
                             f'{arr.tolist()}')
        return arr

    def _pointwise(self, func, x, u, shapes, what):
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        xs = np.broadcast_to(x, batch + x.shape[-1:]).reshape(-1, x.shape[-1])
        us = np.broadcast_to(u, batch + u.shape[-1:]).reshape(-1, u.shape[-1])
        outs = [self._call(func, what, xi, ui) for xi, ui in zip(xs, us)]
        if len(shapes) == 1:
            outs = [(o,) for o in outs]
        result = []
        for k, shape in enumerate(shapes):
            stacked = np.stack([self._checked(o[k], shape, what) for o in outs]) if outs else \
                np.empty((0,) + shape)
            result.append(stacked.reshape(batch + shape))
        return result[0] if len(shapes) == 1 else tuple(result)

    def in_domain(self, x):
        """Whether ``x`` is in the user model's domain (everywhere unless it says)."""
        check = getattr(self._spec, 'in_domain', None)
        if not callable(check):
            return super().in_domain(x)
        return bool(self._call(check, 'in_domain', np.asarray(x, dtype=float)))

    def f(self, x, u):
        """Evaluate the user's f, checked for shape (n,) and finite values."""
        n = self.state_dim
        return self._pointwise(self._spec.f, x, u, [(n,)], 'f')

    def continuous(self, x, u):
        """Evaluate the user's continuous-time right-hand side, if given."""
        if not self.has_continuous:
            return super().continuous(x, u)
        return self._pointwise(self._spec.continuous, x, u, [(self.state_dim,)], 'continuous')

    def jacobians(self, x, u):
        """Evaluate the user's Jacobians, or central differences of f where none are given."""
        n, m = self.state_dim, self.input_dim
        given = getattr(self._spec, 'jacobians', None)
        if callable(given):
            return self._pointwise(given, x, u, [(n, n), (n, m)], 'jacobians')
        return self._pointwise(
            lambda xi, ui: central_difference_jacobians(self.f, xi, ui, self.name),
            x, u, [(n, n), (n, m)], 'finite-difference jacobians')


_REGISTRY = {}


def register_model(name, factory):
    """Make ``get_model(name, **params)`` build models with ``factory(**params)``."""
    _REGISTRY[name] = factory


def model_names():
    """Names the registry knows, sorted."""
    return sorted(_REGISTRY)


def _import_factory(spec):
    module_name, _, attr = spec.partition(':')
    if not module_name or not attr:
        raise ModelError(f"model '{spec}': an import string has the form 'package.module:factory'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ModelError(f"model '{spec}': cannot import {module_name} ({exc})") from None
    except Exception as exc:  # the user's module may fail in any way while it is imported
        raise ModelError(f"model '{spec}': importing {module_name} raised "
                         f'{describe_error(exc)}') from None
    factory = module
    for part in attr.split('.'):
        try:
            factory = getattr(factory, part, None)
        except Exception as exc:  # a module __getattr__ or a property of user code
            raise ModelError(f"model '{spec}': looking up {attr} raised "
                             f'{describe_error(exc)}') from None
        if factory is None:
            raise ModelError(f"model '{spec}': {module_name} has no attribute {attr}")
    return factory


def _check_factory_signature(name, factory, params):
    """
    Refuse a user factory that cannot be called the way the nodes call it.

    The nodes (``sim``, ``controller``, ``experiment``) build a model with
    ``factory(ts=<sampling period [s]>)``; a factory that cannot take these keywords is a
    :class:`ModelError` naming it, instead of a TypeError from inside the node.
    """
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):  # a builtin or an extension type: call it and see
        return
    try:
        signature.bind(**params)
    except TypeError as exc:
        given = ', '.join(f'{key}={value!r}' for key, value in params.items())
        raise ModelError(
            f"model '{name}': the factory {getattr(factory, '__qualname__', factory)}{signature} "
            f'cannot be called as factory({given}) ({exc}); a factory must accept the keyword '
            f'ts, the sampling period [s] the nodes pass') from None


def validate_model(model):
    """Evaluate f and the Jacobians at (x_d, u_d); raise ModelError on wrong shapes or values."""
    n, m = model.state_dim, model.input_dim
    x, u = model.default_goal, model.equilibrium_input
    for value, shape, what in ((x, (n,), 'default_goal'), (u, (m,), 'equilibrium_input'),
                               (model.f(x, u), (n,), 'f(x_d, u_d)')):
        arr = np.asarray(value, dtype=float)
        if arr.shape != shape or not np.isfinite(arr).all():
            raise ModelError(f"model '{model.name}': {what} gave shape {arr.shape} "
                             f'{arr.tolist()}, expected {shape} finite values')
    jac_a, jac_b = model.jacobians(x, u)
    if np.shape(jac_a) != (n, n) or np.shape(jac_b) != (n, m):
        raise ModelError(f"model '{model.name}': jacobians gave shapes {np.shape(jac_a)}, "
                         f'{np.shape(jac_b)}, expected {(n, n)}, {(n, m)}')
    return model


def get_model(name, **params):
    """
    Build a model by registry name or import string.

    Parameters
    ----------
    name : str
        One of :func:`model_names` (``'unicycle'``, ``'double_chain'``, ``'satellite'``,
        ``'grimm'``), or ``'package.module:factory'`` for a user model: ``factory(**params)``
        returns a :class:`Model`, or an object with ``f`` and its dimensions that
        :class:`UserModel` adapts. The nodes call ``factory(ts=ts)`` with their ``ts``
        parameter (the sampling period [s]), so a factory must accept ``ts``; one that cannot
        take ``params`` is refused with a :class:`ModelError` naming it.
    **params
        Passed to the model's constructor (e.g. ``ts``); unknown names are a TypeError for a
        registered model.

    Returns
    -------
    Model

    Raises
    ------
    ModelError
        The name is unknown, or (import strings) the user's module, factory or model raised or
        returned wrong values while it was imported, built and checked at (x_d, u_d): the
        message is one line naming the model and the exception.

    """
    if not isinstance(name, str) or not name:
        raise ModelError(f'model name must be a non-empty string (got {name!r})')
    if ':' in name:
        factory = _import_factory(name)
    elif name in _REGISTRY:
        factory = _REGISTRY[name]
    else:
        raise ModelError(f"unknown model '{name}': known models are "
                         f"{', '.join(model_names())}, or give 'package.module:factory'")
    if not callable(factory):
        raise ModelError(f"model '{name}': {type(factory).__name__} object is not callable")
    if ':' not in name:
        try:
            built = factory(**params)
        except TypeError as exc:
            raise TypeError(f"model '{name}': {exc}") from None
        return validate_model(built)
    _check_factory_signature(name, factory, params)
    try:
        built = factory(**params)
        if not isinstance(built, Model):
            built = UserModel(built, name)
        return validate_model(built)
    except ModelError:
        raise
    except Exception as exc:  # user code may fail in any way
        raise ModelError(f"model '{name}': building and checking it raised "
                         f'{describe_error(exc)}') from None
