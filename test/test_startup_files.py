"""The files a run starts from and leaves: shipped params files by name, and the log's mode."""

import os
import pathlib
import stat
import subprocess

from gradnmpc_ros.logs.mcap_io import LogReader, LogWriter, QosProfile
from gradnmpc_ros.logs.reindex import reindex
from gradnmpc_ros.ros import cli
import pytest
import ros_harness


def run(name, args, cwd, timeout=60):
    """Run an installed executable in the isolated environment from ``cwd``."""
    env = dict(os.environ)
    env.update(ros_harness.isolated_environ())
    return subprocess.run([str(ros_harness.executable(name)), *map(str, args)], env=env,
                          cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          check=False, start_new_session=True)


def test_a_shipped_params_file_is_found_by_its_name_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = cli.config_dir()
    assert cli.find_params_file('unicycle.yaml') == shipped / 'unicycle.yaml'
    assert cli.find_params_file('satellite') == shipped / 'satellite.yaml'
    assert cli.find_params_file(os.path.join('config', 'unicycle.yaml')) is None
    assert cli.check_params_file('unicycle.yaml') is None
    argv = ['controller', '--ros-args', '--params-file', 'grimm', '-p', 'horizon:=3', '--',
            '--params-file', 'grimm']
    assert cli.with_shipped_params_files(argv) == [
        'controller', '--ros-args', '--params-file', str(shipped / 'grimm.yaml'), '-p',
        'horizon:=3', '--', '--params-file', 'grimm']
    (tmp_path / 'unicycle.yaml').write_text('mine')  # a file here wins over the shipped one
    assert cli.find_params_file('unicycle.yaml') == pathlib.Path('unicycle.yaml')


def test_a_path_to_a_shipped_name_says_what_to_type(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    problem = cli.check_params_file(os.path.join('config', 'unicycle.yaml'))
    assert problem == ('params file config/unicycle.yaml: no such file; for the shipped config '
                       "of that name, write just 'unicycle.yaml'")


def test_a_node_takes_a_shipped_params_file_by_name_outside_the_package(ros_env, tmp_path):
    # The double chain has three inputs: two bounds are refused only if the file applied.
    done = run('controller', ['--ros-args', '--params-file', 'double_chain.yaml', '-p',
                              'u_max:=[0.3, 0.3]'], cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert 'no such file' not in done.stderr
    assert 'u_max: length must be the input dimension m = 3' in done.stderr, done.stderr
    # and a parameter of it is named with the file it came from
    done = run('sim', ['--ros-args', '--params-file', 'unicycle', '-p', 'horizon:=3'],
               cwd=tmp_path)
    assert done.returncode == 2 and 'horizon: no such parameter of sim' in done.stderr


@pytest.mark.parametrize('umask', [0o022, 0o002])
def test_the_reindexed_log_gets_the_mode_of_any_new_file(tmp_path, umask):
    source = tmp_path / 'run.mcap'
    with LogWriter(source) as writer:
        writer.add_channel('/clock', 'rosgraph_msgs/msg/Clock', [QosProfile()])
        writer.write('/clock', 1, b'\x00\x01\x00\x00' + bytes(8))
    previous = os.umask(umask)
    try:
        reindex(source, tmp_path / 'copy.mcap')
        (tmp_path / 'plain').touch()
    finally:
        os.umask(previous)
    mode = stat.S_IMODE((tmp_path / 'copy.mcap').stat().st_mode)
    assert mode == stat.S_IMODE((tmp_path / 'plain').stat().st_mode) == 0o666 & ~umask
    assert len(list(LogReader(tmp_path / 'copy.mcap').raw_messages())) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ['copy.mcap', 'plain', 'run.mcap']
