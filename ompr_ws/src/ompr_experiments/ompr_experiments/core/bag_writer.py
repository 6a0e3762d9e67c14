"""Write rosbag2 bag directories (ROS 2 Jazzy layout) from raw CDR bytes, without ROS.

A bag is a directory `<dir>/` holding `metadata.yaml` (version 9, see bag_metadata) and
`<dirname>_0.mcap`, laid out as rosbag2_storage_mcap (Jazzy) writes it
(`rosbag2_storage_mcap/src/mcap_storage.cpp`):

- header profile ``ros2``;
- one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, the full
  dependency closure text of schema.full_text;
- one channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
  YAML text of the same QoS list metadata.yaml holds for the topic, which is what rosbags
  pairs channels and topics by) and ``topic_type_hash`` (RIHS01);
- messages with log time = receive time and publish time = send time, in chunks, with the
  default indexes of the python `mcap` writer (message indexes, chunk indexes, statistics,
  repeated schemas and channels, summary offsets) and chunk CRCs;
- at close, a metadata record ``rosbag2`` whose ``serialized_metadata`` is the complete
  metadata (what rosbag2's `update_metadata` stores), then the summary and footer;
- metadata.yaml last: once the MCAP file is finished, fsynced and closed, through a
  temporary file and a rename (then the directory is fsynced). Its presence therefore
  means that the bag is complete; a reader may wait for it.

Writing is incremental: messages go into the current chunk, which is written to the file
(unbuffered, straight to the kernel) as soon as it holds `chunk_size` bytes or when
`flush()` / `write_metadata_snapshot()` is called; memory stays bounded by one chunk plus
one small index entry per chunk. A recorder killed with SIGKILL therefore leaves every
completed chunk on disk, which `repair.repair_bag` turns back into a valid bag; a
snapshot written while recording (`metadata.yaml.partial`, never metadata.yaml) describes
exactly the flushed messages.

The class is thread-safe (one lock): a capture thread may write while another thread
registers topics or takes snapshots.
"""

import os
import threading
import time

from mcap.writer import CompressionType, IndexType, Writer

from . import bag_metadata as bm
from .bag_metadata import directory_size
from . import message_codec
from . import schema as schema_mod

DEFAULT_CHUNK_SIZE = 1024 * 1024
_RECORD_OVERHEAD = 9 + 22    # opcode + length, then channel id, sequence, log and publish time
RUN_DESCRIPTION_TOPIC = '/ompr/run_description'
RUN_DESCRIPTION_TYPE = 'ompr_msgs/msg/RunDescription'
# What a reliable, transient-local, depth-1 rclpy publisher reports through the graph
# (Fast DDS: history unknown / depth 0, infinite durations).
LATCHED_OFFER = bm.QosProfile(history='unknown', depth=0, reliability='reliable',
                              durability='transient_local')


def _library_identifier():
    try:
        from importlib.metadata import version
        mcap_version = version('mcap')
    except Exception:  # pragma: no cover - metadata missing in odd installs
        mcap_version = 'unknown'
    return 'ompr_experiments bag_writer (mcap-python/%s)' % mcap_version


class BagWriterError(RuntimeError):
    """The bag cannot be written as asked."""


class BagExistsError(BagWriterError):
    """The output directory exists and is not empty."""


class _UnbufferedFile:
    """File object for mcap.Writer: every write goes straight to the OS (survives SIGKILL)."""

    def __init__(self, path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._position = 0

    def write(self, data):
        view = memoryview(data)
        written = 0
        while written < len(view):
            written += os.write(self._fd, view[written:])
        self._position += written
        return written

    def tell(self):
        return self._position

    def flush(self):
        pass

    def close(self, sync=True):
        if self._fd is not None:
            if sync:
                os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None


class _Topic:
    __slots__ = ('info', 'channel_id', 'sequence', 'count', 'durable_count')

    def __init__(self, info, channel_id):
        self.info = info
        self.channel_id = channel_id
        self.sequence = 0
        self.count = 0
        self.durable_count = 0


def prepare_bag_directory(bag_dir):
    """Create `bag_dir` (absolute path returned); refuse an existing directory that holds
    anything but an empty or a `logs/` folder (the run script's node logs)."""
    bag_dir = os.path.abspath(os.fspath(bag_dir))
    if os.path.exists(bag_dir):
        if not os.path.isdir(bag_dir):
            raise BagExistsError('bag output %s exists and is not a directory' % bag_dir)
        if [e for e in os.listdir(bag_dir)
                if not (e == 'logs' and os.path.isdir(os.path.join(bag_dir, e)))]:
            raise BagExistsError('bag directory %s already exists and is not empty: refusing to '
                                 'overwrite it (choose another output or remove it)' % bag_dir)
    os.makedirs(bag_dir, exist_ok=True)
    return bag_dir


class BagWriter:
    """A rosbag2 (Jazzy, MCAP) bag directory being written.

    Typical use::

        with BagWriter('out/run1', custom_data={'strategy': 'pid'}) as bag:
            bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [offered_qos],
                          type_description_hash)
            bag.write('/joint_states', cdr_bytes, log_time_ns, publish_time_ns)

    `close()` (or leaving the `with` block) finishes the MCAP file and writes metadata.yaml.
    """

    def __init__(self, bag_dir, *, custom_data=None, chunk_size=DEFAULT_CHUNK_SIZE,
                 ros_distro=bm.ROS_DISTRO, file_name=None, compression='none', library=None,
                 sync_on_close=True):
        if int(chunk_size) < 1024:
            raise BagWriterError('chunk_size must be at least 1024 bytes, got %s' % chunk_size)
        compression_types = {'none': CompressionType.NONE, 'lz4': CompressionType.LZ4,
                             'zstd': CompressionType.ZSTD}
        if compression not in compression_types:
            raise BagWriterError('compression must be one of %s, got %r'
                                 % (', '.join(compression_types), compression))
        self.bag_dir = prepare_bag_directory(bag_dir)
        self.file_name = file_name or os.path.basename(self.bag_dir) + '_0.mcap'
        self.mcap_path = os.path.join(self.bag_dir, self.file_name)
        self.metadata_path = os.path.join(self.bag_dir, bm.METADATA_FILENAME)
        self.snapshot_path = os.path.join(self.bag_dir, bm.SNAPSHOT_FILENAME)
        self.chunk_size = int(chunk_size)
        self.ros_distro = ros_distro
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._sync_on_close = sync_on_close
        self._lock = threading.RLock()
        self._file = _UnbufferedFile(self.mcap_path)
        try:
            # Chunks are cut by this class (see _maybe_flush), so the mcap writer's own
            # threshold is disabled; everything else keeps the writer's defaults.
            self._mcap = Writer(self._file, chunk_size=2 ** 62,
                                compression=compression_types[compression],
                                index_types=IndexType.ALL, repeat_channels=True,
                                repeat_schemas=True, use_chunking=True, use_statistics=True,
                                use_summary_offsets=True, enable_crcs=True)
            self._mcap.start(profile='ros2', library=library or _library_identifier())
        except Exception:
            self._file.close(sync=False)
            raise
        self._topics = {}
        self._schema_ids = {}
        self._pending = 0
        self._count = 0
        self._start = bm.INT64_MAX
        self._end = 0
        self._durable = (0, bm.INT64_MAX, 0)     # count, start, end of the flushed messages
        self._chunks = 0
        self._closed = False
        self._metadata = None

    # ----------------------------------------------------------------- topics
    def add_topic(self, name, type_name, offered_qos_profiles=(), type_description_hash=None,
                  serialization_format=bm.SERIALIZATION_FORMAT, schema_text=None,
                  schema_encoding=schema_mod.SCHEMA_ENCODING):
        """Register a topic (schema and channel); returns its MCAP channel id.

        `offered_qos_profiles`: the publishers' offered QoS (bag_metadata.QosProfile list),
        stored identically in metadata.yaml and in the channel metadata.
        `type_description_hash`: RIHS01 string; default: from the type's rosidl .json.
        `schema_text`: default: the ros2msg closure found through the ament index.
        Registering a known topic again with the same type returns the existing channel.
        """
        type_name = schema_mod.normalize_type_name(type_name)
        with self._lock:
            self._check_open()
            existing = self._topics.get(name)
            if existing is not None:
                if existing.info.type != type_name:
                    raise BagWriterError("topic %s is already registered with type %s, not %s"
                                         % (name, existing.info.type, type_name))
                return existing.channel_id
            profiles = list(offered_qos_profiles or ())
            for profile in profiles:
                if not isinstance(profile, bm.QosProfile):
                    raise BagWriterError('offered_qos_profiles must be QosProfile objects')
            if type_description_hash is None:
                type_description_hash = schema_mod.type_hash(type_name)
            schema_id = self._schema_ids.get(type_name)
            if schema_id is None:
                text = schema_mod.full_text(type_name) if schema_text is None else schema_text
                data = text.encode('utf-8')
                schema_id = self._mcap.register_schema(type_name, schema_encoding, data)
                self._schema_ids[type_name] = schema_id
                self._pending += len(data) + 64
            info = bm.TopicInformation(name=name, type=type_name,
                                       serialization_format=serialization_format,
                                       offered_qos_profiles=profiles,
                                       type_description_hash=type_description_hash or '')
            metadata = {'offered_qos_profiles': bm.qos_profiles_to_yaml(profiles),
                        'topic_type_hash': info.type_description_hash}
            channel_id = self._mcap.register_channel(name, serialization_format, schema_id,
                                                     metadata)
            self._pending += 256
            self._topics[name] = _Topic(info, channel_id)
            return channel_id

    def has_topic(self, name):
        with self._lock:
            return name in self._topics

    # ----------------------------------------------------------------- messages
    def write(self, topic, data, log_time, publish_time=None, sequence=None):
        """Append one serialized (CDR) message of a registered topic.

        `log_time`: receive time (ns); `publish_time`: send time (ns, default log_time);
        `sequence`: MCAP sequence (default: a per-topic counter from 1).
        """
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise BagWriterError('topic %s is not registered: call add_topic first' % topic)
            entry.sequence += 1
            seq = entry.sequence if sequence is None else sequence
            log_time = int(log_time)
            self._mcap.add_message(entry.channel_id, log_time, data,
                                   log_time if publish_time is None else int(publish_time),
                                   int(seq) & 0xFFFFFFFF)
            entry.count += 1
            self._count += 1
            if log_time < self._start:
                self._start = log_time
            if log_time > self._end:
                self._end = log_time
            self._pending += _RECORD_OVERHEAD + len(data)
            if self._pending >= self.chunk_size:
                self._flush_locked()

    def write_message(self, topic, type_name, message, log_time, publish_time=None,
                      offered_qos_profiles=(), type_description_hash=None):
        """Encode `message` (dict/object) with the type's schema and write it (no rclpy)."""
        type_name = schema_mod.normalize_type_name(type_name)
        with self._lock:
            if not self.has_topic(topic):
                self.add_topic(topic, type_name, offered_qos_profiles, type_description_hash)
            data = message_codec.encode(type_name, message)
            self.write(topic, data, log_time, publish_time)
        return data

    def write_run_description(self, description, log_time=None, offered_qos_profiles=None,
                              type_description_hash=None, topic=RUN_DESCRIPTION_TOPIC):
        """Store an ompr_msgs/RunDescription (dict of its fields) on /ompr/run_description."""
        log_time = time.time_ns() if log_time is None else int(log_time)
        fields = dict(description)
        if 'header' not in fields:
            fields['header'] = {'stamp': {'sec': log_time // 10 ** 9,
                                          'nanosec': log_time % 10 ** 9}, 'frame_id': ''}
        for key in ('run_id', 'strategy', 'path', 'mode', 'robot_file', 'robot_yaml',
                    'gains_yaml', 'parameters_yaml', 'versions_yaml'):
            fields[key] = str(fields.get(key, '') or '')
        fields['seed'] = int(fields.get('seed', 0) or 0)
        fields['control_rate'] = float(fields.get('control_rate', 0.0) or 0.0)
        offers = [LATCHED_OFFER] if offered_qos_profiles is None else offered_qos_profiles
        return self.write_message(topic, RUN_DESCRIPTION_TYPE, fields, log_time, log_time,
                                  offers, type_description_hash)

    # ----------------------------------------------------------------- custom data
    def set_custom_data(self, key, value):
        with self._lock:
            self._custom_data[str(key)] = str(value)

    def update_custom_data(self, mapping):
        with self._lock:
            for key, value in mapping.items():
                self._custom_data[str(key)] = str(value)

    # ----------------------------------------------------------------- state
    @property
    def message_count(self):
        with self._lock:
            return self._count

    @property
    def durable_message_count(self):
        with self._lock:
            return self._durable[0]

    @property
    def chunk_count(self):
        with self._lock:
            return self._chunks

    def topic_counts(self):
        with self._lock:
            return {name: t.count for name, t in self._topics.items()}

    @property
    def closed(self):
        return self._closed

    def _check_open(self):
        if self._closed:
            raise BagWriterError('bag %s is closed' % self.bag_dir)

    def flush(self):
        """Write the chunk in progress to the file (a SIGKILL after this loses nothing)."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def _flush_locked(self):
        if self._count > self._durable[0]:
            self._mcap.flush()
            self._chunks += 1
        self._pending = 0
        self._durable = (self._count, self._start, self._end)
        for entry in self._topics.values():
            entry.durable_count = entry.count

    def metadata(self, durable=False):
        """The BagMetadata of everything written so far (or only of the flushed messages)."""
        with self._lock:
            if durable:
                count, start, end = self._durable
                counts = {name: t.durable_count for name, t in self._topics.items()}
            else:
                count, start, end = self._count, self._start, self._end
                counts = {name: t.count for name, t in self._topics.items()}
            duration = end - start if count else 0
            start = start if count else bm.INT64_MAX
            topics = [bm.TopicInformation(
                name=t.info.name, type=t.info.type,
                serialization_format=t.info.serialization_format,
                offered_qos_profiles=list(t.info.offered_qos_profiles),
                type_description_hash=t.info.type_description_hash,
                message_count=counts[name]) for name, t in self._topics.items()]
            return bm.BagMetadata(
                duration_ns=duration, starting_time_ns=start, message_count=count,
                topics=topics, relative_file_paths=[self.file_name],
                files=[bm.FileInformation(path=self.file_name, starting_time_ns=start,
                                          duration_ns=duration, message_count=count)],
                custom_data=dict(self._custom_data) or None, ros_distro=self.ros_distro)

    def write_metadata_snapshot(self):
        """Flush the chunk in progress, then (atomically) write the snapshot
        metadata.yaml.partial for it.

        While recording, the snapshot always describes messages that are on disk
        (`bag_tool info` and `bag_tool repair` read it); metadata.yaml itself is written by
        close() only, after the MCAP file is complete.
        """
        with self._lock:
            self._check_open()
            self._flush_locked()
            metadata = self.metadata(durable=True)
            bm.write_atomically(self.snapshot_path, metadata.to_yaml(), sync=False)
            return metadata

    def close(self):
        """Finish the MCAP file (rosbag2 metadata record, summary, footer), fsync and close
        it, then write metadata.yaml atomically (temporary file, fsync, rename, directory
        fsync) and remove the recording's snapshot.

        Returns the final BagMetadata. Calling it again returns the same.
        """
        with self._lock:
            if self._closed:
                return self._metadata
            self._flush_locked()
            metadata = self.metadata()
            self._mcap.add_metadata('rosbag2',
                                    {'serialized_metadata': metadata.serialized_metadata()})
            self._mcap.finish()
            self._file.close(sync=self._sync_on_close)
            self._closed = True
            bm.write_atomically(self.metadata_path, metadata.to_yaml(),
                                sync=self._sync_on_close)
            if os.path.exists(self.snapshot_path):
                os.remove(self.snapshot_path)
            metadata.bag_size = directory_size(self.bag_dir)
            self._metadata = metadata
            return metadata

    def abort(self):
        """Stop writing without finishing the file (as a crash would; for tests)."""
        with self._lock:
            if not self._closed:
                self._file.close(sync=False)
                self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False
