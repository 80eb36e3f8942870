"""The nodes' own options, as schemas (no rclpy), and the schemas each node declares.

:data:`NODE_SCHEMAS` is every node's parameters by executable name: what a node declares
(its ``SCHEMAS``), what ``--help`` lists and what
:func:`~gyrocompass_ros.nodes.ros_params.known_parameters` knows, without importing a node
(the alignment node's options are :class:`~gyrocompass_ros.core.params.AlignmentNodeParams`,
which the session reads).  A new node adds its entry here.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..contract import IMU_FRAME, IMU_QOS_DEPTH, QOS_DEPTH, VEHICLE_FRAME
from ..core.params import AlignmentNodeParams, AlignmentParams, PlatformParams
from ..core.schema import Schema, param
from ..core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from ..core.strapdown.session import ImuInputParams

# the MCAP chunk compressions bag.writer knows (bag.writer.COMPRESSIONS; not imported here:
# it loads mcap and rosbags, which a node that does not write bags has no need of)
COMPRESSIONS = ('none', 'zstd', 'lz4')


def number(default: float, unit: str, description: str, **bounds):
    """A float schema field that also takes an integer (``-p split_duration_s:=600``)."""
    f = param(default, unit, description, **bounds)
    return dataclasses.field(default=default, metadata={**f.metadata, 'int_as_float': True})


@dataclass(frozen=True)
class SimulatorNodeParams(Schema):
    """Parameters of the simulator node itself (pacing, clock, QoS)."""
    real_time_factor: float = param(1.0, '1', 'simulated seconds per wall-clock second',
                                    min=1e-3, max=1e5)
    publish_clock: bool = param(True, '', 'publish simulation time on /clock', read_only=True)
    duration_s: float = param(0.0, 's', 'stop stepping at this simulation time; 0 runs forever',
                              min=0.0, max=1e7)
    wait_for_subscribers: int = param(0, '1', 'hold at t = 0 until this many subscriptions match '
                                      'platform/integrator_velocity and every subscription the '
                                      'graph shows on any of the published topics is matched',
                                      min=0, max=100, read_only=True)
    wait_settle_s: float = param(1.0, 's', 'with wait_for_subscribers: the wall time for which '
                                 'all subscriptions must have stayed matched before t = 0 is '
                                 'published (a subscriber creates its subscriptions one by one)',
                                 min=0.0, max=60.0, read_only=True)
    qos_depth: int = param(QOS_DEPTH, '1', 'history depth of the reliable publishers; a subscriber may '
                           'fall this many steps behind without loss (use the same depth)',
                           min=1, max=1000000, read_only=True)


@dataclass(frozen=True)
class RecorderParams(Schema):
    """Parameters of the recorder node."""
    output_dir: str = param('', '', "bag directory to create (never overwritten); '' = "
                            'bags/rec_YYYYmmdd_HHMMSS under the current directory', read_only=True)
    topics: tuple = param((), '', 'topics to record; empty = every contract topic that appears',
                          read_only=True)
    compression: str = param('none', '', 'MCAP chunk compression', choices=COMPRESSIONS,
                             read_only=True)
    split_size_mb: float = number(0.0, 'MiB', 'start a new file at this size; 0 never splits',
                                  min=0.0, max=1e6)
    split_duration_s: float = number(0.0, 's', 'start a new file once its messages span this '
                                     'much time; 0 never splits', min=0.0, max=1e7)
    flush_period_s: float = number(0.5, 's', 'longest wall time a received message stays in '
                                   'memory (what a SIGKILL can lose)', min=0.01, max=60.0)
    discovery_period_s: float = number(0.5, 's', 'wall period of the search for topics not yet '
                                       'recorded', min=0.01, max=60.0)
    queue_depth: int = param(1000, '1', 'history depth of each subscription', min=1, max=1000000)
    take_batch: int = param(1, '1', 'messages of a topic written per executor callback: 1 stamps each '
                            'with the node clock at its own callback; more also takes the ones waiting '
                            'behind it, stamped alike (for topics of thousands a second, e.g. an IMU: one '
                            'executor round per batch; on sim time their receive times may then lag the '
                            '/clock not yet taken)', min=1, max=100000, read_only=True)


@dataclass(frozen=True)
class PlayerParams(Schema):
    """Parameters of the player node."""
    bag: str = param('', '', 'bag directory or .mcap file to play (required)', read_only=True)
    rate: float = number(1.0, '1', 'playback speed factor (2.0 plays twice as fast)',
                         min=1e-3, max=1e4)
    publish_clock: bool = param(False, '', "publish /clock with the bag's time",
                                read_only=True)
    clock_rate_hz: float = number(100.0, 'Hz', 'rate of /clock between bag messages',
                                  min=0.1, max=1000.0)
    start_offset_s: float = number(0.0, 's', "skip this much of the bag's beginning",
                                   min=0.0, max=1e7)
    loop: bool = param(False, '', 'start again at the end instead of stopping', read_only=True)
    topics: tuple = param((), '', 'replay only these topics; empty = all', read_only=True)
    wait_for_subscribers: int = param(0, '1', 'hold playback until this many subscriptions, '
                                      'summed over the replayed topics and /clock, are matched',
                                      min=0, max=10000, read_only=True)


COVARIANCES = ('grade', 'zeros', 'none')     # the IMU simulator's covariance fields


@dataclass(frozen=True)
class ImuSimulatorNodeParams(Schema):
    """Parameters of the IMU simulator node itself (pacing, clock, turntable, message form)."""
    real_time_factor: float = param(1.0, '1', 'simulated seconds per wall-clock second', min=1e-3, max=1e5)
    publish_clock: bool = param(True, '', 'publish simulation time on /clock', read_only=True)
    clock_period_s: float = param(0.1, 's', 'simulation time between two /clock messages (the IMU '
                                  "messages carry their own stamps; /clock only runs the subscribers' "
                                  'sim-time clocks, and at 0.02 s and 100x it was 5,000 messages a second)',
                                  min=1e-4, max=10.0, read_only=True)
    truth_period_s: float = param(0.1, 's', 'simulation time between two sim/truth/heading messages',
                                  min=1e-3, max=60.0, read_only=True)
    duration_s: float = param(0.0, 's', 'stop at this simulation time; 0 runs forever', min=0.0, max=1e7)
    wait_for_subscribers: int = param(0, '1', 'hold at t = 0 until this many subscriptions match '
                                      'imu/data_raw and every subscription on the published topics is '
                                      'matched', min=0, max=100, read_only=True)
    wait_settle_s: float = param(1.0, 's', 'with wait_for_subscribers: how long all must have stayed matched',
                                 min=0.0, max=60.0, read_only=True)
    turntable: bool = param(True, '', 'the IMU sits on a turntable: rotations only when turntable/rotate is '
                            'called (the rotation_* schedule is off); false: the schedule runs (the vehicle '
                            'turned by hand) and there is no turntable/rotate', read_only=True)
    imu_frame_id: str = param(IMU_FRAME, '', 'frame_id of imu/data_raw', read_only=True)
    covariance: str = param('grade', '', "covariance fields of imu/data_raw: 'grade' (from the noise "
                            "parameters), 'zeros' (unknown) or 'none' (-1: not provided)",
                            choices=COVARIANCES, read_only=True)
    qos_depth: int = param(IMU_QOS_DEPTH, '1', 'history depth of the reliable publishers (subscribe with as '
                           'much)', min=1, max=1000000, read_only=True)


@dataclass(frozen=True)
class StrapdownNodeParams(Schema):
    """The alignment node's ROS options for the strapdown input (names as the platform input's)."""
    frame_id: str = param(VEHICLE_FRAME, '', 'frame_id of alignment/heading (the vehicle)', read_only=True)
    qos_depth: int = param(IMU_QOS_DEPTH, '1', 'history depth of the IMU subscription (messages it may fall '
                           'behind without loss)', min=1, max=1000000, read_only=True)
    stale_wall_timeout_s: float = param(5.0, 's', 'imu/data_raw is stale after this much wall-clock time '
                                        'without a usable message', min=0.0, min_open=True, max=3600.0)
    diagnostics_period_s: float = param(1.0, 's', 'period of /diagnostics in node-clock time', min=0.01,
                                        max=3600.0)


NODE_SCHEMAS = {
    'platform_simulator': (PlatformParams, SimulatorNodeParams),
    'alignment': (AlignmentParams, AlignmentNodeParams),
    'recorder': (RecorderParams,),
    'player': (PlayerParams,),
    'imu_simulator': (StrapdownParams, ImuSimulatorNodeParams),
    'alignment (input imu)': (StrapdownAlignmentParams, ImuInputParams, StrapdownNodeParams),
}
