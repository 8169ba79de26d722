"""The model registry, import-string user models and their checks."""

import sys
import textwrap
import types

from gradnmpc_ros import (closed_loop, get_model, GradientNMPC, model_names, ModelError, Plant,
                          register_model, UserModel)
from gradnmpc_ros.core.models import central_difference_jacobians, Model, validate_model
import numpy as np
import pytest


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """Put a module 'usermodels' with a few user model factories on sys.path."""
    (tmp_path / 'usermodels.py').write_text(textwrap.dedent('''
        import numpy as np

        class Integrator:
            """x+ = x + ts u, with Jacobians given."""
            state_dim = 2
            input_dim = 2
            state_labels = ('p', 'q')
            ts = 0.1
            def f(self, x, u):
                return x + self.ts * u
            def jacobians(self, x, u):
                return np.eye(2), self.ts * np.eye(2)

        class Pendulumish:
            """No Jacobians: the adapter falls back to finite differences."""
            n = 2
            m = 1
            def f(self, x, u):
                return np.array([x[0] + 0.01 * x[1], x[1] + 0.01 * (np.sin(x[0]) + u[0])])

        class WrongShape:
            state_dim = 2
            input_dim = 1
            def f(self, x, u):
                return np.zeros(3)

        class NotFinite:
            state_dim = 1
            input_dim = 1
            def f(self, x, u):
                return np.array([np.nan])

        class NoF:
            n = 1
            m = 1

        def integrator(ts=0.1):
            model = Integrator()
            model.ts = ts
            return model

        class Disc:
            """A point on the unit disc, with its continuous form, labels and goal."""
            state_dim = 2
            input_dim = 2
            input_labels = ('vx', 'vy')
            equilibrium_input = (0.0, 0.0)
            default_goal = (0.5, 0.0)
            def continuous(self, x, u):
                return np.asarray(u, dtype=float)
            def f(self, x, u):
                return x + 0.01 * np.asarray(u)
            def in_domain(self, x):
                return bool(x @ x <= 1.0)

        class GivenJacobians:
            """Jacobians the adapter must use as given (not finite differences of f)."""
            state_dim = 1
            input_dim = 1
            def f(self, x, u):
                return x + u
            def jacobians(self, x, u):
                return np.array([[2.0]]), np.array([[3.0]])

        class BadJacobians:
            state_dim = 2
            input_dim = 1
            def f(self, x, u):
                return x
            def jacobians(self, x, u):
                return np.eye(3), np.zeros((2, 1))

        class Factories:
            @staticmethod
            def integrator():
                return Integrator()

        class OnlyN:
            n = 2
            def f(self, x, u):
                return x

        class BadDims:
            n = 'two'
            m = 1
            def f(self, x, u):
                return x

        class ZeroDims:
            n = 0
            m = 1
            def f(self, x, u):
                return x

        class BadLabels:
            n = 2
            m = 1
            state_labels = ('a', 'b', 'c')
            def f(self, x, u):
                return x

        class BadContinuous(Integrator):
            def continuous(self, x, u):
                return np.zeros(3)

        class BadGoal:
            n = 2
            m = 1
            default_goal = (0.0, 0.0, 0.0)
            def f(self, x, u):
                return x

        class Raising(Integrator):
            """Raises in f, the Jacobians or the domain check when told to."""
            where = ''
            def f(self, x, u):
                if self.where == 'f':
                    raise RuntimeError('f exploded')
                return super().f(x, u)
            def jacobians(self, x, u):
                if self.where == 'jacobians':
                    raise ZeroDivisionError('jacobians exploded')
                return super().jacobians(x, u)
            def in_domain(self, x):
                if self.where == 'in_domain':
                    raise KeyError('in_domain exploded')
                return True

        class Unicycle:
            """Eq. (29) written again, independently of systems.py."""
            state_dim = 3
            input_dim = 2
            def __init__(self, ts):
                self.ts = ts
            def f(self, x, u):
                return np.array([x[0] + self.ts * u[0] * np.cos(x[2]),
                                 x[1] + self.ts * u[0] * np.sin(x[2]), x[2] + self.ts * u[1]])
            def jacobians(self, x, u):
                c, s = np.cos(x[2]), np.sin(x[2])
                a = np.array([[1.0, 0.0, -self.ts * u[0] * s], [0.0, 1.0, self.ts * u[0] * c],
                              [0.0, 0.0, 1.0]])
                return a, self.ts * np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])

        def unicycle(ts=0.01):
            return Unicycle(ts)

        def failing_factory(ts=0.1):
            raise RuntimeError('the factory failed\\non two lines')

        def needs_wheelbase(ts, wheelbase):
            return integrator(ts)

        def takes_anything(**params):
            return integrator(**params)
    '''))
    (tmp_path / 'user_import_raises.py').write_text('raise RuntimeError("no hardware")\n')
    (tmp_path / 'user_syntax_error.py').write_text('def f(:\n')
    (tmp_path / 'user_type_error.py').write_text('x = 1 + "a"\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    return 'usermodels'


def test_registry_knows_the_four_paper_models():
    assert model_names() == ['double_chain', 'grimm', 'satellite', 'unicycle']
    assert get_model('double_chain').state_dim == 5


def test_unknown_model_names_the_known_ones():
    with pytest.raises(ModelError, match="unknown model 'bicycle'.*unicycle"):
        get_model('bicycle')


def test_unknown_keyword_is_a_type_error_naming_the_model():
    with pytest.raises(TypeError, match="model 'unicycle'.*wheelbase"):
        get_model('unicycle', wheelbase=0.3)


def test_user_model_by_import_string_with_its_jacobians(user_module):
    model = get_model(f'{user_module}:integrator', ts=0.2)
    assert (model.state_dim, model.input_dim, model.ts) == (2, 2, 0.2)
    assert model.state_labels == ('p', 'q') and model.input_labels == ('u1', 'u2')
    np.testing.assert_allclose(model.f([1.0, 1.0], [1.0, -1.0]), [1.2, 0.8])
    jac_a, jac_b = model.jacobians(np.zeros((4, 2)), np.zeros((4, 2)))
    assert jac_a.shape == (4, 2, 2) and jac_b.shape == (4, 2, 2)


def test_user_model_without_jacobians_falls_back_to_finite_differences(user_module):
    model = get_model(f'{user_module}:Pendulumish')
    jac_a, jac_b = model.jacobians([0.3, 0.0], [0.0])
    np.testing.assert_allclose(jac_a, [[1.0, 0.01], [0.01 * np.cos(0.3), 1.0]], atol=1e-9)
    np.testing.assert_allclose(jac_b, [[0.0], [0.01]], atol=1e-9)


@pytest.mark.parametrize('factory, match', [
    ('WrongShape', r"model 'usermodels:WrongShape': f returned shape \(3,\), expected \(2,\)"),
    ('NotFinite', "model 'usermodels:NotFinite': f returned non-finite"),
    ('missing', 'has no attribute missing'),
    ('np', 'module object is not callable'),
    ('NoF', 'must give f.*got NoF'),
    ('OnlyN', 'must give f'),
    ('BadDims', r"dimensions must be integers \(got n='two', m=1\)"),
    ('ZeroDims', r'dimensions must be positive \(got n=0, m=1\)'),
    ('BadLabels', '3 state labels and 1 input labels for n=2, m=1'),
    ('BadGoal', r'default_goal returned shape \(3,\), expected \(2,\)'),
    ('BadJacobians', r'jacobians returned shape \(3, 3\), expected \(2, 2\)'),
])
def test_bad_user_models_fail_with_an_error_naming_them(user_module, factory, match):
    with pytest.raises(ModelError, match=match):
        get_model(f'{user_module}:{factory}')


@pytest.mark.parametrize('spec, match', [
    ('no_such_module_xyz:f', 'cannot import no_such_module_xyz'),
    ('usermodels:', "form 'package.module:factory'"),
    ('', 'non-empty string'),
])
def test_bad_import_strings(user_module, spec, match):
    with pytest.raises(ModelError, match=match):
        get_model(spec)


def test_model_error_is_a_value_error():
    assert issubclass(ModelError, ValueError)


def test_user_model_defaults(user_module):
    model = get_model(f'{user_module}:Pendulumish')
    assert model.ts == 0.01 and model.state_labels == ('x1', 'x2')
    assert model.input_labels == ('u1',) and not model.has_continuous
    np.testing.assert_array_equal(model.default_goal, [0.0, 0.0])
    np.testing.assert_array_equal(model.equilibrium_input, [0.0])
    assert model.in_domain([1e6, -1e6]) and not model.in_domain([np.nan, 0.0])
    with pytest.raises(NotImplementedError, match='usermodels:Pendulumish'):
        model.continuous([0.0, 0.0], [0.0])


def test_user_model_with_continuous_form_labels_goal_and_domain(user_module):
    model = get_model(f'{user_module}:Disc')
    assert model.has_continuous and model.input_labels == ('vx', 'vy')
    np.testing.assert_array_equal(model.continuous([0.1, 0.2], [1.0, -1.0]), [1.0, -1.0])
    np.testing.assert_array_equal(model.default_goal, [0.5, 0.0])
    assert model.in_domain([0.6, 0.8]) and not model.in_domain([0.8, 0.8])
    with pytest.raises(ValueError, match='outside the domain'):
        GradientNMPC(model, 5, goal=[0.9, 0.9])
    plant = Plant(model, [0.0, 0.0], integrator='rk4', substeps=2)
    np.testing.assert_allclose(plant.step([1.0, 2.0]), [0.01, 0.02], rtol=1e-12)
    ctrl = GradientNMPC(model, 5)
    traj = closed_loop(model, ctrl, [0.0, 0.0], 10)
    np.testing.assert_allclose(traj.states[-1], [0.5, 0.0], atol=1e-9)


def test_user_jacobians_are_used_as_given_and_broadcast(user_module):
    model = get_model(f'{user_module}:GivenJacobians')
    jac_a, jac_b = model.jacobians(np.zeros((4, 1)), np.zeros(1))
    np.testing.assert_array_equal(jac_a, np.full((4, 1, 1), 2.0))
    np.testing.assert_array_equal(jac_b, np.full((4, 1, 1), 3.0))
    np.testing.assert_array_equal(model.f(np.arange(3.0)[:, None], [1.0]), [[1.0], [2.0], [3.0]])
    np.testing.assert_array_equal(model.f([1.0], np.arange(3.0)[:, None]), [[1.0], [2.0], [3.0]])
    assert model.f(np.zeros((0, 1)), np.zeros((0, 1))).shape == (0, 1)


def test_a_factory_may_be_a_nested_attribute(user_module):
    model = get_model(f'{user_module}:Factories.integrator')
    assert (model.state_dim, model.input_dim) == (2, 2)


def test_a_registered_factory_is_found_by_name(monkeypatch):
    from gradnmpc_ros.core import models
    monkeypatch.setattr(models, '_REGISTRY', dict(models._REGISTRY))
    register_model('slow_unicycle', lambda ts=0.5: get_model('unicycle', ts=ts))
    assert 'slow_unicycle' in model_names()
    assert get_model('slow_unicycle').ts == 0.5


@pytest.mark.parametrize('factory', ['Pendulumish', 'needs_wheelbase'])
def test_a_factory_that_cannot_take_what_the_nodes_pass_is_refused_naming_it(
        user_module, factory):
    with pytest.raises(ModelError, match=rf"model 'usermodels:{factory}': the factory "
                       rf'{factory}\(.*\) cannot be called as factory\(ts=0.01\).*keyword ts'):
        get_model(f'{user_module}:{factory}', ts=0.01)


def test_a_factory_taking_ts_or_any_keyword_meets_the_contract(user_module):
    assert get_model(f'{user_module}:takes_anything', ts=0.05).ts == 0.05
    assert get_model(f'{user_module}:integrator', ts=0.05).ts == 0.05


@pytest.mark.parametrize('spec, words', [
    ('user_import_raises:f', 'importing user_import_raises raised RuntimeError: no hardware'),
    ('user_syntax_error:f', 'importing user_syntax_error raised SyntaxError'),
    ('user_type_error:f', 'importing user_type_error raised TypeError'),
    ('os:getcwd', 'must give f(x, u)'),
    ('usermodels:failing_factory', 'RuntimeError: the factory failed on two lines'),
])
def test_user_code_that_raises_anything_at_load_is_one_model_error_line(
        user_module, spec, words):
    with pytest.raises(ModelError) as caught:
        get_model(spec)
    text = str(caught.value)
    assert text.startswith(f"model '{spec}'") and words in text and '\n' not in text, text


def test_a_callable_that_takes_no_ts_is_a_model_error_naming_it():
    with pytest.raises(ModelError, match=r"model 'os:getcwd': the factory getcwd\(\) cannot be "
                       r'called as factory\(ts=0.01\)'):
        get_model('os:getcwd', ts=0.01)  # what the nodes call


@pytest.mark.parametrize('where, kind', [
    ('f', 'RuntimeError: f exploded'), ('jacobians', 'ZeroDivisionError: jacobians exploded'),
    ('in_domain', "KeyError: 'in_domain exploded'"),
])
def test_user_code_that_raises_in_use_is_a_model_error_naming_model_and_method(
        user_module, where, kind):
    model = get_model(f'{user_module}:Raising')
    model._spec.where = where
    call = {'f': lambda: model.f([0.0, 0.0], [0.0, 0.0]),
            'jacobians': lambda: model.jacobians([0.0, 0.0], [0.0, 0.0]),
            'in_domain': lambda: model.in_domain([0.0, 0.0])}[where]
    with pytest.raises(ModelError, match=f"model 'usermodels:Raising': {where} raised {kind}"):
        call()


def test_user_continuous_form_is_checked_and_a_silent_exception_is_named(user_module):
    with pytest.raises(ModelError, match=r"BadContinuous': continuous returned shape \(3,\)"):
        get_model(f'{user_module}:BadContinuous').continuous([0.0, 0.0], [0.0, 0.0])
    model = UserModel(types.SimpleNamespace(n=2, m=2, f=lambda x, u: x), 'ok')
    model._spec.f = lambda x, u: (_ for _ in ()).throw(RuntimeError())
    with pytest.raises(ModelError, match=r"model 'ok': f raised RuntimeError$"):
        model.f([0.0, 0.0], [0.0, 0.0])


def test_a_factory_refused_for_its_keywords_lists_what_it_was_given(user_module):
    with pytest.raises(ModelError, match=r'factory\(ts=0.1, wheelbase=0.3\)'):
        get_model(f'{user_module}:integrator', ts=0.1, wheelbase=0.3)


@pytest.mark.parametrize('u_max', [None, (0.3, 0.3)])
def test_a_user_model_runs_algorithm_1_like_the_built_in_one(user_module, u_max):
    """
    Check that a user model's point-wise (non-batched) line search gives the batched run.

    The two implementations round differently, and the constrained unicycle's near-singular
    phase amplifies it at a rate that depends on the machine's rounding: measured over
    OpenBLAS's kernels (Haswell, Sandybridge, Nehalem, Prescott) the runs differ by 1e-14 up
    to tick 10 (relative), by up to 1e-9 from tick 21 on one kernel, 1e-6 not before tick 119.
    A point-wise search that tried another candidate would differ by 1e-2 at once.
    """
    user = get_model(f'{user_module}:unicycle', ts=0.02)
    assert not user.batched
    built_in = get_model('unicycle', ts=0.02)
    runs = [closed_loop(model, GradientNMPC(model, 10, u_max=u_max, initial_sequence='random',
                                            seed=0, backend='numpy'), (0.0, 5.0, 0.0), 80)
            for model in (user, built_in)]
    assert np.max(runs[0].halvings) >= 2  # the candidates after the first were tried
    # The same step sizes while the error is not down at rounding (where the search may tie).
    far = runs[1].predicted_error_before > 1e-6
    np.testing.assert_array_equal(runs[0].halvings[far], runs[1].halvings[far])
    for ticks, rtol, atol in ((10, 1e-10, 1e-12), (80, 0, 1e-6)):
        np.testing.assert_allclose(runs[0].states[:ticks + 1], runs[1].states[:ticks + 1],
                                   rtol=rtol, atol=atol)
        np.testing.assert_allclose(runs[0].inputs[:ticks], runs[1].inputs[:ticks],
                                   rtol=rtol, atol=atol)


def test_user_models_broadcast_over_several_batch_dimensions(user_module):
    model = get_model(f'{user_module}:GivenJacobians')
    x = np.arange(6.0).reshape(2, 3, 1)
    np.testing.assert_array_equal(model.f(x, [1.0]), x + 1.0)
    np.testing.assert_array_equal(model.f([1.0], x), x + 1.0)
    assert model.jacobians(x, [1.0])[0].shape == (2, 3, 1, 1)


def test_a_user_f_returning_text_is_a_model_error_saying_so():
    model = UserModel(types.SimpleNamespace(n=1, m=1, f=lambda x, u: ['fast']), 'texty')
    with pytest.raises(ModelError, match=r"model 'texty': f returned a non-numeric value "
                                         r'\(ValueError: could not convert'):
        model.f([0.0], [0.0])


class Scalar(Model):
    """x+ = x + ts u in one state and one input; each class attribute below breaks one part."""

    name = 'scalar'
    state_labels = ('x',)
    input_labels = ('u',)
    has_continuous = False
    goal = (0.0,)
    hold = (0.0,)
    next_state = None
    jacobian_shapes = ((1, 1), (1, 1))

    @property
    def default_goal(self):
        return np.array(self.goal)

    @property
    def equilibrium_input(self):
        return np.array(self.hold)

    def f(self, x, u):
        return x + self.ts * u if self.next_state is None else np.array(self.next_state)

    def jacobians(self, x, u):
        return tuple(np.ones(shape) for shape in self.jacobian_shapes)


def scalar(**broken):
    """Return a Scalar model with the given class attributes replaced."""
    return type('Broken', (Scalar,), broken)()


@pytest.mark.parametrize('broken, message', [
    ({'goal': (0.0, 0.0)}, 'default_goal gave shape (2,) [0.0, 0.0], expected (1,) finite values'),
    ({'goal': (np.nan,)}, 'default_goal gave shape (1,) [nan], expected (1,) finite values'),
    ({'hold': ()}, 'equilibrium_input gave shape (0,) [], expected (1,) finite values'),
    ({'hold': (np.inf,)}, 'equilibrium_input gave shape (1,) [inf], expected (1,) finite values'),
    ({'next_state': (1.0, 2.0)},
     'f(x_d, u_d) gave shape (2,) [1.0, 2.0], expected (1,) finite values'),
    ({'next_state': (np.nan,)}, 'f(x_d, u_d) gave shape (1,) [nan], expected (1,) finite values'),
    ({'jacobian_shapes': ((1, 2), (1, 1))},
     'jacobians gave shapes (1, 2), (1, 1), expected (1, 1), (1, 1)'),
    ({'jacobian_shapes': ((1, 1), (2, 1))},
     'jacobians gave shapes (1, 1), (2, 1), expected (1, 1), (1, 1)'),
])
def test_validate_model_names_the_part_that_is_wrong(broken, message):
    with pytest.raises(ModelError) as caught:
        validate_model(scalar(**broken))
    assert str(caught.value) == f"model 'scalar': {message}"


def test_validate_model_returns_a_good_model_and_get_model_checks_a_user_model_instance():
    model = Scalar()
    assert validate_model(model) is model
    with pytest.raises(ModelError, match=r"model 'scalar': f\(x_d, u_d\) gave shape \(2,\)"):
        register_model_and_get(scalar(next_state=(1.0, 2.0)))


def register_model_and_get(model):
    """Build ``model`` through the registry, as a factory would (the registry is restored)."""
    from gradnmpc_ros.core import models
    saved = dict(models._REGISTRY)
    try:
        register_model('broken_for_test', lambda: model)
        return get_model('broken_for_test')
    finally:
        models._REGISTRY.clear()
        models._REGISTRY.update(saved)


@pytest.mark.parametrize('x, u', [([0.5, -3.0], [2.0]), ([1e-3, 40.0], [-0.25])])
def test_central_differences_probe_each_coordinate_at_the_documented_step(x, u):
    # h_i = eps^(1/3) max(1, |value_i|), written here from the docstring
    probes = []

    def func(x_, u_):
        probes.append((np.array(x_), np.array(u_)))
        return np.array([x_[0] ** 2 + x_[1] * u_[0], np.sin(x_[1]) - u_[0] ** 3])

    jac_x, jac_u = central_difference_jacobians(func, x, u)
    base = np.finfo(float).eps ** (1.0 / 3.0)
    expected = []
    x, u = np.array(x), np.array(u)
    for point, other, is_x in ((x, u, True), (u, x, False)):
        for i in range(point.size):
            h = base * max(1.0, abs(point[i]))
            for sign in (1.0, -1.0):
                moved = point.copy()
                moved[i] += sign * h
                expected.append((moved, other) if is_x else (other, moved))
    assert len(probes) == len(expected)
    for (px, pu), (ex, eu) in zip(probes, expected):
        np.testing.assert_allclose(px, ex, rtol=1e-15, atol=0)
        np.testing.assert_allclose(pu, eu, rtol=1e-15, atol=0)
    # and the quotients are the analytic derivatives to O(h^2)
    np.testing.assert_allclose(jac_x, [[2 * x[0], u[0]], [0.0, np.cos(x[1])]], atol=1e-8)
    np.testing.assert_allclose(jac_u, [[x[1]], [-3 * u[0] ** 2]], rtol=1e-8, atol=1e-8)
    assert jac_x.shape == (2, 2) and jac_u.shape == (2, 1)


@pytest.mark.parametrize('u, message', [
    (['a', 'b'], "input for model 'unicycle' is not numeric: ['a', 'b']"),
    ([1.0, 2.0, 3.0], "input has shape (3,), model 'unicycle' expects (2,): v, omega"),
    ([np.nan, 1.0], 'input is not finite: [nan, 1.0]'),
])
def test_check_input_says_what_is_wrong_with_the_input(u, message):
    with pytest.raises(ValueError) as caught:
        get_model('unicycle').check_input(u)
    assert str(caught.value) == message


def test_check_input_and_check_state_return_floats():
    model = get_model('unicycle')
    assert model.check_input([1, 2]).dtype == float
    assert model.check_state([1, 2, 3]).dtype == float


def test_central_differences_at_an_integer_point_are_not_truncated():
    jac_x, jac_u = central_difference_jacobians(
        lambda x, u: np.array([x[0] ** 2 * u[0]]), [3, 0], [2])
    np.testing.assert_allclose(jac_x, [[12.0, 0.0]], rtol=1e-8)
    np.testing.assert_allclose(jac_u, [[9.0]], rtol=1e-8)


def test_user_code_is_called_with_float_arrays_whatever_the_caller_passes():
    seen = []

    class Recorder:
        n = 2
        m = 1

        def f(self, x, u):
            seen.append(('f', x.dtype, u.dtype))
            return x + u

        def continuous(self, x, u):
            seen.append(('continuous', x.dtype, u.dtype))
            return x * u

        def in_domain(self, x):
            seen.append(('in_domain', x.dtype))
            return True

    model = UserModel(Recorder(), 'recorder')
    model.f([1, 2], [3])
    model.continuous([1, 2], [3])
    model.in_domain([1, 2])
    model.jacobians([1, 2], [3])     # finite differences of f
    assert seen and all(kind == float for entry in seen for kind in entry[1:]), seen


def test_finite_differences_that_overflow_are_a_model_error_naming_them():
    # f stays below 1e308, but its differences over h ~ 6e-6 do not: the quotient overflows
    model = UserModel(types.SimpleNamespace(n=1, m=1, f=lambda x, u: 1e308 * np.sin(1e10 * x)),
                      'steep')
    with np.errstate(over='ignore'), pytest.raises(ModelError) as caught:
        model.jacobians([0.3], [0.0])
    assert str(caught.value).startswith("model 'steep': finite-difference jacobians returned "
                                        'non-finite values')


def test_an_import_string_with_two_colons_names_the_missing_attribute():
    with pytest.raises(ModelError) as caught:
        get_model('os:path:sep')
    assert str(caught.value) == "model 'os:path:sep': os has no attribute path:sep"


def test_a_module_whose_attribute_lookup_raises_is_one_model_error_line(tmp_path, monkeypatch):
    (tmp_path / 'user_lazy.py').write_text(
        'def __getattr__(name):\n    raise RuntimeError(f"no {name} yet")\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModelError) as caught:
        get_model('user_lazy:factory')
    assert str(caught.value) == ("model 'user_lazy:factory': looking up factory raised "
                                 'RuntimeError: no factory yet')


def test_a_callable_object_that_cannot_take_ts_is_named_by_its_repr(monkeypatch):
    class Builder:

        def __call__(self):
            return get_model('unicycle')

        def __repr__(self):
            return '<Builder>'

    module = types.ModuleType('user_builder')
    module.build = Builder()
    monkeypatch.setitem(sys.modules, 'user_builder', module)
    with pytest.raises(ModelError) as caught:
        get_model('user_builder:build', ts=0.01)
    assert str(caught.value).startswith("model 'user_builder:build': the factory <Builder>() "
                                        'cannot be called as factory(ts=0.01)')


def test_an_unknown_model_lists_every_known_one():
    with pytest.raises(ModelError) as caught:
        get_model('bicycle')
    assert str(caught.value) == ("unknown model 'bicycle': known models are double_chain, grimm, "
                                 "satellite, unicycle, or give 'package.module:factory'")


@pytest.mark.parametrize('x, message', [
    ([0.0, 5.0], "state has shape (2,), model 'unicycle' expects (3,): x, y, theta"),
    ([np.nan, 0.0, np.inf], 'state is not finite in x, theta: [nan, 0.0, inf]'),
    (['a', 'b', 'c'], "state for model 'unicycle' is not numeric: ['a', 'b', 'c']"),
])
def test_check_state_says_what_is_wrong_with_the_state(x, message):
    with pytest.raises(ValueError) as caught:
        get_model('unicycle').check_state(x)
    assert str(caught.value) == message
