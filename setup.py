"""ament_python package gyrocompass_ros (layout of the `ros2 pkg create` template)."""
import os
import subprocess
import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.install_lib import install_lib

package_name = 'gyrocompass_ros'


class install_lib_and_kernels(install_lib):
    """``install_lib``, then numba's cache of the compiled kernels next to the installed sources.

    numba compiles a kernel on its first call and caches it in the source's ``__pycache__``
    (keyed by the source's contents and the CPU), so without this the first start of every
    node after an install compiles for seconds.  ``python -m gyrocompass_ros.core.warmup``
    runs in the install space (``colcon build``, ``setup.py install``) and its cache files
    are recorded as installed files.  Skipped when building a wheel (the cache is this
    CPU's) and with ``GYROCOMPASS_NO_KERNEL_CACHE=1``; a failure only warns: the nodes then
    compile at their first start.
    """

    def run(self):
        super().run()
        self.kernel_cache = []
        if self.dry_run or os.environ.get('GYROCOMPASS_NO_KERNEL_CACHE') == '1' or \
                'bdist_wheel' in self.distribution.commands:
            return
        package = Path(self.install_dir) / package_name
        before = set(package.rglob('*.nb[ic]'))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [self.install_dir] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
        env.pop('NUMBA_CACHE_DIR', None)      # the cache belongs next to the installed sources
        print(f'compiling the numba kernels into {package} (numba cache)', flush=True)
        proc = subprocess.run([sys.executable, '-m', f'{package_name}.core.warmup'], env=env,
                              cwd=self.install_dir, capture_output=True, text=True)
        if proc.returncode:
            print(f'warning: kernels not compiled at install time (the nodes compile them at their '
                  f'first start): {proc.stderr.strip().splitlines()[-1:]}', file=sys.stderr)
            return
        print(proc.stdout.strip())
        self.kernel_cache = sorted(str(p) for p in set(package.rglob('*.nb[ic]')) - before)

    def get_outputs(self):
        return super().get_outputs() + list(getattr(self, 'kernel_cache', []))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    cmdclass={'install_lib': install_lib_and_kernels},
    zip_safe=True,
    maintainer='gyrocompass_ros developers',
    maintainer_email='gyrocompass_ros@example.com',
    description='Simulated gimballed inertial platform and its azimuth alignment by analytic gyrocompassing.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'platform_simulator = gyrocompass_ros.nodes.platform_simulator:main',
            'imu_simulator = gyrocompass_ros.nodes.imu_simulator:main',
            'alignment = gyrocompass_ros.nodes.alignment:main',
            'recorder = gyrocompass_ros.nodes.recorder:main',
            'player = gyrocompass_ros.nodes.player:main',
            'analyze = gyrocompass_ros.analysis.cli.analyze:main',
            'observability = gyrocompass_ros.analysis.cli.observability:main',
            'montecarlo = gyrocompass_ros.analysis.cli.montecarlo:main',
            'limit = gyrocompass_ros.analysis.cli.limit:main',
            'plan = gyrocompass_ros.analysis.cli.plan:main',
            'gyrocompass_demo = gyrocompass_ros.main_job.cli:main',
            'recover = gyrocompass_ros.bag.recover_cli:main',
        ],
    },
)
