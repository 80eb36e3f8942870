"""config/ekf_heading.yaml: a robot_localization recipe that fuses alignment/heading
(issue 13).  robot_localization is not installed here, so the file is checked against
the parameters robot_localization 3.x declares and against our own rates."""
import math
from pathlib import Path

import pytest
import yaml

from gyrocompass_ros.core.params import PlatformParams
from gyrocompass_ros.core.schema import load_yaml

REPO = Path(__file__).resolve().parents[2]
EKF = REPO / 'config' / 'ekf_heading.yaml'
NODE = 'ekf_filter_node'       # ekf_node's node name (robot_localization src/ekf_node.cpp)
STATE = ('x', 'y', 'z', 'roll', 'pitch', 'yaw', 'vx', 'vy', 'vz', 'vroll', 'vpitch', 'vyaw',
         'ax', 'ay', 'az')     # filter_common.hpp, STATE_SIZE = 15

# Every parameter robot_localization 3.6.0 declares in RosFilter<T>::loadParams
# (cra-ros-pkg/robot_localization, branch ros2, src/ros_filter.cpp: declare_parameter
# calls; the per-sensor names are imu<N> + suffix), plus rclcpp's use_sim_time.
RL_GLOBAL = {
    'use_sim_time', 'print_diagnostics', 'gravitational_acceleration', 'debug',
    'debug_out_file', 'map_frame', 'odom_frame', 'base_link_frame', 'base_link_frame_output',
    'world_frame', 'tf_prefix', 'publish_tf', 'publish_acceleration',
    'permit_corrected_publication', 'transform_time_offset', 'transform_timeout',
    'frequency', 'predict_to_current_time', 'sensor_timeout', 'two_d_mode',
    'smooth_lagged_data', 'history_length', 'reset_on_time_jump', 'use_control',
    'stamped_control', 'control_timeout', 'control_config', 'acceleration_limits',
    'acceleration_gains', 'deceleration_limits', 'deceleration_gains',
    'dynamic_process_noise_covariance', 'initial_state', 'disabled_at_startup',
    'process_noise_covariance', 'initial_estimate_covariance',
}
RL_IMU_SUFFIXES = {'', '_config', '_differential', '_relative', '_pose_rejection_threshold',
                   '_twist_rejection_threshold', '_linear_acceleration_rejection_threshold',
                   '_remove_gravitational_acceleration', '_queue_size'}


def section():
    doc = yaml.safe_load(EKF.read_text())
    assert set(doc) == {NODE}, 'one section, the ekf node (not /**: our nodes would see it)'
    return doc[NODE]['ros__parameters']


def test_is_valid_ros_parameter_yaml():
    params = section()
    for name, value in params.items():
        assert isinstance(name, str) and not isinstance(value, dict), name
        if isinstance(value, list):      # ROS arrays are homogeneous
            assert len({type(v) for v in value}) == 1, name
    assert load_yaml(EKF, NODE) == params


def test_every_key_is_one_robot_localization_declares():
    imu_keys = {f'imu0{s}' for s in RL_IMU_SUFFIXES}
    unknown = set(section()) - RL_GLOBAL - imu_keys
    assert not unknown


def test_fuses_absolute_yaw_only():
    p = section()
    assert p['imu0'] == 'alignment/heading'
    assert [STATE[i] for i, on in enumerate(p['imu0_config']) if on] == ['yaw']
    assert p['imu0_relative'] is False and p['imu0_differential'] is False
    assert p['two_d_mode'] is True and p['world_frame'] == p['odom_frame'] == 'odom'
    assert p['base_link_frame'] == 'base_link'          # our alignment/heading frame_id
    assert len(p['process_noise_covariance']) == len(STATE)
    assert len(p['initial_estimate_covariance']) == len(STATE)


def test_timeout_and_rate_agree_with_our_heading_period():
    """A heading every step_s (config/paper.yaml, config/default.yaml): the filter must
    not time out between two of them (it did with the default 1/frequency), and it
    outputs at least once per heading."""
    p = section()
    for config in ('paper.yaml', 'default.yaml'):
        step = float(load_yaml(REPO / 'config' / config, 'alignment').get(
            'step_s', PlatformParams().step_s))
        assert p['sensor_timeout'] >= 2 * step - 1e-12, config     # one lost heading is no gap
        assert p['frequency'] * step >= 1.0 - 1e-12, config
    assert p['use_sim_time'] is True                               # our stamps are /clock


def test_process_noise_holds_an_aligned_heading():
    """Over a 60 s re-alignment (ours at pi^2, no information) an aligned 0.03 deg stays
    below 0.1 deg; robot_localization's default (0.06 rad^2/s) would reach 47 deg."""
    p = section()
    q_yaw = p['process_noise_covariance'][STATE.index('yaw')]
    q_vyaw = p['process_noise_covariance'][STATE.index('vyaw')]
    t = 60.0
    variance = math.radians(0.03) ** 2 + q_yaw * t + q_vyaw * t ** 3 / 3
    assert math.degrees(math.sqrt(variance)) < 0.1
    assert p['initial_estimate_covariance'][STATE.index('yaw')] == \
        pytest.approx(math.pi ** 2)
