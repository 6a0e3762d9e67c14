"""Recover a bag whose recorder was killed: rewrite a valid MCAP and a fresh metadata.yaml.

A recorder killed with SIGKILL (or a power cut) leaves `<name>_0.mcap` without summary
and footer, usually ending in a chunk that was being written, no metadata.yaml (it is
written last, when the bag is complete) and usually the snapshot metadata.yaml.partial
taken while recording. `repair_bag` reads the file record
by record (streaming, bounded memory), keeps every chunk that is complete (whole record
present, CRC correct when set, every inner record well formed) plus schema, channel and
message records outside chunks, and stops at the first truncated or corrupt record.
Everything kept is written into a new bag with `BagWriter` (same file name, same
channels, QoS and type hashes, original log/publish times and sequence numbers), which is
then moved into the bag directory; the original file (and metadata.yaml) are kept with
the suffix `.orig` unless `backup=False`; metadata.yaml is moved in last (atomically, after
the MCAP file), so that as for the writer its presence means a complete bag.

The report counts what was recovered (per topic) and what was lost: the bytes after the
last good record, and, when the lost chunk is uncompressed, how many complete message
records it still held; compared with the recording's snapshot when there is one.
"""

import dataclasses
import io
import os
import shutil
import struct
import zlib
from typing import Dict, List, Optional

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Metadata, Schema

from . import bag_metadata as bm
from .bag_writer import BagWriter, directory_size

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, \
    0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
_MAX_RECORD = 1 << 34   # a length beyond this is garbage, not a record
_MESSAGE_HEAD = struct.Struct('<HIQQ')


class RepairError(RuntimeError):
    """The bag cannot be repaired (no MCAP file, not an MCAP file, ...)."""


class _Corrupt(Exception):
    pass


@dataclasses.dataclass
class ScanResult:
    """What a streaming scan of an MCAP file found."""

    path: str
    file_size: int = 0
    profile: str = ''
    library: str = ''
    complete: bool = False            # a DataEnd record was reached (data section intact)
    chunks_ok: int = 0
    messages: int = 0
    good_until: int = 0               # offset after the last record kept
    stop_reason: str = ''
    lost_bytes: int = 0
    lost_messages_seen: int = 0       # complete message records inside the lost chunk
    lost_chunk_compression: Optional[str] = None
    metadata_records: List[Metadata] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class RepairReport:
    """Outcome of repair_bag."""

    bag_dir: str
    mcap_file: str
    action: str                        # 'repaired' or 'nothing_to_do'
    scan: ScanResult
    recovered: Dict[str, int] = dataclasses.field(default_factory=dict)
    snapshot_message_count: Optional[int] = None
    old_metadata_error: str = ''
    backups: List[str] = dataclasses.field(default_factory=list)
    metadata: Optional[bm.BagMetadata] = None

    @property
    def messages_recovered(self):
        return sum(self.recovered.values())

    @property
    def lost_vs_snapshot(self):
        if self.snapshot_message_count is None:
            return None
        return max(0, self.snapshot_message_count - self.messages_recovered)

    def to_dict(self):
        return {
            'bag_dir': self.bag_dir, 'mcap_file': self.mcap_file, 'action': self.action,
            'file_was_complete': self.scan.complete, 'chunks_recovered': self.scan.chunks_ok,
            'messages_recovered': self.messages_recovered, 'recovered_per_topic': self.recovered,
            'lost_bytes': self.scan.lost_bytes,
            'lost_messages_seen': self.scan.lost_messages_seen,
            'lost_chunk_compression': self.scan.lost_chunk_compression,
            'snapshot_message_count': self.snapshot_message_count,
            'lost_vs_snapshot': self.lost_vs_snapshot, 'stop_reason': self.scan.stop_reason,
            'old_metadata_error': self.old_metadata_error, 'backups': self.backups,
        }

    def summary_lines(self):
        scan = self.scan
        if self.action == 'nothing_to_do':
            return ['%s: the MCAP file is complete and metadata.yaml is valid: nothing to '
                    'repair (use --force to rewrite anyway)' % self.bag_dir]
        lines = ['repaired %s: recovered %d messages in %d complete chunks of %s'
                 % (self.bag_dir, self.messages_recovered, scan.chunks_ok, self.mcap_file)]
        if scan.complete:
            lines.append('the data section was complete (metadata rebuilt from it)')
        else:
            lost = 'lost: %d bytes after offset %d (%s)' % (scan.lost_bytes, scan.good_until,
                                                            scan.stop_reason)
            if scan.lost_chunk_compression is not None:
                if scan.lost_chunk_compression == '':
                    lost += '; the incomplete chunk held %d complete message records' \
                        % scan.lost_messages_seen
                else:
                    lost += '; the incomplete chunk is %s-compressed, its messages cannot ' \
                            'be counted' % scan.lost_chunk_compression
            lines.append(lost)
        if self.snapshot_message_count is not None:
            lines.append('the last metadata snapshot listed %d messages: %d not recovered'
                         % (self.snapshot_message_count, self.lost_vs_snapshot))
        elif self.old_metadata_error:
            lines.append('old metadata.yaml not usable: %s' % self.old_metadata_error)
        for topic, count in sorted(self.recovered.items()):
            lines.append('  %-32s %d' % (topic, count))
        for path in self.backups:
            lines.append('original kept as %s' % path)
        return lines


# --------------------------------------------------------------------------- scanning
def _decompress(data, compression, size):
    if compression == '':
        return data
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    if compression == 'zstd':
        for module in ('zstandard', 'compression.zstd', 'backports.zstd'):
            try:
                zstd = __import__(module, fromlist=['decompress'])
            except ImportError:
                continue
            if module == 'zstandard':
                return zstd.ZstdDecompressor().decompress(data, max_output_size=size)
            return zstd.decompress(data)
        raise _Corrupt('zstd chunk but no zstd module is installed')
    raise _Corrupt('unknown chunk compression %r' % compression)


def _iter_records(buffer, start=0):
    """(opcode, body) of the complete records of `buffer`; raises _Corrupt on garbage."""
    offset = start
    end = len(buffer)
    while offset < end:
        if end - offset < 9:
            raise _Corrupt('truncated record header')
        opcode = buffer[offset]
        (length,) = struct.unpack_from('<Q', buffer, offset + 1)
        if length > end - offset - 9:
            raise _Corrupt('record longer than its chunk')
        yield opcode, buffer[offset + 9:offset + 9 + length]
        offset += 9 + length


def _parse_chunk(body):
    """(compression, records bytes) of a chunk record body, verified."""
    stream = ReadDataStream(io.BytesIO(body))
    try:
        stream.read8()              # message_start_time
        stream.read8()              # message_end_time
        uncompressed_size = stream.read8()
        crc = stream.read4()
        compression = stream.read_prefixed_string()
        records_length = stream.read8()
        data = stream.read(records_length) if records_length else b''
    except Exception as error:
        raise _Corrupt('malformed chunk header: %s' % error) from None
    if len(data) != records_length:
        raise _Corrupt('chunk records shorter than declared')
    try:
        records = _decompress(data, compression, uncompressed_size)
    except _Corrupt:
        raise
    except Exception as error:
        raise _Corrupt('chunk does not decompress: %s' % error) from None
    if len(records) != uncompressed_size:
        raise _Corrupt('chunk size %d != declared %d' % (len(records), uncompressed_size))
    if crc and zlib.crc32(records) != crc:
        raise _Corrupt('chunk CRC mismatch')
    return compression, records


def _count_partial_messages(partial_body):
    """Complete message records at the start of a truncated, uncompressed chunk body."""
    try:
        head = ReadDataStream(io.BytesIO(partial_body))
        head.read8()
        head.read8()
        head.read8()
        head.read4()
        compression = head.read_prefixed_string()
        head.read8()
        start = head.count
    except Exception:
        return None, 0
    if compression != '':
        return compression, 0
    count = 0
    offset = start
    buffer = partial_body
    while len(buffer) - offset >= 9:
        opcode = buffer[offset]
        (length,) = struct.unpack_from('<Q', buffer, offset + 1)
        if length > len(buffer) - offset - 9:
            break
        if opcode == OP_MESSAGE and length >= 22:
            count += 1
        offset += 9 + length
    return '', count


def scan_mcap(path, on_schema, on_channel, on_messages):
    """Stream the data section of an MCAP file to the callbacks, stopping at damage.

    `on_schema(Schema)`, `on_channel(Channel)`, `on_messages(list of (channel_id, sequence,
    log_time, publish_time, data))`, the latter once per verified chunk (all or nothing)
    or per message record outside chunks.
    """
    result = ScanResult(path=path, file_size=os.path.getsize(path))
    with open(path, 'rb') as stream:
        if stream.read(8) != MAGIC:
            raise RepairError('%s is not an MCAP file (bad magic)' % path)
        offset = 8
        while True:
            head = stream.read(9)
            if len(head) == 0:
                result.stop_reason = 'end of file without DataEnd/footer'
                break
            if len(head) < 9:
                result.stop_reason = 'truncated record header'
                break
            opcode = head[0]
            (length,) = struct.unpack_from('<Q', head, 1)
            if length > _MAX_RECORD or length > result.file_size - offset - 9:
                result.stop_reason = 'truncated record (opcode 0x%02x, %d bytes declared)' \
                    % (opcode, length)
                if opcode == OP_CHUNK:
                    partial = stream.read(max(0, result.file_size - offset - 9))
                    result.lost_chunk_compression, result.lost_messages_seen = \
                        _count_partial_messages(partial)
                break
            body = stream.read(length)
            try:
                if opcode == OP_HEADER:
                    header = ReadDataStream(io.BytesIO(body))
                    result.profile = header.read_prefixed_string()
                    result.library = header.read_prefixed_string()
                elif opcode == OP_SCHEMA:
                    on_schema(Schema.read(ReadDataStream(io.BytesIO(body))))
                elif opcode == OP_CHANNEL:
                    on_channel(Channel.read(ReadDataStream(io.BytesIO(body))))
                elif opcode == OP_MESSAGE:
                    on_messages([_message(body)])
                    result.messages += 1
                elif opcode == OP_CHUNK:
                    result.messages += _scan_chunk(body, on_schema, on_channel, on_messages)
                    result.chunks_ok += 1
                elif opcode == OP_METADATA:
                    result.metadata_records.append(Metadata.read(ReadDataStream(io.BytesIO(body))))
                elif opcode == OP_DATA_END:
                    result.complete = True
                    result.stop_reason = 'data section complete'
                    offset += 9 + length
                    break
                elif opcode == OP_FOOTER:
                    result.stop_reason = 'footer without DataEnd'
                    offset += 9 + length
                    break
            except (_Corrupt, struct.error, UnicodeDecodeError, ValueError) as error:
                result.stop_reason = 'corrupt record (opcode 0x%02x) at offset %d: %s' \
                    % (opcode, offset, error)
                if opcode == OP_CHUNK:
                    result.lost_chunk_compression, result.lost_messages_seen = \
                        _count_partial_messages(body)
                break
            offset += 9 + length
        result.good_until = offset
        result.lost_bytes = 0 if result.complete else result.file_size - offset
    return result


def _scan_chunk(body, on_schema, on_channel, on_messages):
    """Pass a chunk's schemas, channels and then its messages (one list) to the callbacks
    once the whole chunk parsed; returns its message count."""
    compression, records = _parse_chunk(body)
    schemas, channels, messages = [], [], []
    for inner_opcode, inner in _iter_records(records):
        if inner_opcode == OP_SCHEMA:
            schemas.append(Schema.read(ReadDataStream(io.BytesIO(inner))))
        elif inner_opcode == OP_CHANNEL:
            channels.append(Channel.read(ReadDataStream(io.BytesIO(inner))))
        elif inner_opcode == OP_MESSAGE:
            messages.append(_message(inner))
    for schema in schemas:
        on_schema(schema)
    for channel in channels:
        on_channel(channel)
    if messages:
        on_messages(messages)
    return len(messages)


def _message(body):
    if len(body) < 22:
        raise _Corrupt('message record too short')
    channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
    return channel_id, sequence, log_time, publish_time, bytes(body[22:])


def mcap_is_complete(path):
    """True when the file has a readable summary and footer (nothing to recover)."""
    from mcap.reader import make_reader
    try:
        with open(path, 'rb') as stream:
            stream.seek(-8, os.SEEK_END)
            if stream.read(8) != MAGIC:
                return False
            stream.seek(0)
            return make_reader(stream).get_summary() is not None
    except Exception:
        return False


# --------------------------------------------------------------------------- repair
def _find_mcap(bag_dir, old_metadata):
    if old_metadata is not None:
        for relative in old_metadata.relative_file_paths:
            candidate = os.path.join(bag_dir, os.path.basename(relative))
            if os.path.isfile(candidate):
                return candidate
    candidates = sorted(name for name in os.listdir(bag_dir) if name.endswith('.mcap'))
    if not candidates:
        raise RepairError('no .mcap file in %s' % bag_dir)
    if len(candidates) > 1:
        raise RepairError('several .mcap files in %s (%s): cannot tell which one to repair'
                          % (bag_dir, ', '.join(candidates)))
    return os.path.join(bag_dir, candidates[0])


def _backup_name(path):
    candidate = path + '.orig'
    index = 1
    while os.path.exists(candidate):
        candidate = '%s.orig.%d' % (path, index)
        index += 1
    return candidate


def _read_old_metadata(bag_dir):
    """(BagMetadata or None, the first error reading one, True if it is the final
    metadata.yaml): the final one, else the snapshot."""
    metadata_path = os.path.join(bag_dir, bm.METADATA_FILENAME)
    snapshot_path = os.path.join(bag_dir, bm.SNAPSHOT_FILENAME)
    old_metadata, old_error, final = None, '', False
    for candidate in (metadata_path, snapshot_path):      # the final one, else the snapshot
        if not os.path.isfile(candidate):
            continue
        try:
            with open(candidate, encoding='utf-8') as stream:
                old_metadata = bm.BagMetadata.from_yaml(stream.read(), candidate)
            final = candidate == metadata_path
            break
        except (bm.MetadataError, OSError, UnicodeDecodeError) as error:
            old_error = old_error or str(error)
    if old_metadata is None and not old_error:
        old_error = 'no metadata.yaml'
    return old_metadata, old_error, final


class _Copier:
    """The scan's callbacks: copies the verified records of a damaged MCAP file into a
    new bag (`writer`), registering each topic before its first message."""

    def __init__(self, writer, old_metadata):
        self.writer = writer
        self.old_metadata = old_metadata
        self.schemas, self.channels, self.registered = {}, {}, set()

    def on_schema(self, schema):
        return self.schemas.setdefault(schema.id, schema)

    def on_channel(self, channel):
        return self.channels.setdefault(channel.id, channel)

    def register(self, channel_id):
        channel = self.channels[channel_id]
        schema = self.schemas.get(channel.schema_id)
        if schema is None:
            raise _Corrupt('channel %d (%s) has no schema' % (channel_id, channel.topic))
        try:
            qos = bm.qos_profiles_from_yaml(channel.metadata.get('offered_qos_profiles', ''))
        except bm.MetadataError:
            qos = []
            if self.old_metadata is not None:
                try:
                    qos = self.old_metadata.topic(channel.topic).offered_qos_profiles
                except KeyError:
                    pass
        self.writer.add_topic(channel.topic, schema.name, qos,
                              channel.metadata.get('topic_type_hash', ''),
                              serialization_format=channel.message_encoding,
                              schema_text=schema.data.decode('utf-8'),
                              schema_encoding=schema.encoding)
        self.registered.add(channel_id)

    def on_messages(self, messages):
        channels = self.channels
        # validate the whole chunk first: it is kept entirely or not at all
        for channel_id in {m[0] for m in messages}:
            if channel_id not in channels:
                raise _Corrupt('message of unknown channel %d' % channel_id)
            if channels[channel_id].schema_id not in self.schemas:
                raise _Corrupt('channel %d (%s) has no schema'
                               % (channel_id, channels[channel_id].topic))
        for channel_id in {m[0] for m in messages} - self.registered:
            self.register(channel_id)
        for channel_id, sequence, log_time, publish_time, data in messages:
            self.writer.write(channels[channel_id].topic, data, log_time, publish_time,
                              sequence)

    def register_silent_channels(self):
        """Channels that never had a message (rosbag2 lists such topics too)."""
        for channel_id in sorted(self.channels):
            if channel_id not in self.registered and \
                    self.channels[channel_id].schema_id in self.schemas:
                self.register(channel_id)


def _adopt_stored_metadata(writer, scan):
    """Without a metadata.yaml: the custom data and distribution of the rosbag2 metadata
    record the MCAP file holds, if any."""
    for record in scan.metadata_records:
        if record.name == 'rosbag2' and record.metadata.get('serialized_metadata'):
            try:
                stored = bm.BagMetadata.from_serialized(record.metadata['serialized_metadata'])
                writer.update_custom_data(stored.custom_data or {})
                writer.ros_distro = stored.ros_distro or writer.ros_distro
            except bm.MetadataError:
                pass


def _copy_recoverable(mcap_path, tmp_dir, mcap_name, old_metadata, chunk_size):
    """Scan `mcap_path` and write what it holds intact into a new bag in `tmp_dir`;
    returns (ScanResult, {topic: messages recovered}, BagMetadata of the new bag)."""
    custom = dict(old_metadata.custom_data or {}) if old_metadata else {}
    ros_distro = (old_metadata.ros_distro if old_metadata else '') or bm.ROS_DISTRO
    if os.path.exists(tmp_dir):
        shutil.rmtree(tmp_dir)
    options = {} if chunk_size is None else {'chunk_size': chunk_size}
    writer = BagWriter(tmp_dir, file_name=mcap_name, custom_data=custom, ros_distro=ros_distro,
                       **options)
    copier = _Copier(writer, old_metadata)
    try:
        scan = scan_mcap(mcap_path, copier.on_schema, copier.on_channel, copier.on_messages)
        copier.register_silent_channels()
        if old_metadata is None:
            _adopt_stored_metadata(writer, scan)
        recovered = writer.topic_counts()
        note = 'recovered %d messages in %d chunks' % (sum(recovered.values()), scan.chunks_ok)
        if not scan.complete:
            note += '; %d bytes lost after offset %d' % (scan.lost_bytes, scan.good_until)
        writer.set_custom_data('repaired_by_bag_tool', note)
        metadata = writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(tmp_dir, ignore_errors=True)
        raise
    return scan, recovered, metadata


def _swap_in(bag_dir, tmp_dir, mcap_path, backup):
    """Replace the bag's files by the repaired ones of `tmp_dir`; returns the backups."""
    metadata_path = os.path.join(bag_dir, bm.METADATA_FILENAME)
    snapshot_path = os.path.join(bag_dir, bm.SNAPSHOT_FILENAME)
    backups = []
    # the old metadata.yaml goes first and the new one comes last: in between the
    # directory holds no metadata.yaml, so a reader never takes a half-made bag
    for old in (metadata_path, snapshot_path, mcap_path):
        if os.path.isfile(old):
            if backup:
                target = _backup_name(old)
                os.replace(old, target)
                backups.append(target)
            elif old != mcap_path:
                os.remove(old)
    os.replace(os.path.join(tmp_dir, os.path.basename(mcap_path)), mcap_path)
    bm.sync_directory(bag_dir)
    os.replace(os.path.join(tmp_dir, bm.METADATA_FILENAME), metadata_path)
    bm.sync_directory(bag_dir)
    shutil.rmtree(tmp_dir, ignore_errors=True)
    return backups


def repair_bag(bag_dir, *, backup=True, force=False, chunk_size=None):
    """Repair the bag directory `bag_dir` in place; returns a RepairReport."""
    bag_dir = os.path.abspath(os.fspath(bag_dir))
    if not os.path.isdir(bag_dir):
        raise RepairError('bag directory %s does not exist' % bag_dir)
    old_metadata, old_error, final = _read_old_metadata(bag_dir)
    mcap_path = _find_mcap(bag_dir, old_metadata)
    mcap_name = os.path.basename(mcap_path)

    if not force and final and mcap_is_complete(mcap_path):
        return RepairReport(bag_dir=bag_dir, mcap_file=mcap_name, action='nothing_to_do',
                            scan=ScanResult(path=mcap_path, complete=True,
                                            stop_reason='complete'),
                            snapshot_message_count=old_metadata.message_count,
                            metadata=old_metadata)

    tmp_dir = os.path.join(bag_dir, '.repair-%d' % os.getpid())
    scan, recovered, metadata = _copy_recoverable(mcap_path, tmp_dir, mcap_name, old_metadata,
                                                  chunk_size)
    backups = _swap_in(bag_dir, tmp_dir, mcap_path, backup)
    metadata.bag_size = directory_size(bag_dir)
    return RepairReport(bag_dir=bag_dir, mcap_file=mcap_name, action='repaired', scan=scan,
                        recovered=recovered,
                        snapshot_message_count=old_metadata.message_count if old_metadata
                        else None, old_metadata_error=old_error, backups=backups,
                        metadata=metadata)
