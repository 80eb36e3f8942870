"""recover and the reader on damaged bags (issue 18): bounded lengths, skipping a bad chunk
and resynchronising on the next one, the report of what was lost, metadata's file list,
counts from the data.  The bag layer alone, no ROS runtime."""
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from gyrocompass_ros.bag import BagError, BagReader, BagWriter, recover_bag
from gyrocompass_ros.bag.scan import scan_mcap

REPO = Path(__file__).resolve().parents[2]
FLOAT64 = 'std_msgs/msg/Float64'
TOPICS = ('/a', '/b')
PER_CHUNK = 20          # messages per chunk (10 per topic)
CHUNKS = 8


def value(topic, i):
    return b'\x00\x01\x00\x00' + struct.pack('<d', i + (0.5 if topic == '/b' else 0.0))


def write_bag(path, compression='zstd', chunks=CHUNKS, finish=True):
    """A bag of ``chunks`` chunks; returns {chunk number (1-based): [(topic, time, data)]}."""
    writer = BagWriter(path, compression=compression)
    for topic in TOPICS:
        writer.add_topic(topic, FLOAT64)
    content = {}
    for k in range(chunks):
        content[k + 1] = []
        for i in range(k * PER_CHUNK // 2, (k + 1) * PER_CHUNK // 2):
            for topic in TOPICS:
                writer.write(topic, 1000 + i, value(topic, i))
                content[k + 1].append((topic, 1000 + i, value(topic, i)))
        writer.flush()
    if finish:
        writer.close()
    else:
        writer.abort()
    return content


def chunk_offsets(mcap):
    """Byte offsets of the chunk records, in file order."""
    data, pos, out = mcap.read_bytes(), 8, []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from('<BQ', data, pos)
        if op == 0x06:
            out.append(pos)
        if op in (0x0F, 0x02):
            break
        pos += 9 + length
    return out


def patch(path, offset, new):
    data = bytearray(path.read_bytes())
    data[offset:offset + len(new)] = new
    path.write_bytes(bytes(data))


def flip(path, offset, mask=0x40):
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))


def messages(bag):
    with BagReader(bag) as reader:
        return [(m.topic, m.timestamp_ns, m.rawdata) for m in reader.messages()]


def everything_but(content, *lost_chunks):
    return sorted(m for k, ms in content.items() if k not in lost_chunks for m in ms)


@pytest.fixture
def bag(tmp_path):
    path = tmp_path / 'bag'
    return path, write_bag(path)


@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_a_bad_chunk_is_skipped_and_the_rest_recovered(tmp_path, compression):
    path = tmp_path / 'bag'
    content = write_bag(path, compression)
    mcap = path / 'bag_0.mcap'
    third = chunk_offsets(mcap)[2]
    flip(mcap, third + 9 + 45)              # inside the third chunk's records: CRC or decompression
    with pytest.raises(BagError, match=r'corrupt bag \(bag_0.mcap: chunk 3 .*recover'):
        BagReader(path)
    report = recover_bag(path)
    assert sorted(messages(report.output)) == everything_but(content, 3)
    total = CHUNKS * PER_CHUNK
    assert (report.message_count, report.expected_count) == (total - PER_CHUNK, total)
    [loss] = report.losses
    assert loss.startswith(f'chunk 3 (byte {third}) of bag_0.mcap unreadable ({PER_CHUNK} messages)')
    assert report.summary().endswith(f'{total - PER_CHUNK} of {total} messages recovered; '
                                     f'chunk 3 (byte {third}) of bag_0.mcap unreadable')


def test_a_killed_recording_resynchronises_by_scanning(tmp_path):
    """No summary (no chunk index): a chunk whose length field is garbage is found again by
    scanning for the next chunk that passes its CRC; its loss is counted by its index."""
    path = tmp_path / 'bag'
    content = write_bag(path, finish=False)
    mcap = path / 'bag_0.mcap'
    offsets = chunk_offsets(mcap)
    patch(mcap, offsets[1], b'\x06' + struct.pack('<Q', 2**62))      # length beyond the file
    patch(mcap, offsets[1] + 9 + 40, b'\xff\xff')                    # and its records length
    report = recover_bag(path)
    assert sorted(messages(report.output)) == everything_but(content, 2)
    assert report.expected_count is None          # no summary: the loss is of unknown size
    assert [loss.split(':')[0] for loss in report.losses] == \
        [f'chunk 2 (byte {offsets[1]}) of bag_0.mcap unreadable']
    assert report.damaged_files == ['bag_0.mcap']


@pytest.mark.parametrize('field', ['record length', 'records length', 'uncompressed size'])
def test_a_chunk_with_one_bad_length_field_is_read_by_the_other(bag, field):
    path, content = bag
    mcap = path / 'bag_0.mcap'
    first = chunk_offsets(mcap)[0]
    at = {'record length': first + 1 + 7, 'records length': first + 9 + 8 * 3 + 4 + 4 + 4 + 7,
          'uncompressed size': first + 9 + 16 + 7}[field]
    flip(mcap, at, 0x01)                          # the top byte: a length 2**56 too large
    report = recover_bag(path)
    assert sorted(messages(report.output)) == everything_but(content)
    assert report.losses == [] and report.message_count == report.expected_count == CHUNKS * PER_CHUNK
    [note] = report.warnings
    assert f'chunk 1 (byte {first}) damaged: ' in note and 'CRC matched' in note
    with pytest.raises(BagError, match='corrupt bag .*chunk 1'):
        BagReader(path)


def test_a_bad_header_length_costs_nothing(bag):
    """The MemoryError of issue 18: one flipped byte in the header record's length."""
    path, content = bag
    flip(path / 'bag_0.mcap', 9 + 7, 0x7f)
    report = recover_bag(path)
    assert sorted(messages(report.output)) == everything_but(content)
    assert report.losses == []


def test_recover_command_reports_and_exits_1_when_nothing_is_recovered(tmp_path, bag):
    path, _ = bag
    mcap = path / 'bag_0.mcap'
    for offset in chunk_offsets(mcap):
        flip(mcap, offset + 9 + 45)
    proc = subprocess.run([sys.executable, '-m', 'gyrocompass_ros.bag.recover_cli', str(path)],
                          capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 1 and proc.stdout == ''
    [line] = proc.stderr.splitlines()
    assert line.startswith(f'recover: {path}: nothing recovered (chunk 1 (byte ')
    assert not (tmp_path / 'bag_recovered').exists()
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag at all' * 100)
    with pytest.raises(BagError, match='nothing recovered .*not an MCAP file'):
        recover_bag(junk)


def test_recover_follows_the_metadata_file_list(bag):
    """An extra *.mcap the metadata does not name is not read (it doubled every message);
    a named file that is missing is a warning."""
    path, content = bag
    shutil.copy(path / 'bag_0.mcap', path / 'copy.mcap')
    report = recover_bag(path)
    assert sorted(messages(report.output)) == everything_but(content)
    assert report.warnings == [f'{path}: copy.mcap not in metadata.yaml: not read']
    info = yaml.safe_load((path / 'metadata.yaml').read_text())
    info['rosbag2_bagfile_information']['relative_file_paths'].append('bag_1.mcap')
    (path / 'metadata.yaml').write_text(yaml.safe_dump(info))
    report = recover_bag(path, path.parent / 'again')
    assert report.message_count == CHUNKS * PER_CHUNK and report.expected_count is None
    assert f'{path / "bag_1.mcap"}: named in metadata.yaml but missing' in report.warnings
    with pytest.raises(BagError, match='names bag_1.mcap, which does not exist'):
        BagReader(path)


def test_counts_come_from_the_data_and_metadata_claims_are_warnings(bag):
    path, content = bag
    info = yaml.safe_load((path / 'metadata.yaml').read_text())
    bag_info = info['rosbag2_bagfile_information']
    bag_info['message_count'] = 99999
    for topic in bag_info['topics_with_message_count']:
        topic['message_count'] = 99999
    bag_info['starting_time']['nanoseconds_since_epoch'] = 0
    (path / 'metadata.yaml').write_text(yaml.safe_dump(info))
    with BagReader(path) as reader:
        assert reader.message_count == CHUNKS * PER_CHUNK == len(list(reader.messages()))
        assert {t: m.message_count for t, m in reader.topics.items()} == \
            dict.fromkeys(TOPICS, CHUNKS * PER_CHUNK // 2)
        assert reader.start_ns == 1000 and reader.end_ns == 1000 + CHUNKS * PER_CHUNK // 2 - 1
        assert len(reader.warnings) == 4, reader.warnings
        assert 'claims 99999 messages; the data files hold 160' in reader.warnings[0]
        assert "claims 99999 messages on '/a'; the data files hold 80" in reader.warnings[1]
        assert 'span 0..' in reader.warnings[3]
    report = recover_bag(path)
    assert report.message_count == CHUNKS * PER_CHUNK
    assert any('claims 99999 messages; the files hold 160' in w for w in report.warnings)


def test_a_damaged_summary_is_refused_by_the_reader_and_costs_recover_nothing(bag):
    path, content = bag
    mcap = path / 'bag_0.mcap'
    flip(mcap, mcap.stat().st_size - 200)          # inside the summary section
    with pytest.raises(BagError, match='the summary damaged: CRC mismatch'):
        BagReader(path)
    report = recover_bag(path)
    assert sorted(messages(report.output)) == everything_but(content)
    assert report.expected_count == CHUNKS * PER_CHUNK      # from the message index records
    assert report.losses == []


def test_a_cut_anywhere_keeps_the_whole_chunks_before_it(bag):
    """Every cut of the file: the chunks before it are read, none after; a cut before the
    data end record is a possible loss, a cut in the summary none."""
    path, content = bag
    data = (path / 'bag_0.mcap').read_bytes()
    ends = [offset + 9 + struct.unpack_from('<Q', data, offset + 1)[0]
            for offset in chunk_offsets(path / 'bag_0.mcap')]
    data_end = data.index(b'\x0f\x04\x00\x00\x00\x00\x00\x00\x00', ends[-1]) + 13
    for cut in range(0, len(data), 61):
        (path / 'bag_0.mcap').write_bytes(data[:cut])
        scan = scan_mcap(path / 'bag_0.mcap')
        assert scan.message_count == PER_CHUNK * sum(end <= cut for end in ends), cut
        assert scan.lossy == (cut < data_end), cut
