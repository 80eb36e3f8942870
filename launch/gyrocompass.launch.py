"""Simulated platform + azimuth alignment (+ MCAP recorder), all reading one params file.

    ros2 launch gyrocompass_ros gyrocompass.launch.py
    ros2 launch gyrocompass_ros gyrocompass.launch.py \
        params_file:=$(ros2 pkg prefix gyrocompass_ros)/share/gyrocompass_ros/config/paper.yaml \
        real_time_factor:=20.0 duration_s:=900.0 namespace:=gc record:=false

The simulator publishes /clock; the alignment and the recorder run on simulation time
(``use_sim_time``) so their stamps and timers follow it at any real-time factor.

A consistent run: the simulator holds at t = 0 (``wait_for_subscribers``) until the
alignment node and, with ``record:=true``, the recorder have subscribed and every
subscription on each of its topics is matched, so every node started here sees the
first sample (and the bag starts at t = 0).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'gyrocompass_ros'


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    record = LaunchConfiguration('record')
    sim_time = {'use_sim_time': True}
    # the velocity topic's subscribers to wait for: the alignment, and the recorder
    subscribers = PythonExpression(["2 if '", record, "'.lower() in ('true', '1') else 1"])
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', 'default.yaml']),
            description='parameters for every node (config/default.yaml or config/paper.yaml)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of all nodes and topics'),
        DeclareLaunchArgument(
            'real_time_factor', default_value='1.0',
            description='simulated seconds per wall-clock second (overrides the params file)'),
        DeclareLaunchArgument(
            'duration_s', default_value='0.0',
            description='simulator stops at this simulation time, 0 = never (overrides the params file)'),
        DeclareLaunchArgument('record', default_value='true',
                              description='record all topics to MCAP with the recorder node'),
        DeclareLaunchArgument(
            'method', default_value='kalman_two_position',
            choices=['double', 'kalman', 'kalman_two_position', 'single'],
            description='alignment method (overrides the params file)'),
        Node(
            package=PACKAGE, executable='platform_simulator', name='platform_simulator',
            namespace=namespace, output='screen',
            parameters=[params_file, {
                'real_time_factor': ParameterValue(LaunchConfiguration('real_time_factor'),
                                                   value_type=float),
                'duration_s': ParameterValue(LaunchConfiguration('duration_s'), value_type=float),
                'wait_for_subscribers': ParameterValue(subscribers, value_type=int),
            }]),
        Node(
            package=PACKAGE, executable='alignment', name='alignment',
            namespace=namespace, output='screen', parameters=[params_file, sim_time, {
                'method': LaunchConfiguration('method')}]),
        Node(
            package=PACKAGE, executable='recorder', name='recorder',
            namespace=namespace, output='screen', parameters=[params_file, sim_time],
            condition=IfCondition(record)),
    ])
