"""The controller compiles its numba kernels before it acts: the first tick is an ordinary one."""

from pathlib import Path

from gradnmpc_ros.core import kernels
from gradnmpc_ros.ros import OUTPUT_QOS
import pytest
from ros_harness import NodeProcess
from std_msgs.msg import Float64

CONFIG = str(Path(__file__).resolve().parents[1] / 'config' / 'unicycle.yaml')
TS = 0.01  # the config's sampling period [s]
# Compiling the unicycle's kernels takes 1-3 s here: a first tick that compiled them exceeds
# this bound by far, an ordinary one stays below it even on a loaded machine, where a wall-clock
# tick of 0.5 ms can take a few ts when the process waits for a core (measured: 11 ms at load 18).
COMPILING = 0.25


@pytest.mark.slow
def test_first_tick_on_a_fresh_install_compiles_nothing(probe, tmp_path):
    # A fresh install has no numba disk cache: an empty NUMBA_CACHE_DIR stands for it.
    ns = '/warm'
    compute = probe.collect(f'{ns}/controller/compute_time', Float64, OUTPUT_QOS)
    env = {'NUMBA_CACHE_DIR': str(tmp_path / 'numba-cache')}
    nodes = [NodeProcess(exe, namespace=ns, ros_args=['--params-file', CONFIG], env=env)
             for exe in ('sim', 'controller')]
    for node in nodes:
        node.start()
    try:
        probe.wait_for(lambda: len(compute) >= 20, 60, '20 ticks', alive=nodes)
    finally:
        for node in nodes:
            node.stop()
    first = [m.data for m in compute[:5]]
    assert first[0] < COMPILING, f'first ticks took {first} s'
    output = nodes[1].output()
    if kernels.available():
        assert 'numba kernels for unicycle compiled in' in output, output
    else:
        assert 'numpy path for unicycle' in output, output
