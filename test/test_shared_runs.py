"""The shared closed loops (shared_runs.py) are the runs the core computes, tick for tick."""

from gradnmpc_ros import closed_loop, get_model, GradientNMPC
import numpy as np
import pytest
import shared_runs

RAND = {'horizon': 10, 'u_max': (0.3, 0.3), 'initial_sequence': 'random', 'seed': 3}


@pytest.fixture
def store(tmp_path, monkeypatch):
    """Keep the shared runs in a fresh directory for the test."""
    monkeypatch.setattr(shared_runs, 'DIRECTORY', tmp_path)
    monkeypatch.delenv('GRADNMPC_TEST_SHARED_RUNS', raising=False)
    return tmp_path


def fresh(steps, noise=0.0, **settings):
    """Return the core's own run of the unicycle from (0, 5, 0) and a new controller."""
    model = get_model('unicycle')
    settings = {**RAND, **settings}
    return closed_loop(model, GradientNMPC(model, **settings), (0.0, 5.0, 0.0), steps,
                       process_noise=noise, seed=1)


def shared(steps, noise=0.0, **settings):
    """Return the same run through shared_runs."""
    model = get_model('unicycle')
    settings = {**RAND, **settings}
    return shared_runs.closed_loop(model, GradientNMPC(model, **settings), (0.0, 5.0, 0.0),
                                   steps, process_noise=noise, seed=1)


def assert_same_run(got, want):
    """Every field equal, but the measured compute time."""
    assert len(got.times) == len(want.times)
    for name in vars(want):
        if name != 'compute_time':
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


@pytest.mark.parametrize('noise', [0.0, 0.01])
def test_a_shorter_run_is_the_prefix_and_a_longer_one_continues_it_exactly(store, noise):
    # 60 ticks stored; 25 read from them; 150 resumed from the stored controller at tick 60
    # (noise-free) or computed afresh (noisy: the plant's stream is not stored)
    assert_same_run(shared(60, noise), fresh(60, noise))
    assert len(list(store.glob('*.npz'))) == 1
    assert_same_run(shared(25, noise), fresh(25, noise))
    assert_same_run(shared(150, noise), fresh(150, noise))
    assert_same_run(shared(150, noise), fresh(150, noise))
    assert len(list(store.glob('*.npz'))) == 1


@pytest.mark.parametrize('change', [{'u_max': (0.3, 0.2)}, {'reseed': 'off'}, {'seed': 4},
                                    {'h0': 0.5}, {'backend': 'numpy'}])
def test_a_run_with_another_setting_is_another_run(store, change):
    shared(40)
    assert_same_run(shared(40, **change), fresh(40, **change))
    assert len(list(store.glob('*.npz'))) == 2


def test_the_environment_that_picks_the_kernels_is_part_of_the_key(monkeypatch):
    model = get_model('unicycle')
    key = shared_runs.run_key(model, GradientNMPC(model, 10), (0.0, 5.0, 0.0), 0.0, 0)
    monkeypatch.setattr(shared_runs, '_fingerprint', [])
    monkeypatch.setenv('OPENBLAS_CORETYPE', 'Prescott')
    assert shared_runs.run_key(model, GradientNMPC(model, 10), (0.0, 5.0, 0.0), 0.0, 0) != key


def test_a_stepped_controller_is_not_shared(store):
    model = get_model('unicycle')
    ctrl = GradientNMPC(model, **RAND)
    ctrl.step((0.0, 5.0, 0.0))
    assert shared_runs.run_key(model, ctrl, (0.0, 5.0, 0.0), 0.0, 1) is None
    shared_runs.closed_loop(model, ctrl, (0.0, 5.0, 0.0), 10)
    assert not list(store.glob('*.npz'))
