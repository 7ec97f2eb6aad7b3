"""colcon builds the ament_python layout that ``ros2 run``/``ros2 launch`` of a full install use.

The package is copied into a temporary workspace (``src/gpc_ros``) and built with
``colcon build``; the ament index of the install tree is then checked through
``ament_index_python`` and one installed executable is started with a params file.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from ros_helpers import VENV_BIN, NodeProcess, observer, ros_env, wait_until

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario', 'recorder', 'relay')
COPIED = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'gpc_ros', 'plant_sim', 'params')

colcon = VENV_BIN / 'colcon'
pytestmark = pytest.mark.skipif(not colcon.exists(), reason='colcon is not installed')


@pytest.fixture(scope='module')
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A workspace with the package built by colcon; returns the install prefix."""
    ws = tmp_path_factory.mktemp('colcon_ws')
    src = ws / 'src' / 'gpc_ros'
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc')
    for name in COPIED:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    done = subprocess.run(
        [str(colcon), 'build', '--base-paths', 'src', '--build-base', 'build'],
        cwd=ws,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return ws / 'install'


def _index(install: Path, code: str) -> str:
    env = dict(os.environ, AMENT_PREFIX_PATH=f'{install / "gpc_ros"}')
    done = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True
    )
    return done.stdout.strip()


def test_ament_index_finds_executables_and_params(install: Path) -> None:
    prefix = _index(
        install,
        'from ament_index_python.packages import get_package_prefix as p; print(p("gpc_ros"))',
    )
    share = _index(
        install,
        'from ament_index_python.packages import get_package_share_directory as s; '
        'print(s("gpc_ros"))',
    )
    assert Path(prefix) == install / 'gpc_ros'
    lib = Path(prefix) / 'lib' / 'gpc_ros'  # where `ros2 run gpc_ros <exe>` looks
    for exe in EXECUTABLES:
        assert os.access(lib / exe, os.X_OK), f'{exe} missing in {lib}'
    installed = {p.name for p in (Path(share) / 'params').glob('*.yaml')}
    assert installed == {p.name for p in (ROOT / 'params').glob('*.yaml')}
    assert (Path(share) / 'package.xml').is_file()


def test_installed_executable_starts_with_a_params_file(
    install: Path, ros_domain_id: int, tmp_path: Path
) -> None:
    bag = tmp_path / 'bag'
    params = tmp_path / 'recorder.yaml'
    params.write_text(f"recorder:\n  ros__parameters:\n    bag_path: '{bag}'\n")
    env = ros_env(ros_domain_id, tmp_path / 'roslog')
    site = next((install / 'gpc_ros' / 'lib').glob('python3*/site-packages'))
    env['PYTHONPATH'] = f'{site}{os.pathsep}{env.get("PYTHONPATH", "")}'  # the installed copy
    exe = install / 'gpc_ros' / 'lib' / 'gpc_ros' / 'recorder'
    with observer(ros_domain_id) as obs:
        proc = NodeProcess(
            'recorder', [str(exe), '--ros-args', '--params-file', str(params)], env, tmp_path
        )
        try:
            obs.wait_for_nodes(['recorder'], timeout_s=20.0)
            wait_until(lambda: (bag / 'metadata.yaml').exists() or bag.exists(), 5.0, 'the bag')
        finally:
            code = proc.stop()
    assert code == 0, proc.output()
    assert (bag / 'metadata.yaml').is_file()
