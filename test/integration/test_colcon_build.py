"""The package builds with colcon and installs where `ros2 run` / `ros2 launch` look."""
import configparser
import math
import os
import py_compile
import signal
import subprocess
import sys
import uuid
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


# the package's third-party imports -> their rosdep key (None: pip only, requirements.txt)
ROSDEP_KEY = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib', 'numba': 'python3-numba', 'tqdm': 'python3-tqdm',
    'rosbags': 'python3-rosbags-pip', 'mcap': None, 'zstandard': None, 'lz4': None,
    'dask': None, 'distributed': None, 'pyarrow': None, 'allantools': None,
    'hypothesis': None,          # the integrity search's strategy (analysis.integrity.integrity_space)
}
ROS_PACKAGES = {'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs', 'std_srvs',
                'rosgraph_msgs', 'builtin_interfaces', 'launch', 'launch_ros', 'rcl_interfaces'}


def test_package_xml_declares_what_the_code_imports_and_nothing_else():
    """Issue 20: every third-party module the package (and its launch files) imports is an
    exec_depend by its rosdep key, or pip-only (requirements.txt); nothing is declared that
    nothing imports."""
    import ast
    import sys
    import xml.etree.ElementTree as ET

    imported = set()
    for path in [*(REPO / 'gyrocompass_ros').rglob('*.py'), *(REPO / 'launch').glob('*.py')]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split('.')[0])
    third_party = imported - set(sys.stdlib_module_names) - {'gyrocompass_ros', '__future__'}
    unknown = third_party - set(ROSDEP_KEY) - ROS_PACKAGES
    assert not unknown, f'imported but neither a rosdep key nor pip-only here: {sorted(unknown)}'
    depends = {e.text for e in ET.parse(REPO / 'package.xml').getroot().iter('exec_depend')}
    wanted = {ROSDEP_KEY[m] for m in third_party if ROSDEP_KEY.get(m)} | (third_party & ROS_PACKAGES)
    assert wanted <= depends, f'imported, not declared: {sorted(wanted - depends)}'
    assert depends <= wanted, f'declared, not imported: {sorted(depends - wanted)}'
    requirements = (REPO / 'requirements.txt').read_text().lower()
    pip_only = {m for m in third_party if m in ROSDEP_KEY and ROSDEP_KEY[m] is None}
    missing = {m for m in pip_only if m not in requirements.replace('-', '_') and m not in requirements}
    assert not missing, f'pip-only imports missing from requirements.txt: {sorted(missing)}'


def _installed_env(install: Path, **extra) -> dict:
    """The environment of a program run from the install space (numba's cache: the install's)."""
    env = dict(os.environ, PYTHONPATH=str(_site_packages(install)), **extra)
    if 'NUMBA_CACHE_DIR' not in extra:
        env.pop('NUMBA_CACHE_DIR', None)
    return env


def test_install_leaves_every_kernel_compiled_for_the_first_start(install):
    """colcon build compiles the numba kernels into the installed package's __pycache__
    (setup.py's install_lib), so a first start loads them: nothing is compiled."""
    assert list((_site_packages(install) / PACKAGE / 'core').rglob('*.nbi')), 'no numba cache installed'
    proc = subprocess.run(
        [sys.executable, '-c', 'from gyrocompass_ros.core.warmup import warm_up_all; '
         'r = warm_up_all(); print(r.loaded, r.compiled)'],
        capture_output=True, text=True, timeout=120, cwd=install, env=_installed_env(install))
    assert proc.returncode == 0, proc.stderr[-2000:]
    loaded, compiled = map(int, proc.stdout.split())
    assert loaded > 0 and compiled == 0


@pytest.mark.ros
def test_first_start_without_a_kernel_cache_is_ready_when_matched(install, ros_context, executor,
                                                                 tmp_path):
    """Issue 17: the installed simulator waits for the alignment's subscriptions and then
    runs 150 s at 40x (3.75 s of wall time).  Started with an empty numba cache, the
    alignment compiles its kernels for seconds; it must do so before it subscribes, or
    the run is over before it takes its first sample, its turn is refused ("simulation
    finished") and it ends stale instead of aligned."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from conftest import spin_until

    ns = f'/cold_{uuid.uuid4().hex[:12]}'
    remaps = ['-r', f'/clock:={ns}/clock', '-r', f'/diagnostics:={ns}/diagnostics']
    args = ['--ros-args', '-r', f'__ns:={ns}', *remaps]
    env = _installed_env(install, NUMBA_CACHE_DIR=str(tmp_path / 'numba'),      # empty: cold
                         ROS_DOMAIN_ID=str(ros_context.get_domain_id()))
    exe = install / 'lib' / PACKAGE
    node = Node('cold_start_observer', context=ros_context, namespace=ns, cli_args=['--ros-args', *remaps])
    headings, statuses = [], []
    node.create_subscription(Imu, 'alignment/heading', headings.append, QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    node.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: statuses.extend(s for s in m.status if s.name == 'alignment'), 100)
    executor.add_node(node)
    procs = [subprocess.Popen([str(exe / 'platform_simulator'), *args, '-p', 'real_time_factor:=40.0',
                               '-p', 'duration_s:=150.0', '-p', 'wait_for_subscribers:=1'],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True),
             subprocess.Popen([str(exe / 'alignment'), *args, '-p', 'use_sim_time:=true',
                               '-p', 'method:=kalman_two_position'],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)]
    try:
        def last_sample_taken():
            return headings and headings[-1].header.stamp.sec >= 150
        def status_of_every_sample():       # 150 s at 0.5 s: 301 samples
            return statuses and {kv.key: kv.value for kv in statuses[-1].values}['samples'] == '301'
        done = spin_until(executor, last_sample_taken, 120.0)
        spin_until(executor, status_of_every_sample, 30.0)
    finally:
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        errors = [proc.communicate(timeout=30)[1] for proc in procs]
    log = errors[1]
    assert done, f'the alignment never took the sample at 150 s:\n{log[-3000:]}'
    final = {kv.key: kv.value for kv in statuses[-1].values}
    assert final['result'] == 'aligned' and 'simulation finished' not in log, (final, log[-3000:])
    assert headings[-1].orientation_covariance[8] < math.radians(0.1) ** 2
    assert ' 0 compiled' not in log, 'the kernels were not compiled: not a cold start'
