"""ament_python package gyrocompass_ros (layout of the `ros2 pkg create` template)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'gyrocompass_ros'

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
    zip_safe=True,
    maintainer='gyrocompass_ros developers',
    maintainer_email='gyrocompass_ros@example.com',
    description='Simulated gimballed inertial platform and its azimuth alignment by analytic gyrocompassing.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'platform_simulator = gyrocompass_ros.nodes.platform_simulator:main',
            'alignment = gyrocompass_ros.nodes.alignment:main',
            'recorder = gyrocompass_ros.nodes.recorder:main',
            'player = gyrocompass_ros.nodes.player:main',
            'analyze = gyrocompass_ros.analysis.analyze:main',
            'observability = gyrocompass_ros.analysis.observability_cli:main',
            'montecarlo = gyrocompass_ros.analysis.montecarlo:main',
            'limit = gyrocompass_ros.analysis.limit_cli:main',
            'plan = gyrocompass_ros.analysis.plan_cli:main',
            'gyrocompass_demo = gyrocompass_ros.main_job.cli:main',
            'recover = gyrocompass_ros.bag.recover_cli:main',
        ],
    },
)
