"""Fuzz the bag tools with corrupted bags and print the tally (issue 18); asserts nothing.

    python bench/bagfuzz.py                        # 300 variants of bags/paper_two_position
    python bench/bagfuzz.py -n 1000 --seed 7 --bag bags/paper_double
    python bench/bagfuzz.py -n 30 --json out.json  # what test/bag/test_bagfuzz.py runs

Every variant is a copy of the bag with one corruption: a bit flip, a run of random bytes,
a truncation, a length field set wrong (a record's, a chunk's sizes, a record inside a
re-encoded chunk whose CRC still matches, the footer's offsets), a killed recording (no
metadata, cut, flipped), a metadata.yaml that lies (counts, times, types, topics, files,
QoS, not YAML at all), a FIFO, a directory or a device where a file should be.  The first
variants are the findings of issue 18.  Each of four tools meets every variant in a
process of its own (forked from this one, so no import is repeated), with a deadline:

  reader    BagReader, then every message read
  recover   recover_cli.main (the new bag read back)
  analyze   analyze.main --no-plots --method single
  player    player.main at rate 10000, no subscribers (its own ROS domain)

and each run ends in one outcome:

  ok         a result equal to the uncorrupted bag's (reader: the same messages and
             count; recover: every message; analyze: the same output; player: the same
             number published)
  partial    recover only: fewer messages, each one of the original's
  differs    a result that is not the original's (expected only where the variant
             changes what the bag is, e.g. metadata naming no file; flagged in the list)
  wrong      recover only: a message the original does not have
  error      exit status 1 with exactly one line that is not an INFO/WARN log line
  noisy      an error without exactly one such line
  traceback  a Python traceback anywhere in its output
  hang       not done by the deadline (then SIGTERM; SIGKILL 5 s later if it ignores that)
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import re
import select
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import yaml
import zstandard

REPO = Path(__file__).resolve().parents[1]
TOOLS = ('reader', 'recover', 'analyze', 'player')
OUTCOMES = ('ok', 'partial', 'differs', 'wrong', 'error', 'noisy', 'traceback', 'hang')
DEADLINE_S = 60.0            # per tool run; a normal one takes well under 2 s
KILL_AFTER_S = 5.0
LOG_LINE = re.compile(r'^\[(INFO|WARN)\] ')


# ------------------------------------------------------------------------------- the bag
def records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of every top-level record, summary included."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from('<BQ', data, pos)
        out.append((pos, op, length))
        if op == 0x02:
            break
        pos += 9 + length
    return out


def mcap_of(bag: Path) -> Path:
    return next(bag.glob('*.mcap'))


def edit_metadata(bag: Path, change) -> None:
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    change(info['rosbag2_bagfile_information'])
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(info, sort_keys=False))


def rename_data(bag: Path, name: str) -> Path:
    """Rename the data file to ``name`` in metadata.yaml; returns where it was."""
    old = mcap_of(bag)

    def change(info):
        info['relative_file_paths'] = [name]
        for entry in info['files']:
            entry['path'] = name
    edit_metadata(bag, change)
    return old


# ------------------------------------------------------------------------------- variants
@dataclass
class Variant:
    name: str
    kind: str
    changes_content: bool = False


def flip_bits(rng, bag):
    f = mcap_of(bag)
    data = bytearray(f.read_bytes())
    region = rng.random()
    if region < 0.15:
        offset = rng.randrange(0, 64)                       # magic, header, first chunk head
    elif region < 0.3:
        offset = rng.randrange(max(0, len(data) - 2048), len(data))     # summary and footer
    else:
        offset = rng.randrange(len(data))
    bit = rng.randrange(8)
    data[offset] ^= 1 << bit
    f.write_bytes(bytes(data))
    return f'flip bit {bit} of byte {offset}'


def random_run(rng, bag):
    f = mcap_of(bag)
    data = bytearray(f.read_bytes())
    n = rng.randint(1, 64)
    offset = rng.randrange(len(data) - n)
    data[offset:offset + n] = rng.randbytes(n)
    f.write_bytes(bytes(data))
    return f'{n} random bytes at {offset}'


def truncate(rng, bag):
    f = mcap_of(bag)
    data = f.read_bytes()
    if rng.random() < 0.3:          # at a record boundary, or one byte either side of it
        cut = rng.choice(records(data))[0] + rng.choice((-1, 0, 1))
    else:
        cut = rng.randrange(len(data))
    f.write_bytes(data[:max(cut, 0)])
    return f'cut at byte {cut} of {len(data)}'


def length_field(rng, bag):
    f = mcap_of(bag)
    data = bytearray(f.read_bytes())
    recs = records(data)
    target = rng.random()
    values = lambda length: [rng.getrandbits(64), 2**63, 2**64 - 1, 0, length + 1,  # noqa: E731
                             max(length - 1, 0), length * 2, length + rng.randint(2, 1000),
                             len(data)]
    if target < 0.45:
        offset, op, length = rng.choice(recs)
        value = rng.choice(values(length))
        struct.pack_into('<Q', data, offset + 1, value)
        what = f'length of the 0x{op:02x} record at {offset} := {value}'
    elif target < 0.75:
        offset, _, length = rng.choice([r for r in recs if r[1] == 0x06])
        body = offset + 9
        clen = struct.unpack_from('<I', data, body + 28)[0]
        field, at, size = rng.choice([('uncompressed size', body + 16, 'Q'),
                                      ('compression length', body + 28, 'I'),
                                      ('records length', body + 32 + clen, 'Q')])
        value = rng.choice(values(length)) % (2**64 if size == 'Q' else 2**32)
        struct.pack_into('<' + size, data, at, value)
        what = f'{field} of the chunk at {offset} := {value}'
    elif target < 0.9:
        offset, _, length = rng.choice([r for r in recs if r[1] == 0x06])
        what = inner_length(rng, data, offset)
    else:
        field = rng.choice(('summary start', 'summary offset start'))
        at = len(data) - 8 - 20 + (0 if field == 'summary start' else 8)
        value = rng.choice(values(len(data)))
        struct.pack_into('<Q', data, at, value)
        what = f'footer {field} := {value}'
    f.write_bytes(bytes(data))
    return what


def inner_length(rng, data: bytearray, offset: int) -> str:
    """A record inside the chunk at ``offset`` gets a wrong length; the chunk is
    re-encoded with a matching CRC (a writer's bug, not a storage fault)."""
    body = offset + 9
    _, length = struct.unpack_from('<BQ', data, offset)
    t0, t1, usize, crc, clen = struct.unpack_from('<QQQII', data, body)
    compression = bytes(data[body + 32:body + 32 + clen])
    rstart = body + 32 + clen + 8
    raw = bytes(data[rstart:body + length])
    inner = bytearray(zstandard.decompress(raw, max_output_size=usize) if compression == b'zstd' else raw)
    heads, pos = [], 0
    while pos + 9 <= len(inner):
        heads.append(pos)
        pos += 9 + struct.unpack_from('<Q', inner, pos + 1)[0]
    at = rng.choice(heads)
    value = rng.choice([rng.getrandbits(64), 2**63, len(inner), 0, 1])
    struct.pack_into('<Q', inner, at + 1, value)
    packed = zstandard.compress(bytes(inner)) if compression == b'zstd' else bytes(inner)
    new_body = struct.pack('<QQQII', t0, t1, len(inner), zlib.crc32(inner), clen) + compression + \
        struct.pack('<Q', len(packed)) + packed
    # The records after it move (the summary's offsets no longer fit them).
    data[offset:body + length] = struct.pack('<BQ', 0x06, len(new_body)) + new_body
    return f'inner record at {at} of the chunk at {offset}: length := {value} (CRC re-made)'


def killed(rng, bag):
    """What a killed recorder leaves: no metadata.yaml, the file cut, perhaps a flip too."""
    (bag / 'metadata.yaml').unlink()
    what = truncate(rng, bag)
    if rng.random() < 0.5:
        what += ', ' + flip_bits(rng, bag)
    return 'killed: ' + what


def _type_lie(info):
    info['topics_with_message_count'][0]['topic_metadata']['type'] = 'sensor_msgs/msg/Imu'


def _qos_lie(info):
    for topic in info['topics_with_message_count']:
        for profile in topic['topic_metadata']['offered_qos_profiles']:
            profile.pop('reliability', None)
            profile['depth'] = 'deep'


def _no_files(info):
    info['relative_file_paths'] = []
    info['files'] = []


def _missing_file(info):
    info['relative_file_paths'].append('more_1.mcap')


def _missing_entry(info):
    info['files'].append({'path': 'gone.mcap', 'message_count': 5})


def _counts(info):
    info['message_count'] = 99999
    for topic in info['topics_with_message_count']:
        topic['message_count'] = 99999


def _times(info):
    info['starting_time']['nanoseconds_since_epoch'] = 2**62
    info['duration']['nanoseconds'] = 10**18


def _drop_topic(info):
    info['topics_with_message_count'].pop(0)


def _extra_topic(info):
    extra = json.loads(json.dumps(info['topics_with_message_count'][0]))
    extra['topic_metadata']['name'] = '/not/recorded'
    info['topics_with_message_count'].append(extra)


def _version(info):
    info['version'] = 99


def _paths_not_a_list(info):
    info['relative_file_paths'] = 'bag_0.mcap'


def _escape(info):
    info['relative_file_paths'] = ['../../../../etc/' + info['relative_file_paths'][0]]


METADATA_LIES = {
    'counts 99999': (_counts, False), 'start 2**62, duration 1e18': (_times, False),
    'wrong topic type': (_type_lie, False), 'a topic left out': (_drop_topic, False),
    'an unrecorded topic': (_extra_topic, False), 'QoS without reliability': (_qos_lie, False),
    'no files': (_no_files, True), 'a missing file listed': (_missing_file, False),
    'a missing files[] entry': (_missing_entry, False), 'version 99': (_version, False),
    'relative_file_paths a string': (_paths_not_a_list, False),
    'a path out of the bag': (_escape, False),
}


def metadata_lie(rng, bag, case):
    if case == 'not YAML':
        (bag / 'metadata.yaml').write_bytes(b'rosbag2_bagfile_information: [\x00\xff unclosed')
    elif case == 'empty':
        (bag / 'metadata.yaml').write_bytes(b'')
    elif case == 'an extra unlisted copy':
        shutil.copy(mcap_of(bag), bag / 'extra.mcap')
    else:
        edit_metadata(bag, METADATA_LIES[case][0])
    return case


def special_file(rng, bag, case):
    """A FIFO, a directory or a device where a file should be."""
    kind, where = case.split(': ')
    make = {'fifo': os.mkfifo, 'directory': os.mkdir,
            'device': lambda p: os.symlink('/dev/zero', p)}[kind]
    if where == 'data.bin named':
        rename_data(bag, 'data.bin').unlink()
        make(bag / 'data.bin')
    elif where == 'files[] names it':
        edit_metadata(bag, lambda info: info['files'].append({'path': 'side.mcap'}))
        make(bag / 'side.mcap')
    elif where == 'metadata.yaml':
        (bag / 'metadata.yaml').unlink()
        make(bag / 'metadata.yaml')
    elif where == 'an unlisted x.mcap':
        make(bag / 'x.mcap')
    elif where == 'x.mcap in a killed bag':
        (bag / 'metadata.yaml').unlink()
        make(bag / 'x.mcap')
    return case


SPECIAL = [f'{k}: {w}' for w in ('data.bin named', 'metadata.yaml', 'an unlisted x.mcap',
                                  'x.mcap in a killed bag', 'files[] names it')
           for k in ('fifo', 'directory', 'device')]
LIES = [*METADATA_LIES, 'not YAML', 'empty', 'an extra unlisted copy']
RANDOM_KINDS = {'bit flip': flip_bits, 'byte run': random_run, 'truncation': truncate,
                'length field': length_field, 'killed': killed}
KINDS = ['bit flip', 'length field', 'metadata lie', 'truncation', 'special file', 'bit flip',
         'byte run', 'length field', 'killed']


def issue_18(bag, index):
    """The findings of issue 18, as variants."""
    f = mcap_of(bag)
    data = bytearray(f.read_bytes())
    first_chunk = next(r for r in records(data) if r[1] == 0x06)[0]
    if index == 0:
        special_file(None, bag, 'fifo: data.bin named')
        return 'metadata.yaml names data.bin, a FIFO'
    if index == 1:
        data[9 + 6] ^= 0x10
        f.write_bytes(bytes(data))
        return 'a flipped byte in the header record length (MemoryError)'
    if index == 2:
        data[first_chunk + 9 + 100] ^= 0x01
        f.write_bytes(bytes(data))
        return 'a flipped byte in the first chunk (recovered 1 message)'
    if index == 3:
        shutil.copy(f, bag / 'unlisted.mcap')
        return 'an unlisted copy of the .mcap (recover doubled)'
    edit_metadata(bag, _counts)
    return 'metadata claims 99999 messages per topic'


ISSUE_CASES = 5


def make_variant(source: Path, dst: Path, index: int, seed: int) -> Variant:
    """Variant ``index`` of the plan: the issue's cases, then the kinds in turn."""
    shutil.copytree(source, dst)
    rng = random.Random(seed * 1_000_003 + index)
    if index < ISSUE_CASES:
        return Variant(issue_18(dst, index), 'issue 18')
    i = index - ISSUE_CASES
    kind = KINDS[i % len(KINDS)]
    turn = i // len(KINDS)
    if kind == 'metadata lie':
        case = LIES[(turn * 7 + seed) % len(LIES)]
        return Variant(metadata_lie(rng, dst, case), kind, METADATA_LIES.get(case, (0, False))[1])
    if kind == 'special file':
        return Variant(special_file(rng, dst, SPECIAL[(turn * 4 + seed) % len(SPECIAL)]), kind)
    return Variant(RANDOM_KINDS[kind](rng, dst), kind)


# ------------------------------------------------------------------------------- the tools
@dataclass
class Reference:
    """What the tools give on the uncorrupted bag."""

    messages: Counter
    analyze_out: str


def message_key(m) -> tuple:
    return m.topic, m.timestamp_ns, hashlib.sha1(m.rawdata).hexdigest()


def read_all(bag) -> tuple[Counter, int]:
    from gyrocompass_ros.bag import BagReader

    with BagReader(bag) as reader:
        return Counter(message_key(m) for m in reader.messages()), reader.message_count


def run_reader(bag, work, ref):
    from gyrocompass_ros.bag import BagError

    try:
        messages, count = read_all(bag)
    except BagError as exc:
        print(f'reader: {exc}', file=sys.stderr)
        return 1, None
    same = messages == ref.messages and count == sum(messages.values())
    return 0, 'ok' if same else 'differs'


def run_recover(bag, work, ref):
    from gyrocompass_ros.bag import recover_cli

    rc = recover_cli.main([str(bag), '--output', str(work / 'recovered')])
    if rc:
        return rc, None
    got, _ = read_all(work / 'recovered')
    if got - ref.messages:
        return 0, 'wrong'
    if got == ref.messages:
        return 0, 'ok'
    return 0, ('partial', sum(got.values()) / sum(ref.messages.values()))


def analyze_output(text: str, bag: Path) -> str:
    """analyze's output without its timing and with the bag's path as BAG."""
    return '\n'.join(line.replace(str(bag), 'BAG') for line in text.splitlines()
                     if not line.startswith('analysed in'))


def run_analyze(bag, work, ref):
    from gyrocompass_ros.analysis.cli import analyze

    rc = analyze.main([str(bag), '--no-plots', '--method', 'single', '--out', str(work / 'a')])
    sys.stdout.flush()
    if rc:
        return rc, None
    out = analyze_output((work / 'stdout').read_text(), bag)
    return 0, 'ok' if out == ref.analyze_out else 'differs'


def run_player(bag, work, ref):
    from gyrocompass_ros.nodes import player

    os.environ['ROS_DOMAIN_ID'] = str(60 + os.getpid() % 40)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    sys.argv = ['player', '--ros-args', '-p', f'bag:={bag}', '-p', 'rate:=10000.0']
    rc = player.main()
    if rc:
        return rc, None
    sys.stderr.flush()
    done = re.search(r'done: (\d+) messages published', (work / 'stderr').read_text())
    return 0, 'ok' if done and int(done.group(1)) == sum(ref.messages.values()) else 'differs'


RUNNERS = {'reader': run_reader, 'recover': run_recover, 'analyze': run_analyze,
           'player': run_player}


# ------------------------------------------------------------------------------- running
class Run:
    """One tool on one variant, in a forked process with a deadline."""

    def __init__(self, tool: str, bag: Path, work: Path, ref: Reference):
        self.tool, self.work = tool, work
        work.mkdir(parents=True)
        read, write = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:                       # the child: run the tool, report, exit
            code = 99
            try:
                os.close(read)
                os.setpgid(0, 0)
                for fd, name in ((1, 'stdout'), (2, 'stderr')):
                    target = os.open(work / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
                    os.dup2(target, fd)
                sys.stdout = os.fdopen(1, 'w', buffering=1)
                sys.stderr = os.fdopen(2, 'w', buffering=1)
                rc, verdict = RUNNERS[tool](bag, work, ref)
                os.write(write, json.dumps(verdict).encode())
                code = rc
            except SystemExit as exc:       # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else 2
            except BaseException:           # noqa: BLE001 -- reported as the traceback it is
                traceback.print_exc()
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                finally:
                    os._exit(code)
        os.close(write)
        self.fd = read
        self.started = time.monotonic()
        self.payload = b''
        self.signalled = None
        self.killed = False
        self.share = None
        self.outcome = None

    def poll(self) -> bool:
        """Read what the child reported; True once it has exited and been classified."""
        if select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 65536)
            if chunk:
                self.payload += chunk
                return False
        pid, status = os.waitpid(self.pid, os.WNOHANG)
        if pid == 0:
            self._enforce_deadline()
            return False
        os.close(self.fd)
        self.outcome = self._classify(os.waitstatus_to_exitcode(status))
        return True

    def _enforce_deadline(self) -> None:
        age = time.monotonic() - self.started
        if self.signalled is None and age > DEADLINE_S:
            os.killpg(self.pid, signal.SIGTERM)
            self.signalled = time.monotonic()
        elif self.signalled is not None and time.monotonic() - self.signalled > KILL_AFTER_S:
            os.killpg(self.pid, signal.SIGKILL)
            self.killed = True

    def _classify(self, code: int) -> str:
        text = ''.join((self.work / n).read_text(errors='replace') for n in ('stdout', 'stderr'))
        if 'Traceback' in text:
            return 'traceback'
        if self.signalled is not None:
            return 'hang'
        if code == 0:
            verdict = json.loads(self.payload or b'null')
            if isinstance(verdict, list):           # ('partial', the share recovered)
                verdict, self.share = verdict
            return verdict or 'noisy'
        lines = [line for line in (self.work / 'stderr').read_text(errors='replace').splitlines()
                 if line.strip() and not LOG_LINE.match(line)]
        return 'error' if code == 1 and len(lines) == 1 else 'noisy'

    def last_line(self) -> str:
        if self.signalled is not None:
            return 'ignored SIGTERM: killed' if self.killed else 'stopped by SIGTERM at the deadline'
        lines = (self.work / 'stderr').read_text(errors='replace').strip().splitlines()
        return lines[-1][:240] if lines else ''


def run_all(source: Path, n: int, seed: int, workers: int, work: Path, tools=TOOLS,
            progress: bool = True) -> dict:
    """Every variant through every tool; the tally (see :func:`print_tally`)."""
    from gyrocompass_ros.analysis.cli import analyze  # noqa: F401 -- imported once, before forking
    from gyrocompass_ros.bag import recover_cli  # noqa: F401
    if 'player' in tools:
        from gyrocompass_ros.nodes import player  # noqa: F401

    pristine = work / 'pristine'
    shutil.copytree(source, pristine)
    ref = Reference(read_all(pristine)[0], '')
    probe = Run('analyze', pristine, work / 'ref_analyze', ref)
    while not probe.poll():
        time.sleep(0.01)
    ref.analyze_out = analyze_output((work / 'ref_analyze' / 'stdout').read_text(), pristine)
    if not ref.analyze_out:
        raise SystemExit(f'bagfuzz: analyze fails on the uncorrupted {source}: {probe.last_line()}')

    variants, results, running, pending = [], [], [], []
    next_index, start = 0, time.monotonic()
    while next_index < n or pending or running:
        while len(running) < workers and (pending or next_index < n):
            if not pending:
                bag = work / f'v{next_index}' / source.name
                variant = make_variant(source, bag, next_index, seed)
                variants.append(variant)
                pending = [(next_index, variant, bag, tool) for tool in tools]
                next_index += 1
            index, variant, bag, tool = pending.pop(0)
            running.append((index, variant, bag, Run(tool, bag, work / f'v{index}' / tool, ref)))
        for item in list(running):
            index, variant, bag, run = item
            if run.poll():
                running.remove(item)
                results.append({'index': index, 'variant': variant.name, 'kind': variant.kind,
                                'changes_content': variant.changes_content, 'tool': run.tool,
                                'outcome': run.outcome, 'seconds': time.monotonic() - run.started,
                                'share': run.share,
                                'line': run.last_line()})
                if not any(r[0] == index for r in running) and not any(p[0] == index for p in pending):
                    shutil.rmtree(work / f'v{index}', ignore_errors=True)
                    if progress:
                        print(f'\rbagfuzz: {len(variants)}/{n} variants', end='', file=sys.stderr)
        time.sleep(0.005)       # the children are polled; nothing waits on this
    if progress:
        print(file=sys.stderr)
    return tally(source, n, seed, workers, results, time.monotonic() - start)


def tally(source, n, seed, workers, results, wall) -> dict:
    by_tool = {t: Counter() for t in TOOLS if any(r['tool'] == t for r in results)}
    by_kind = {}
    for r in results:
        by_tool[r['tool']][r['outcome']] += 1
        by_kind.setdefault(r['kind'], set()).add(r['index'])
    bad = [r for r in results if r['outcome'] in ('traceback', 'hang', 'noisy', 'wrong')
           or (r['outcome'] == 'differs' and not r['changes_content'])]
    return {'bag': str(source), 'variants': n, 'seed': seed, 'workers': workers, 'wall_s': wall,
            'kinds': {k: len(v) for k, v in by_kind.items()},
            'by_tool': {t: dict(c) for t, c in by_tool.items()},
            'max_seconds': {t: max(r['seconds'] for r in results if r['tool'] == t) for t in by_tool},
            'problems': bad, 'results': results}


def print_tally(t: dict) -> None:
    print(f"bag fuzz: {t['variants']} variants of {t['bag']} (seed {t['seed']}), "
          f"{len(t['by_tool'])} tools, {t['workers']} workers, {t['wall_s']:.0f} s")
    print('variants by kind: ' + ', '.join(f'{k} {v}' for k, v in t['kinds'].items()))
    print()
    print(f"{'tool':<9}" + ''.join(f'{o:>10}' for o in OUTCOMES) + f"{'slowest':>10}")
    for tool, counts in t['by_tool'].items():
        print(f'{tool:<9}' + ''.join(f'{counts.get(o, 0):>10}' for o in OUTCOMES)
              + f"{t['max_seconds'][tool]:>9.1f}s")
    totals = Counter()
    for counts in t['by_tool'].values():
        totals.update(counts)
    print()
    print(f"tracebacks {totals['traceback']}, hangs {totals['hang']}, noisy errors {totals['noisy']}, "
          f"wrong recoveries {totals['wrong']}; differs where the variant changed the bag: "
          f"{sum(r['outcome'] == 'differs' and r['changes_content'] for r in t['results'])}, "
          f"elsewhere {sum(r['outcome'] == 'differs' and not r['changes_content'] for r in t['results'])}")
    shares = sorted(r['share'] for r in t['results'] if r['share'] is not None)
    if shares:
        print(f'recover, partial: {len(shares)} variants, share of the messages recovered: median '
              f'{100 * shares[len(shares) // 2]:.2f} %, lowest {100 * shares[0]:.2f} %')
    for r in t['problems'][:20]:
        print(f"  {r['outcome']}: {r['tool']} on #{r['index']} {r['kind']}: {r['variant']}: {r['line']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('-n', '--variants', type=int, default=300, help='variants (300)')
    ap.add_argument('--seed', type=int, default=1, help='plan seed (1)')
    ap.add_argument('--bag', type=Path, default=REPO / 'bags' / 'paper_two_position',
                    help='the bag to corrupt (bags/paper_two_position)')
    ap.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                    help='tool runs at once (the cores)')
    ap.add_argument('--tools', default=','.join(TOOLS), help=f"comma-separated, of {', '.join(TOOLS)}")
    ap.add_argument('--json', type=Path, help='also write the tally, every result included, here')
    args = ap.parse_args(argv)
    tools = tuple(t for t in args.tools.split(',') if t)
    if unknown := [t for t in tools if t not in TOOLS]:
        ap.error(f"unknown tool {', '.join(unknown)}")
    with tempfile.TemporaryDirectory(prefix='bagfuzz_') as work:
        t = run_all(args.bag.resolve(), args.variants, args.seed, args.workers, Path(work), tools,
                    progress=sys.stderr.isatty())
    print_tally(t)
    if args.json:
        args.json.write_text(json.dumps(t, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
