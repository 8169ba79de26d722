"""The compiled fast path agrees with the numpy reference."""

import re
import time

from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES, sensitivity_matrix
from gradnmpc_ros.core import kernels
import numpy as np
import pytest

NAMES = sorted(PAPER_EXAMPLES)


@pytest.fixture(autouse=True)
def numba_path(monkeypatch):
    """Lift GRADNMPC_BACKEND=numpy (a CI run): this file tests the compiled path itself."""
    monkeypatch.delenv(kernels.FORCE_VARIABLE, raising=False)


@pytest.fixture
def fresh(monkeypatch):
    """Build the kernels anew for the test (not the ones an earlier test compiled)."""
    monkeypatch.setattr(kernels, '_KERNELS', {})


def test_numba_is_installed_as_the_requirements_say():
    # requirements.txt and scripts/bootstrap install numba: the fast path must be tested, not
    # skipped (without numba the controller falls back to numpy, see test_nmpc)
    assert kernels.available(), 'numba is missing: run scripts/bootstrap'


@pytest.mark.parametrize('name', NAMES)
def test_kernels_equal_the_numpy_rollout_jacobians_and_sensitivity(name, fresh):
    model = get_model(name)
    fast = kernels.kernels_for(model)
    assert fast is not None
    rng = np.random.default_rng(8)
    x0 = np.asarray(PAPER_EXAMPLES[name].x0, dtype=float)
    inputs = rng.normal(0.0, 1.0, (5, 12, model.input_dim))
    np.testing.assert_allclose(fast.rollout(x0, inputs), model.rollout(x0, inputs),
                               rtol=1e-13, atol=1e-14)
    states = model.rollout(x0, inputs[0])
    np.testing.assert_allclose(fast.rollout(x0, inputs[0]), states, rtol=1e-13, atol=1e-14)
    for mine, reference in zip(fast.jacobians(states[:-1], inputs[0]),
                               model.jacobians(states[:-1], inputs[0])):
        np.testing.assert_allclose(mine, reference, rtol=1e-13, atol=1e-15)
    jac_a, jac_b = model.jacobians(states[:-1], inputs[0])
    np.testing.assert_allclose(fast.sensitivity(jac_a, jac_b), sensitivity_matrix(jac_a, jac_b),
                               rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('name', NAMES)
def test_both_backends_give_the_same_closed_loop(name):
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    runs = {}
    for backend in ('numpy', 'numba'):
        ctrl = GradientNMPC(model, example.horizon, initial_sequence=example.initial_sequence,
                            backend=backend)
        assert ctrl.backend == backend
        runs[backend] = closed_loop(model, ctrl, example.x0, 100)
    scale = np.abs(example.x0).max()
    np.testing.assert_allclose(runs['numba'].states, runs['numpy'].states, rtol=1e-9,
                               atol=1e-10 * scale)
    above_rounding = runs['numpy'].predicted_error_before > 1e-9
    np.testing.assert_array_equal(runs['numba'].halvings[above_rounding],
                                  runs['numpy'].halvings[above_rounding])


def test_user_models_and_explicit_numpy_take_the_reference_path():
    class Shifted(type(get_model('unicycle'))):
        name = 'shifted'

    assert GradientNMPC(Shifted(), 5).backend == 'numpy'
    assert GradientNMPC(get_model('unicycle'), 5, backend='numpy').backend == 'numpy'
    with pytest.raises(ValueError, match="backend 'numba' needs"):
        GradientNMPC(Shifted(), 5, backend='numba')
    with pytest.raises(ValueError, match='backend must be one of'):
        GradientNMPC(get_model('unicycle'), 5, backend='cuda')


def test_warm_up_makes_the_kernels_ready_and_says_how(capsys):
    # the built-ins: compiled or loaded from the disk cache (an earlier test compiled them)
    for name in NAMES:
        said = kernels.warm_up(get_model(name))
        assert said.startswith(f'numba kernels for {name} ')
        assert 'loaded from the disk cache in ' in said or 'compiled in ' in said
    shifted = type('Shifted', (type(get_model('unicycle')),), {'name': 'shifted'})()
    assert kernels.warm_up(shifted) == ('numpy path for shifted (not a built-in model): '
                                        'nothing to compile')
    assert kernels.main() == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[3] for line in lines] == ['unicycle', 'double_chain', 'satellite',
                                                   'grimm']


def test_warm_up_without_numba_says_the_numpy_path_is_used(monkeypatch, capsys):
    monkeypatch.setattr(kernels, 'available', lambda: False)
    assert kernels.warm_up(get_model('grimm')) == ('numpy path for grimm (numba not installed): '
                                                   'nothing to compile')
    assert kernels.main() == 0
    assert 'numba is not installed' in capsys.readouterr().out


@pytest.mark.parametrize('name', NAMES)
def test_warm_up_compiles_every_signature_a_tick_then_uses(fresh, name):
    # fresh dispatchers: after warm_up, ticks of Algorithm 1 (halvings included) need no more
    model = get_model(name)
    started = time.perf_counter()
    said = kernels.warm_up(model)
    elapsed = time.perf_counter() - started
    seconds = float(re.search(r' in ([0-9.]+) s', said).group(1))
    assert 0.0 <= seconds <= elapsed + 0.05, said   # printed to 0.1 s when compiling
    fast = kernels.kernels_for(model)
    dispatchers = (fast._rollout, fast._jacobians, fast.sensitivity)
    ready = [list(dispatcher.signatures) for dispatcher in dispatchers]
    assert all(ready)
    example = PAPER_EXAMPLES[name]
    ctrl = GradientNMPC(model, example.horizon, initial_sequence=example.initial_sequence,
                        h0=8.0, backend='numba')
    traj = closed_loop(model, ctrl, example.x0, 5)
    assert traj.halvings.max() >= 1                # the batched candidates were rolled out
    assert [list(dispatcher.signatures) for dispatcher in dispatchers] == ready


def test_main_without_numba_prints_one_line_saying_so(monkeypatch, capsys):
    monkeypatch.setattr(kernels, 'available', lambda: False)
    assert kernels.main() == 0
    assert capsys.readouterr().out == ('numba is not installed: the numpy path is used, '
                                       'nothing to compile\n')


def test_gradnmpc_backend_numpy_forces_every_auto_controller_onto_the_numpy_path(monkeypatch):
    model = get_model('unicycle')
    monkeypatch.setenv(kernels.FORCE_VARIABLE, 'numpy')
    assert GradientNMPC(model, horizon=5).backend == 'numpy'
    assert GradientNMPC(model, horizon=5, backend='numba').backend == 'numba'  # explicit wins
    assert kernels.fallback_reason(model) == 'GRADNMPC_BACKEND=numpy'
    assert 'GRADNMPC_BACKEND=numpy' in kernels.warm_up(model)
    monkeypatch.delenv(kernels.FORCE_VARIABLE)
    assert GradientNMPC(model, horizon=5).backend == 'numba'
    assert kernels.fallback_reason(model) is None
