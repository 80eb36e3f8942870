"""The package builds with colcon and installs where `ros2 run` / `ros2 launch` look."""
import configparser
import os
import py_compile
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = 'gyrocompass_ros'
NODE_EXECUTABLES = {'platform_simulator', 'alignment', 'recorder', 'player'}  # DESIGN.md §4


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    """colcon build of the repository into a temporary merged install space."""
    pytest.importorskip('colcon_core')
    pytest.importorskip('colcon_ros')
    base = tmp_path_factory.mktemp('colcon')
    proc = subprocess.run(
        [sys.executable, '-m', 'colcon', '--log-base', str(base / 'log'), 'build',
         '--base-paths', str(REPO), '--build-base', str(base / 'build'),
         '--install-base', str(base / 'install'), '--merge-install'],
        capture_output=True, text=True, timeout=120, cwd=base)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return base / 'install'


def _site_packages(install: Path) -> Path:
    return install / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' / 'site-packages'


def console_scripts(install: Path) -> set[str]:
    """Console scripts the build declared (entry_points.txt of the installed egg-info)."""
    (egg_info,) = _site_packages(install).glob(f'{PACKAGE}-*.egg-info')
    entry_points = configparser.ConfigParser()
    entry_points.read(egg_info / 'entry_points.txt')
    return set(entry_points['console_scripts'])


def test_every_console_script_lands_in_lib_package(install):
    scripts = console_scripts(install)
    assert NODE_EXECUTABLES <= scripts
    for name in scripts:
        exe = install / 'lib' / PACKAGE / name
        assert exe.is_file() and os.access(exe, os.X_OK), f'{name} not installed to lib/{PACKAGE}'


def test_ament_index_package_xml_configs_and_launch_installed(install):
    share = install / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (share / PACKAGE / 'package.xml').is_file()
    configs = {p.name for p in (REPO / 'config').glob('*.yaml')}
    assert {'paper.yaml', 'default.yaml'} <= configs
    assert {p.name for p in (share / PACKAGE / 'config').glob('*.yaml')} == configs
    assert (share / PACKAGE / 'launch' / 'gyrocompass.launch.py').is_file()


def test_installed_simulator_runs_from_the_install_space(install):
    """The installed script imports the installed package (not the source tree) and
    refuses a bad parameter with one line and status 1."""
    env = dict(os.environ, PYTHONPATH=str(_site_packages(install)))
    proc = subprocess.run(
        [str(install / 'lib' / PACKAGE / 'platform_simulator'), '--ros-args', '-p', 'k_u:=-1.0'],
        capture_output=True, text=True, timeout=30, cwd=install, env=env)
    assert proc.returncode == 1 and "'k_u'" in proc.stderr, proc.stderr


def test_launch_file_compiles(tmp_path):
    py_compile.compile(str(REPO / 'launch' / 'gyrocompass.launch.py'),
                       cfile=str(tmp_path / 'launch.pyc'), doraise=True)


def test_install_space_has_setup_bash(install):
    """The README tells robot users to `source install/setup.bash` (colcon-bash)."""
    assert (install / 'setup.bash').is_file()
    assert (install / 'share' / PACKAGE / 'package.bash').is_file()


def test_package_xml_declares_the_rosdep_keys_that_exist():
    """rosdistro has keys for filterpy, rosbags and mcap_ros2 (not for mcap, zstandard, lz4)."""
    import xml.etree.ElementTree as ET

    depends = {e.text for e in ET.parse(REPO / 'package.xml').getroot().iter('exec_depend')}
    assert {'python3-filterpy-pip', 'python3-rosbags-pip', 'mcap-ros2-support'} <= depends
