"""Strapdown gyrocompassing: simulated parked IMU + alignment on its IMU input (+ MCAP recorder).

    ros2 launch gyrocompass_ros strapdown.launch.py                       # navigation grade, 1x
    ros2 launch gyrocompass_ros strapdown.launch.py grade:=tactical method:=strapdown_coarse \
        real_time_factor:=50.0 duration_s:=300.0 namespace:=sd record:=false

``grade`` picks the params file ``config/strapdown_<grade>.yaml`` (navigation, tactical, mems; every
node reads it: the IMU model, the estimator and the rotation schedule carry the same names), or
``params_file`` names another.  The simulator publishes /clock; the alignment (``input: imu``) and
the recorder run on simulation time.  With ``turntable:=true`` (default) the IMU sits on a
turntable that the alignment commands through ``turntable/rotate``; with ``false`` the simulator
turns the vehicle on its own schedule and the alignment, finding no turntable, says when to turn
and sees the turn from the gyros.

A consistent run: the simulator holds at t = 0 (``wait_for_subscribers``) until the alignment and,
with ``record:=true``, the recorder subscribe to ``imu/data_raw`` and every subscription on its
topics is matched, so both see the first sample and the bag starts at t = 0.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'gyrocompass_ros'
GRADES = ['navigation', 'tactical', 'mems']
METHODS = ['strapdown_kalman', 'strapdown_coarse']
# what the recorder records (gyrocompass_ros.contract.STRAPDOWN_TOPICS; relative names take the namespace)
TOPICS = ['/clock', 'imu/data_raw', 'sim/truth/heading', 'alignment/heading', 'alignment/heading_deg',
          'alignment/gyro_drift', '/diagnostics']
QUEUE = 40000          # history of the IMU topic at both ends: 4 s of wall time at 200 Hz and 50x


def generate_launch_description() -> LaunchDescription:
    grade = LaunchConfiguration('grade')
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    record = LaunchConfiguration('record')
    sim_time = {'use_sim_time': True}
    subscribers = PythonExpression(["2 if '", record, "'.lower() in ('true', '1') else 1"])
    return LaunchDescription([
        DeclareLaunchArgument('grade', default_value='navigation', choices=GRADES,
                              description='IMU grade: config/strapdown_<grade>.yaml'),
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([
                FindPackageShare(PACKAGE), 'config',
                PythonExpression(["'strapdown_' + '", grade, "' + '.yaml'"])]),
            description='parameters for every node (default: the grade file)'),
        DeclareLaunchArgument('method', default_value='strapdown_kalman', choices=METHODS,
                              description='alignment method (overrides the params file)'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of all nodes and topics'),
        DeclareLaunchArgument('real_time_factor', default_value='1.0',
                              description='simulated seconds per wall-clock second'),
        DeclareLaunchArgument('duration_s', default_value='0.0',
                              description='simulator stops at this simulation time, 0 = never'),
        DeclareLaunchArgument('turntable', default_value='true',
                              description='the IMU on a turntable the alignment commands '
                                          '(false: the vehicle turned by hand)'),
        DeclareLaunchArgument('record', default_value='true', description='record to MCAP with the recorder'),
        Node(
            package=PACKAGE, executable='imu_simulator', name='imu_simulator', namespace=namespace,
            output='screen', parameters=[params_file, {
                'real_time_factor': ParameterValue(LaunchConfiguration('real_time_factor'), value_type=float),
                'duration_s': ParameterValue(LaunchConfiguration('duration_s'), value_type=float),
                'turntable': ParameterValue(LaunchConfiguration('turntable'), value_type=bool),
                'wait_for_subscribers': ParameterValue(subscribers, value_type=int),
                'qos_depth': QUEUE,
            }]),
        Node(
            package=PACKAGE, executable='alignment', name='alignment', namespace=namespace, output='screen',
            parameters=[params_file, sim_time, {'input': 'imu', 'method': LaunchConfiguration('method'),
                                                'qos_depth': QUEUE}]),
        Node(
            package=PACKAGE, executable='recorder', name='recorder', namespace=namespace, output='screen',
            parameters=[params_file, sim_time, {'topics': TOPICS, 'queue_depth': QUEUE, 'take_batch': 2000}],
            condition=IfCondition(record)),
    ])
