"""The bag layer and the recorder node: record over DDS, read back two independent ways."""
import datetime
import glob

import pytest
import yaml

from conftest import create_matched_publisher, spin_until

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from gyrocompass_ros.bag import BagError, BagReader, BagWriter, recover_bag  # noqa: E402
from gyrocompass_ros.nodes.recorder import Recorder, default_output_dir  # noqa: E402

pytestmark = pytest.mark.ros

SENSOR_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# contract topic -> (type, QoS, publish every n-th round); the nodes of a test share a
# private namespace (conftest.private_ns), so the bag has e.g. /test_1a2b/platform/tilt.
TOPICS = {
    'platform/tilt': (Vector3Stamped, SENSOR_QOS, 1),
    'platform/integrator_velocity': (Vector3Stamped, SENSOR_QOS, 1),
    'platform/gimbal': (JointState, SENSOR_QOS, 2),
    'alignment/heading': (Imu, LATCHED_QOS, 5),
    'alignment/heading_deg': (Float64, LATCHED_QOS, 5),
    '/diagnostics': (DiagnosticArray, SENSOR_QOS, 10),
}
T0_NS = 1_700_000_000 * 10**9
STEP_NS = 10_000_000
VECTOR3 = 'geometry_msgs/msg/Vector3Stamped'


def stamp_ns(i):
    return T0_NS + i * STEP_NS


def make_message(topic, i):
    """The i-th message of a topic: values and stamp are functions of i."""
    kind = TOPICS[topic][0]
    msg = kind()
    if kind is Float64:
        msg.data = 0.5 * i
        return msg
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns(i), 10**9)
    msg.header.frame_id = 'platform'
    if kind is Vector3Stamped:
        sign = -1.0 if 'velocity' in topic else 1.0
        msg.vector.x, msg.vector.y, msg.vector.z = sign * i, 2.0 * i, 1e-6 * i
    elif kind is JointState:
        msg.name, msg.position, msg.velocity = ['azimuth'], [0.001 * i], [0.0]
    elif kind is Imu:
        msg.orientation.z, msg.orientation.w = 0.0, 1.0
        msg.orientation_covariance[8] = 1e-4 * i
    elif kind is DiagnosticArray:
        msg.status = [DiagnosticStatus(name='alignment', message=f'round {i}')]
    return msg


def expected_indices(topic, rounds):
    return [i for i in range(rounds) if i % TOPICS[topic][2] == 0]


class ContractPublisher(Node):
    """Publishes the contract topics with the contract's QoS and known contents."""

    def __init__(self, context, names, topics=TOPICS):
        super().__init__('contract_publisher', context=context, **names)
        self.pubs, self.matched = {}, {}
        for topic in topics:
            kind, qos, _ = TOPICS[topic]
            self.pubs[topic], self.matched[topic] = create_matched_publisher(
                self, kind, topic, qos)
        self.full_names = {t: self.resolve_topic_name(t) for t in topics}

    def all_matched(self):
        return all(m.count >= 1 for m in self.matched.values())

    def publish_round(self, i):
        n = 0
        for topic, pub in self.pubs.items():
            if i % TOPICS[topic][2] == 0:
                pub.publish(make_message(topic, i))
                n += 1
        return n


def record(ros_context, executor, names, out, rounds, topics=TOPICS, **params):
    """Record `rounds` rounds of the contract topics through a Recorder.

    Returns the recorder and the publisher node, whose ``full_names`` maps each
    contract topic to its name in the bag.
    """
    source = ContractPublisher(ros_context, names, topics)
    overrides = [Parameter('output_dir', value=str(out))]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    recorder = Recorder(context=ros_context, parameter_overrides=overrides, **names)
    executor.add_node(source)
    executor.add_node(recorder)
    assert spin_until(executor, lambda: set(recorder.recorded_topics)
                      >= set(source.full_names.values()) and source.all_matched(), 15), \
        recorder.recorded_topics
    published = 0
    for i in range(rounds):
        published += source.publish_round(i)
        # Latched topics keep one sample: let the recorder take each round.
        assert spin_until(executor, lambda: recorder.message_count == published, 10), \
            (published, recorder.topic_counts)
    recorder.close()
    return recorder, source


@pytest.fixture
def contract_bag(ros_context, executor, private_ns, tmp_path):
    """A bag of 200 rounds (600 messages) recorded without compression.

    Returns its path, the recorder, the bag name of each contract topic and the type
    hash its publisher announced.
    """
    recorder, source = record(ros_context, executor, private_ns, tmp_path / 'bag', 200)
    names = source.full_names
    hashes = {t: str(source.get_publishers_info_by_topic(names[t])[0].topic_type_hash)
              for t in TOPICS}
    return tmp_path / 'bag', recorder, names, hashes


def test_rosbags_reads_back_every_message(contract_bag):
    path, recorder, names, _ = contract_bag
    contract = {full: t for t, full in names.items()}
    with BagReader(path) as bag:
        assert bag.message_count == recorder.message_count == 600
        assert {contract[t]: m.message_count for t, m in bag.topics.items()} == \
            {t: len(expected_indices(t, 200)) for t in TOPICS}
        assert bag.topics[names['platform/gimbal']].msgtype == 'sensor_msgs/msg/JointState'
        got = {t: [] for t in TOPICS}
        times = [m.timestamp_ns for m in bag.messages()]
        for topic, msgtype, t_ns, msg in bag.decoded_messages():
            got[contract[topic]].append(msg)
    assert times == sorted(times) and bag.start_ns == times[0] and bag.end_ns == times[-1]
    tilt = got['platform/tilt']
    assert [m.vector.x for m in tilt] == [float(i) for i in range(200)]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in tilt] == \
        [stamp_ns(i) for i in range(200)]
    assert [m.vector.x for m in got['platform/integrator_velocity']] == \
        [-float(i) for i in range(200)]
    assert [m.position[0] for m in got['platform/gimbal']] == \
        pytest.approx([0.001 * i for i in expected_indices('platform/gimbal', 200)])
    assert [m.data for m in got['alignment/heading_deg']] == \
        [0.5 * i for i in expected_indices('alignment/heading_deg', 200)]
    assert got['/diagnostics'][-1].status[0].message == 'round 190'


def test_mcap_reader_agrees_with_rosbags(contract_bag):
    path, _, names, _ = contract_bag
    with BagReader(path) as bag:
        via_rosbags = [(m.topic, m.timestamp_ns, m.rawdata) for m in bag.messages()]
    via_mcap = []
    for file in sorted(glob.glob(str(path / '*.mcap'))):
        with open(file, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == 'ros2'
            for schema, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=True):
                assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
                via_mcap.append((channel.topic, message.log_time, message.data))
                if channel.topic == names['platform/tilt']:
                    i = round(decoded.vector.x)
                    assert decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec \
                        == stamp_ns(i) and decoded.vector.y == 2.0 * i
    assert via_mcap == via_rosbags


def test_metadata_yaml_is_rosbag2_version_9(contract_bag):
    path, _, names, hashes = contract_bag
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['bag_0.mcap'] == [f['path'] for f in info['files']]
    assert info['message_count'] == 600 == info['files'][0]['message_count']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(names.values())
    for name, full in names.items():
        meta = topics[full]['topic_metadata']
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == hashes[name]
        assert meta['type_description_hash'].startswith('RIHS01_')
        [qos] = meta['offered_qos_profiles']
        assert qos['reliability'] == 'reliable'
        assert qos['durability'] == ('transient_local' if 'alignment' in name else 'volatile')
        assert qos['deadline'] == {'sec': 9223372036, 'nsec': 854775807}   # infinite
    # The MCAP channels carry the same QoS and hash, as rosbag2 writes them.
    with open(path / 'bag_0.mcap', 'rb') as f:
        channels = make_reader(f).get_summary().channels.values()
    for channel in channels:
        meta = topics[channel.topic]['topic_metadata']
        assert channel.metadata['topic_type_hash'] == meta['type_description_hash']
        assert yaml.safe_load(channel.metadata['offered_qos_profiles']) == \
            meta['offered_qos_profiles']


def test_latched_topic_published_before_recording_is_recorded(ros_context, executor,
                                                              private_ns, tmp_path):
    source = ContractPublisher(ros_context, private_ns, ['alignment/heading_deg'])
    source.publish_round(0)
    recorder = Recorder(context=ros_context, parameter_overrides=[
        Parameter('output_dir', value=str(tmp_path / 'bag'))], **private_ns)
    executor.add_node(source)
    executor.add_node(recorder)
    assert spin_until(executor, lambda: recorder.message_count == 1, 15)
    recorder.close()
    with BagReader(tmp_path / 'bag') as bag:
        [(_, _, _, msg)] = list(bag.decoded_messages())
    assert msg.data == 0.0


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_compressed_chunks_round_trip(ros_context, executor, private_ns, tmp_path,
                                      compression):
    _, source = record(ros_context, executor, private_ns, tmp_path / 'bag', 100,
                       compression=compression)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert chunks and {c.compression for c in chunks} == {compression}
    assert sum(c.compressed_size for c in chunks) < sum(c.uncompressed_size for c in chunks)
    with BagReader(tmp_path / 'bag') as bag:
        tilt = [m.vector.x for *_, m in
                bag.decoded_messages([source.full_names['platform/tilt']])]
    assert tilt == [float(i) for i in range(100)]


def test_split_by_size_lists_every_file(ros_context, executor, private_ns, tmp_path):
    _, source = record(ros_context, executor, private_ns, tmp_path / 'bag', 300,
                       split_size_mb=0.01)
    path = tmp_path / 'bag'
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    files = sorted(p.name for p in path.glob('*.mcap'))
    assert len(files) >= 3
    assert sorted(info['relative_file_paths']) == files
    assert [f['path'] for f in info['files']] == info['relative_file_paths']
    assert sum(f['message_count'] for f in info['files']) == info['message_count'] == 900
    for earlier, later in zip(info['files'], info['files'][1:]):
        end = (earlier['starting_time']['nanoseconds_since_epoch']
               + earlier['duration']['nanoseconds'])
        assert end <= later['starting_time']['nanoseconds_since_epoch']
    with BagReader(path) as bag:
        tilt = [m.vector.x for *_, m in
                bag.decoded_messages([source.full_names['platform/tilt']])]
    assert tilt == [float(i) for i in range(300)]


def test_recorder_stamps_with_sim_time(ros_context, executor, private_ns, tmp_path):
    clock_node = Node('clock_source', context=ros_context, **private_ns)
    clock_pub, clock_matched = create_matched_publisher(clock_node, Clock, '/clock', 10)
    source = ContractPublisher(ros_context, private_ns, ['platform/tilt'])
    recorder = Recorder(context=ros_context, parameter_overrides=[
        Parameter('output_dir', value=str(tmp_path / 'bag')),
        Parameter('topics', value=['platform/tilt']),
        Parameter('use_sim_time', value=True)], **private_ns)
    for node in (clock_node, source, recorder):
        executor.add_node(node)
    assert spin_until(executor, lambda: clock_matched.count >= 1 and source.all_matched(), 15)
    for i in range(5):
        clock_pub.publish(Clock(clock=make_message('platform/tilt', 100 * i).header.stamp))
        assert spin_until(executor, lambda: recorder.get_clock().now().nanoseconds
                          == stamp_ns(100 * i), 10)
        source.publish_round(i)
        assert spin_until(executor, lambda: recorder.message_count == i + 1, 10)
    recorder.close()
    with BagReader(tmp_path / 'bag') as bag:
        assert [m.timestamp_ns for m in bag.messages()] == [stamp_ns(100 * i) for i in range(5)]


def test_recorder_on_sim_time_finds_topics_before_any_clock(ros_context, executor, private_ns, tmp_path):
    """Discovery runs on wall time: a simulator waiting for subscribers sends no /clock."""
    recorder = Recorder(context=ros_context, parameter_overrides=[
        Parameter('output_dir', value=str(tmp_path / 'bag')),
        Parameter('use_sim_time', value=True)], **private_ns)
    executor.add_node(recorder)
    executor.spin_once(timeout_sec=0.05)
    source = ContractPublisher(ros_context, private_ns, ['platform/tilt'])   # appears later
    executor.add_node(source)
    assert spin_until(executor, source.all_matched, 15), 'recorder never subscribed without /clock'
    recorder.close()


def test_default_output_dir_is_fresh_and_timestamped(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    now = datetime.datetime(2024, 5, 17, 13, 4, 5)
    first = default_output_dir(now)
    assert first == tmp_path / 'bags' / 'rec_20240517_130405'
    first.mkdir(parents=True)
    assert default_output_dir(now) == tmp_path / 'bags' / 'rec_20240517_130405_1'


# -- the bag layer alone -----------------------------------------------------------------

def write_tilt_bag(path, n, **kwargs):
    with BagWriter(path, **kwargs) as writer:
        writer.add_topic('/platform/tilt', VECTOR3)
        for i in range(n):
            writer.write('/platform/tilt', stamp_ns(i),
                         serialize_message(make_message('platform/tilt', i)))
    return writer


def test_writer_splits_by_message_time(tmp_path):
    writer = write_tilt_bag(tmp_path / 'bag', 100, split_duration_ns=25 * STEP_NS)
    assert [p.name for p in writer.files] == [f'bag_{k}.mcap' for k in range(4)]
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    assert [f['message_count'] for f in info['rosbag2_bagfile_information']['files']] == \
        [25] * 4


def test_writer_write_many_is_write_for_each(tmp_path):
    """A batch of one topic at one receive time is the bag its messages written one by one make,
    publish times included; with splitting on it goes one by one (a split may fall inside)."""
    data = [serialize_message(make_message('platform/tilt', i)) for i in range(50)]
    published = [stamp_ns(i) for i in range(50)]

    def bag(path, batched, **kwargs):
        with BagWriter(path, **kwargs) as writer:
            writer.add_topic('/platform/tilt', VECTOR3)
            for start in (0, 20):
                stop = start + 20 if start == 0 else 50
                now = stamp_ns(stop)
                if batched:
                    writer.write_many('/platform/tilt', now, data[start:stop], published[start:stop])
                else:
                    for d, p in zip(data[start:stop], published[start:stop]):
                        writer.write('/platform/tilt', now, d, p)
            writer.write_many('/platform/tilt', stamp_ns(60), [], [])
        out = []
        for f in sorted(glob.glob(str(path / '*.mcap'))):
            with open(f, 'rb') as stream:
                out += [(m.log_time, m.publish_time, m.data)
                        for _, _, m in make_reader(stream).iter_messages()]
        text = (path / 'metadata.yaml').read_text().replace(path.name, 'bag')
        return out, yaml.safe_load(text)['rosbag2_bagfile_information']

    one, info_one = bag(tmp_path / 'one', False)
    many, info_many = bag(tmp_path / 'many', True)
    assert many == one and len(many) == 50
    assert [m[1] for m in many] == published
    assert info_many['message_count'] == 50 and info_many == info_one
    split, info = bag(tmp_path / 'split', True, split_duration_ns=25 * STEP_NS)
    assert split == one and len(info['files']) == 2
    with BagWriter(tmp_path / 'bad') as writer:
        writer.add_topic('/platform/tilt', VECTOR3)
        with pytest.raises(BagError, match='publish times'):
            writer.write_many('/platform/tilt', 0, data[:2], published[:1])
        with pytest.raises(BagError, match='was not added'):
            writer.write_many('/x', 0, data[:1], published[:1])


def test_writer_refuses_to_overwrite(tmp_path):
    (tmp_path / 'bag').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'bag')


def test_writer_rejects_bad_arguments(tmp_path):
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'a', compression='bz2')
    with BagWriter(tmp_path / 'b') as writer:
        with pytest.raises(BagError, match='unknown to the Jazzy typestore'):
            writer.add_topic('/x', 'my_msgs/msg/Nothing')
        with pytest.raises(BagError, match='was not added'):
            writer.write('/x', 0, b'')
        with pytest.raises(BagError, match='lacks'):
            writer.add_topic('/y', VECTOR3, offered_qos_profiles=[{'depth': 1}])


def test_reader_errors_are_one_line_bag_errors(tmp_path):
    write_tilt_bag(tmp_path / 'bag', 10)
    with pytest.raises(BagError, match='no such bag'):
        BagReader(tmp_path / 'nothing')
    with BagReader(tmp_path / 'bag') as bag:
        with pytest.raises(BagError, match='no topic /nope in the bag'):
            list(bag.messages(['/nope']))
    mcap = tmp_path / 'bag' / 'bag_0.mcap'
    mcap.write_bytes(mcap.read_bytes()[:-100])
    with pytest.raises(BagError, match='recover') as err:
        BagReader(mcap)
    assert '\n' not in str(err.value)
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='not finalised'):
        BagReader(tmp_path / 'bag')


def test_single_mcap_file_is_readable(tmp_path):
    write_tilt_bag(tmp_path / 'bag', 10, compression='lz4')
    with BagReader(tmp_path / 'bag' / 'bag_0.mcap') as bag:
        assert [m.timestamp_ns for m in bag.messages()] == [stamp_ns(i) for i in range(10)]


@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_recover_keeps_every_whole_chunk(tmp_path, compression):
    sizes = []
    with BagWriter(tmp_path / 'bag', compression=compression) as writer:
        writer.add_topic('/platform/tilt', VECTOR3)
        for i in range(300):
            writer.write('/platform/tilt', stamp_ns(i),
                         serialize_message(make_message('platform/tilt', i)))
            if i % 100 == 99:
                writer.flush()       # one chunk (and its message index) per 100 messages
                sizes.append(writer.files[0].stat().st_size)
    # A kill in the middle of writing the third chunk.
    mcap = tmp_path / 'bag' / 'bag_0.mcap'
    mcap.write_bytes(mcap.read_bytes()[:(sizes[1] + sizes[2]) // 2])
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    report = recover_bag(tmp_path / 'bag')
    assert report.output == tmp_path / 'bag_recovered'
    assert report.damaged_files == ['bag_0.mcap']
    assert report.message_count == 200 == report.topic_counts['/platform/tilt']
    with BagReader(report.output) as bag:
        assert bag.topics['/platform/tilt'].type_hash.startswith('RIHS01_')
        assert [m.vector.x for *_, m in bag.decoded_messages()] == \
            [float(i) for i in range(200)]


# ------------------------------------------------------------------ rosbag2 compatibility
# ros2 bag (rosbag2) is not installed here, so its reader's requirements are checked
# field by field, as read from ros2/rosbag2 (rolling, 2025):
#   rosbag2_storage/include/rosbag2_storage/yaml.hpp  convert<BagMetadata>::decode,
#       convert<TopicInformation/TopicMetadata/FileInformation>::decode (version 9)
#   rosbag2_storage/src/rosbag2_storage/qos.cpp  convert<rclcpp::QoS>::decode (v9: names)
#   rosbag2_storage_mcap/src/mcap_storage.cpp  read_metadata(): the "rosbag2" Metadata
#       record's "serialized_metadata", statistics().value(), each channel's schema,
#       messageEncoding, metadata "offered_qos_profiles" and "topic_type_hash".
BAG_KEYS = {'version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
            'topics_with_message_count', 'relative_file_paths', 'compression_format',
            'compression_mode', 'files', 'custom_data', 'ros_distro'}
TOPIC_KEYS = {'name', 'type', 'serialization_format', 'offered_qos_profiles',
              'type_description_hash'}
FILE_KEYS = {'path', 'starting_time', 'duration', 'message_count'}
QOS_POLICIES = {   # rmw_qos_*_policy_from_str
    'history': {'keep_last', 'keep_all', 'system_default', 'unknown'},
    'reliability': {'reliable', 'best_effort', 'system_default', 'best_available', 'unknown'},
    'durability': {'volatile', 'transient_local', 'system_default', 'best_available', 'unknown'},
    'liveliness': {'automatic', 'manual_by_topic', 'system_default', 'best_available', 'unknown'},
}
QOS_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def check_rosbag2_metadata(info):
    """Everything rosbag2's version-9 decoder reads, with the type it converts to."""
    assert BAG_KEYS <= set(info), BAG_KEYS - set(info)
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert isinstance(info['duration']['nanoseconds'], int)
    assert isinstance(info['starting_time']['nanoseconds_since_epoch'], int)
    assert isinstance(info['message_count'], int)
    assert all(isinstance(p, str) for p in info['relative_file_paths'])
    assert isinstance(info['compression_format'], str) and isinstance(info['compression_mode'], str)
    assert info['custom_data'] is None or all(
        isinstance(k, str) and isinstance(v, str) for k, v in info['custom_data'].items())
    assert isinstance(info['ros_distro'], str)
    for f in info['files']:
        assert FILE_KEYS <= set(f)
        assert isinstance(f['starting_time']['nanoseconds_since_epoch'], int)
        assert isinstance(f['duration']['nanoseconds'], int)
    for t in info['topics_with_message_count']:
        assert isinstance(t['message_count'], int)
        meta = t['topic_metadata']
        assert TOPIC_KEYS <= set(meta)
        assert meta['serialization_format'] == 'cdr'
        check_qos_profiles(meta['offered_qos_profiles'])


def check_qos_profiles(profiles):
    assert isinstance(profiles, list)      # v9: a YAML list, not a string
    for qos in profiles:
        for policy, names in QOS_POLICIES.items():
            assert qos[policy] in names, (policy, qos[policy])
        assert isinstance(qos['depth'], int)
        for d in QOS_DURATIONS:
            assert isinstance(qos[d]['sec'], int) and isinstance(qos[d]['nsec'], int)
        assert isinstance(qos['avoid_ros_namespace_conventions'], bool)


def test_bag_has_what_rosbag2_reads(contract_bag):
    path, _, names, hashes = contract_bag
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    check_rosbag2_metadata(info)
    with open(path / info['relative_file_paths'][0], 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == 'ros2'
        assert summary.statistics is not None                    # statistics().value()
        assert summary.statistics.message_count == info['message_count']
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas[channel.schema_id]          # "Could not find schema"
            assert schema.encoding == 'ros2msg' and schema.data
            assert channel.message_encoding == 'cdr'
            check_qos_profiles(yaml.safe_load(channel.metadata['offered_qos_profiles']))
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
            assert summary.statistics.channel_message_counts[channel_id] > 0
        assert {schema.name for schema in summary.schemas.values()} == \
            {m['topic_metadata']['type'] for m in info['topics_with_message_count']}
        [index] = [m for m in summary.metadata_indexes if m.name == 'rosbag2']
        [record] = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert index.length > 0
        check_rosbag2_metadata(yaml.safe_load(record.metadata['serialized_metadata']))
