"""
Drop recordings: MCAP files in the project's recording contract, read fast and written exactly.

The contract (see the README, "Recordings"): MCAP profile ``ros2``, schemas ``ros2msg`` with the
full definition and its dependencies as rosbag2 writes them, messages ``cdr``, channel
metadata ``offered_qos_profiles`` (rosbag2 Jazzy YAML) and ``topic_type_hash``;

* ``/drop/airspeed`` (``geometry_msgs/msg/TwistStamped``): payload velocity relative to the air,
  m/s;
* ``/drop/riser_load/<cell>`` (``geometry_msgs/msg/WrenchStamped``): cell tension |force|, N;
* ``/truth/...``: simulator truth, ignored by consumers;
* metadata ``drop`` (:class:`~decel_drag_ros.drop.DropParameters`) and ``truth`` (simulated only).

Reading uses an own streaming MCAP record reader (``struct`` plus zstd / lz4 chunk
decompression, chunks read one after the other, or merged by their start times where they
overlap in log time, holding only the chunks that overlap the current time) rather than a
generic one: it is several
times faster, and it is what lets a damaged file be answered precisely. Every record length
is checked against the file size before anything is allocated, so a corrupt length field
cannot make memory grow; a file truncated mid-chunk is read up to the damage, with a warning.

A rosbag2 bag is read as well: a directory whose ``metadata.yaml`` lists one or more ``.mcap``
files (``ros2 bag record --max-bag-size`` splits a recording so), or rosbag2's ``sqlite3``
storage (``.db3``, read with the standard library's ``sqlite3``). Several files are merged in
log-time order; a directory holding a single ``.mcap`` is read with the reader above.
"""
import heapq
import itertools
import json
import math
import os
import re
import sqlite3
import struct
import sys
import zlib
from contextlib import closing
from operator import itemgetter
from pathlib import Path, PurePosixPath
from typing import Dict, Iterator, List, NamedTuple, Optional, Tuple, Union

import lz4.frame
import zstandard
from mcap.writer import CompressionType, Writer

from .cdr import CdrError, decode_stamped6
from ..contract import AIRSPEED_TOPIC, IMU_TOPIC, RISER_LOAD_PREFIX, recording_type, tension
from ..drop import DropParameters
from ..events import AirspeedSample, RiserLoadSample


_MAGIC = b'\x89MCAP0\r\n'
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_CHUNK_INDEX, _OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX, _OP_DATA_END = 8, 11, 12, 13, 15
_OPLEN = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQI')
_FOOTER = struct.Struct('<BQQQI')
#: largest decompressed chunk accepted (bytes); rosbag2 writes 768 KiB chunks, mcap 1 MiB
MAX_CHUNK_BYTES = 1 << 28
#: rosbag2 (Jazzy) separator between a message definition and each dependency
_SEPARATOR = '=' * 80 + '\n'
# rosbag2_storage_mcap's field-type pattern, so dependencies come out in the same order
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset(('bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'))
_INFINITE = '    sec: 9223372036\n    nsec: 854775807\n'
#: rosbag2's bag directory index file
BAG_METADATA_FILE = 'metadata.yaml'
#: name of the MCAP metadata record rosbag2 (Jazzy) writes its bag metadata into
ROSBAG2_RECORD = 'rosbag2'
#: rosbag2 metadata version of the records written (Jazzy: 9)
ROSBAG2_VERSION = 9
#: rosbag2 storage ids read, and the file suffix of each
STORAGE_SUFFIXES = {'mcap': '.mcap', 'sqlite3': '.db3'}
#: messages per block read from a sqlite3 storage file or merged across files
_BLOCK = 4096


class RecordingError(Exception):
    """A recording that cannot be used, with a one-line, user-facing reason."""


class RawMessage(NamedTuple):
    """One message as stored: topic, type, log / publish time (ns) and its CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: Union[bytes, memoryview]


# ----------------------------------------------------------------------------- schemas / QoS

def _share_dirs(package: str) -> List[Path]:
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / 'share' / package for p in prefixes]


def _interface_file(msgtype: str, suffix: str) -> Path:
    """Path of ``pkg/msg/Type<suffix>`` under the ament prefixes, then ``sys.prefix``."""
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise RecordingError(f'message type {msgtype!r} is not of the form pkg/msg/Type')
    package, kind, name = parts
    for share in _share_dirs(package):
        path = share / kind / f'{name}{suffix}'
        if path.is_file():
            return path
    raise RecordingError(
        f'no {suffix} definition of {msgtype} under AMENT_PREFIX_PATH or {sys.prefix}')


def schema_text(msgtype: str) -> str:
    """
    Return the ``ros2msg`` schema of ``msgtype`` exactly as rosbag2 (Jazzy) writes it into MCAP.

    The type's ``.msg`` text, then for each dependency not yet written (depth first, in the
    sorted order of each definition's field types) a newline, 80 ``=``, ``MSG: pkg/Type`` and
    its ``.msg`` text. Definitions are the installed ones (``$AMENT_PREFIX_PATH/share``).

    Raises
    ------
    RecordingError
        When a definition is not installed.

    """
    seen = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecordingError(f'message definition of {msgtype} nests too deeply')
        package = name.split('/')[0]
        text = _interface_file(name, '.msg').read_text(encoding='utf-8')
        deps = set()
        for field_type in _FIELD_TYPE.findall(text):
            if field_type not in _PRIMITIVES:
                deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                text += '\n' + _SEPARATOR + f'MSG: {dep}\n' + expand(dep, depth - 1)
        return text

    return expand(msgtype, 50)


def type_hash(msgtype: str) -> Optional[str]:
    """Return the ``RIHS01_...`` type hash of ``msgtype`` from its ``.json``, or None."""
    try:
        description = json.loads(_interface_file(msgtype, '.json').read_text(encoding='utf-8'))
    except (RecordingError, OSError, ValueError):
        return None
    for entry in description.get('type_hashes', ()):
        if entry.get('type_name') == msgtype:
            return entry.get('hash_string')
    return None


def offered_qos_profiles(reliability: str = 'reliable', durability: str = 'volatile') -> str:
    """
    One publisher's offered QoS as rosbag2 (Jazzy, metadata version 9) writes it: YAML text.

    History is ``unknown`` with depth 0 (DDS discovery does not carry them) and the durations
    are ``RMW_DURATION_INFINITE``, as for any default publisher.
    """
    if reliability not in ('reliable', 'best_effort'):
        raise ValueError(f'reliability={reliability!r} must be reliable or best_effort')
    return ('- history: unknown\n  depth: 0\n'
            f'  reliability: {reliability}\n  durability: {durability}\n'
            f'  deadline:\n{_INFINITE}  lifespan:\n{_INFINITE}  liveliness: automatic\n'
            f'  liveliness_lease_duration:\n{_INFINITE}  avoid_ros_namespace_conventions: false')


# ----------------------------------------------------------------------------- writing

def rosbag2_metadata(file_name: str, topics: List[tuple], start_ns: int, end_ns: int,
                     ros_distro: str) -> str:
    """
    Return the bag metadata of one MCAP file as rosbag2 (Jazzy) serializes it: YAML text.

    It goes into the file's ``rosbag2`` record (the ``rosbag2_bagfile_information`` of a
    ``metadata.yaml``, version 9).

    Parameters
    ----------
    file_name : str
        The file's name (its ``relative_file_paths`` entry).
    topics : list of tuple
        ``(topic, type, offered_qos_profiles YAML, type hash or None, message count)``.
    start_ns, end_ns : int
        Log times of the first and last message, ns since the epoch.
    ros_distro : str
        The ROS distribution recorded (``$ROS_DISTRO`` of the recorder).

    """
    import yaml
    count = sum(t[4] for t in topics)

    def span() -> dict:   # a new mapping at each use: no YAML anchors in the text
        return {'duration': {'nanoseconds': end_ns - start_ns},
                'starting_time': {'nanoseconds_since_epoch': start_ns}}
    information = {
        'version': ROSBAG2_VERSION, 'storage_identifier': 'mcap', **span(),
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {'name': topic, 'type': msgtype, 'serialization_format': 'cdr',
                                'offered_qos_profiles': yaml.safe_load(qos),
                                'type_description_hash': rihs or ''},
             'message_count': n}
            for topic, msgtype, qos, rihs, n in topics],
        'compression_format': '', 'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name, **span(), 'message_count': count}],
        'custom_data': {}, 'ros_distro': ros_distro}
    return yaml.safe_dump(information, sort_keys=False, default_flow_style=False)


class RecordingWriter:
    """
    Write an MCAP recording in the contract (deterministic: same calls, same bytes).

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size target, bytes.
    ros_distro : str, optional
        When given, :meth:`close` writes rosbag2's ``rosbag2`` metadata record as rosbag2
        (Jazzy) does: key ``serialized_metadata``, the bag's metadata (:func:`rosbag2_metadata`)
        naming this ROS distribution.

    """

    def __init__(self, path, compression: str = 'zstd', chunk_size: int = 1 << 20,
                 ros_distro: Optional[str] = None):
        kinds = {'zstd': CompressionType.ZSTD,
                 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}
        if compression not in kinds:
            raise ValueError(f'compression={compression!r} must be one of {", ".join(kinds)}')
        self.path = Path(path)
        self.ros_distro = ros_distro
        self._topics: Dict[str, Tuple[str, str, Optional[str]]] = {}
        self._span: List[int] = []   # [first, last] log time written, ns
        self._file = open(self.path, 'wb')
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kinds[compression])
        self._writer.start(profile='ros2', library='decel_drag_ros')
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, int] = {}
        self._sequence: Dict[str, int] = {}

    def add_channel(self, topic: str, msgtype: str, reliability: str = 'reliable') -> None:
        """Declare ``topic`` of type ``msgtype`` (e.g. ``geometry_msgs/msg/WrenchStamped``)."""
        if topic in self._channels:
            raise ValueError(f'channel {topic} already added')
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding='ros2msg', data=schema_text(msgtype).encode('utf-8'))
        metadata = {'offered_qos_profiles': offered_qos_profiles(reliability)}
        rihs = type_hash(msgtype)
        if rihs:
            metadata['topic_type_hash'] = rihs
        self._topics[topic] = (msgtype, metadata['offered_qos_profiles'], rihs)
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[msgtype],
            metadata=metadata)
        self._sequence[topic] = 0

    def write(self, topic: str, log_time_ns: int, data: bytes,
              publish_time_ns: Optional[int] = None) -> None:
        """Write one CDR message on ``topic`` at ``log_time_ns`` (publish time defaults to it)."""
        try:
            channel = self._channels[topic]
        except KeyError:
            raise ValueError(f'channel {topic} was not added') from None
        self._sequence[topic] += 1
        log_time_ns = int(log_time_ns)
        span = self._span
        if not span:
            span += [log_time_ns, log_time_ns]
        elif log_time_ns < span[0]:
            span[0] = log_time_ns
        elif log_time_ns > span[1]:
            span[1] = log_time_ns
        self._writer.add_message(channel, log_time_ns, data,
                                 int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                 self._sequence[topic])

    def add_metadata(self, name: str, values: Dict[str, str]) -> None:
        """Write a metadata record (name -> string values)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})

    def close(self) -> None:
        """Write the summary and close the file."""
        if self._file.closed:
            return
        if self.ros_distro is not None:
            start, end = self._span or (0, 0)
            topics = [(topic, msgtype, qos, rihs, self._sequence[topic])
                      for topic, (msgtype, qos, rihs) in self._topics.items()]
            self._writer.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': rosbag2_metadata(
                file_name=self.path.name, topics=topics, start_ns=start, end_ns=end,
                ros_distro=self.ros_distro)})
        self._writer.finish()
        self._file.close()

    def __enter__(self) -> 'RecordingWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ----------------------------------------------------------------------------- reading

def _string(buf, pos: int, end: int) -> Tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > end:
        raise struct.error('string runs past its record')
    return bytes(buf[pos:pos + n]).decode('utf-8'), pos + n


def _string_map(buf, pos: int, end: int) -> Tuple[Dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    stop = pos + n
    if stop > end:
        raise struct.error('map runs past its record')
    values = {}
    while pos < stop:
        key, pos = _string(buf, pos, stop)
        values[key], pos = _string(buf, pos, stop)
    return values, stop


class _Chunk(NamedTuple):
    offset: int          # file offset of the chunk record
    start_ns: int
    end_ns: int


def is_bag_directory(path) -> bool:
    """
    Return True when ``path`` is a directory holding a rosbag2 bag.

    A ``metadata.yaml`` or a ``.db3`` file (one recording; a directory of ``.mcap`` files alone may
    hold several).
    """
    path = Path(path)
    return path.is_dir() and ((path / BAG_METADATA_FILE).is_file()
                              or any(path.glob('*' + STORAGE_SUFFIXES['sqlite3'])))


def bag_files(path) -> Tuple[str, List[Path]]:
    """
    Return the storage id (``mcap`` or ``sqlite3``) and the storage files of recording ``path``.

    ``path`` is a ``.mcap`` or ``.db3`` file, a rosbag2 bag directory (its ``metadata.yaml``
    lists the files, in order) or a directory holding a single ``.mcap`` or ``.db3`` file.

    Raises
    ------
    RecordingError
        No bag in the directory, a bad ``metadata.yaml``, a listed file missing, an unknown
        storage id.

    """
    path = Path(path)
    if not path.is_dir():
        return ('sqlite3' if path.suffix == STORAGE_SUFFIXES['sqlite3'] else 'mcap'), [path]
    if (path / BAG_METADATA_FILE).is_file():
        return _listed_files(path / BAG_METADATA_FILE)
    found = {storage: sorted(path.glob('*' + suffix))
             for storage, suffix in STORAGE_SUFFIXES.items()}
    kinds = [(storage, files) for storage, files in found.items() if files]
    if len(kinds) == 1 and len(kinds[0][1]) == 1:
        return kinds[0]
    counts = ' and '.join(f'{len(files)} {STORAGE_SUFFIXES[storage]} files'
                          for storage, files in found.items())
    raise RecordingError(f'{path} is a directory with {counts} and no {BAG_METADATA_FILE}: '
                         f'give one recording file or a rosbag2 bag directory')


def _listed_files(metadata_file: Path) -> Tuple[str, List[Path]]:
    """(storage id, files) from a rosbag2 ``metadata.yaml``."""
    import yaml
    try:
        document = yaml.safe_load(metadata_file.read_text(encoding='utf-8'))
        information = document['rosbag2_bagfile_information']
        storage = information['storage_identifier']
        listed = information['relative_file_paths']
        compression = information.get('compression_mode') or ''
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise RecordingError(f'cannot read {metadata_file}: {exc}') from None
    except (KeyError, TypeError) as exc:
        raise RecordingError(f'{metadata_file}: not a rosbag2 bag metadata file '
                             f'(no rosbag2_bagfile_information {exc})') from None
    if storage not in STORAGE_SUFFIXES:
        raise RecordingError(f'{metadata_file}: storage_identifier {storage!r} is not read '
                             f'(known: {", ".join(STORAGE_SUFFIXES)})')
    if compression:
        raise RecordingError(f'{metadata_file}: compression_mode {compression!r} is not read '
                             f'(decompress the bag with ros2 bag convert)')
    if not isinstance(listed, list) or not listed or \
            not all(isinstance(name, str) and name for name in listed):
        raise RecordingError(f'{metadata_file}: relative_file_paths lists no files')
    # the files are in the bag directory (older versions prefix the directory's name)
    files = [metadata_file.parent / PurePosixPath(name).name for name in listed]
    for name, file in zip(listed, files):
        if not file.is_file():
            raise RecordingError(f'{metadata_file}: lists {name}, which is not in '
                                 f'{metadata_file.parent}')
    return storage, files


class _Sqlite3File:
    """
    One file of rosbag2's ``sqlite3`` storage.

    (tables ``topics`` and ``messages``), with the message interface :class:`Recording` merges
    (``channels``, ``_channel_ids``, ``_counts``, ``_blocks``). Publish times are the log times
    (the storage keeps one time stamp).
    """

    def __init__(self, path: Path):
        self.path = path
        self.warnings: List[str] = []
        self.truncated: Optional[str] = None
        self.metadata: Dict[str, Dict[str, str]] = {}
        self._channel_ids: Dict[int, Tuple[str, str]] = {}
        if not path.is_file():
            raise RecordingError(f'cannot read {path}: No such file')
        with closing(self._connect()) as db:
            try:
                for tid, topic, msgtype in db.execute('SELECT id, name, type FROM topics'):
                    self._channel_ids[tid] = (topic, msgtype)
                self._counts = dict(db.execute(
                    'SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id'))
                tables = {name for (name,) in db.execute(
                    "SELECT name FROM sqlite_master WHERE type = 'table'")}
                if 'metadata' in tables:
                    for (text,) in db.execute('SELECT metadata FROM metadata ORDER BY id'):
                        self.metadata[ROSBAG2_RECORD] = {'serialized_metadata': text}
            except sqlite3.Error as exc:
                raise RecordingError(f'{path}: not rosbag2 sqlite3 storage ({exc})') from None
        self.channels = {topic: msgtype for topic, msgtype in self._channel_ids.values()}

    def _connect(self):
        try:
            return sqlite3.connect(self.path.resolve().as_uri() + '?mode=ro', uri=True)
        except sqlite3.Error as exc:
            raise RecordingError(f'cannot read {self.path}: {exc}') from None

    def _blocks(self, wanted, ordered: bool = True) -> Iterator[list]:
        """
        Yield lists of (log_ns, topic_id, publish_ns, data) on the topics ``wanted``.

        In log-time order (ties in storage order, as rosbag2 plays them), or storage order.
        """
        ids = sorted(wanted)
        if not ids:
            return
        query = (f'SELECT timestamp, topic_id, data FROM messages WHERE topic_id IN '
                 f'({", ".join("?" * len(ids))}) ORDER BY {"timestamp, " if ordered else ""}id')
        with closing(self._connect()) as db:
            try:
                cursor = db.execute(query, ids)
                while True:
                    rows = cursor.fetchmany(_BLOCK)
                    if not rows:
                        return
                    yield [(t, tid, t, data) for t, tid, data in rows]
            except sqlite3.Error as exc:
                raise RecordingError(f'{self.path}: corrupted sqlite3 storage ({exc})') from None


class Recording:
    """
    A drop recording, opened and indexed: an MCAP file or a rosbag2 bag.

    Parameters
    ----------
    path : str or Path
        A ``.mcap`` file (read by this module's MCAP reader); a rosbag2 bag directory: its
        ``metadata.yaml`` lists one or more ``.mcap`` or ``.db3`` files, merged in log-time
        order (a directory with a single ``.mcap`` or ``.db3`` file needs no
        ``metadata.yaml``); or a ``.db3`` file.

    Attributes
    ----------
    path : Path
        The ``.mcap`` file read (also when given its directory), else the bag directory or
        ``.db3`` file.
    channels : dict
        Topic -> message type (``'geometry_msgs/msg/WrenchStamped'``).
    metadata : dict
        Metadata record name -> values.
    warnings : list of str
        What was wrong but survivable (e.g. truncation: how much was read).

    Raises
    ------
    RecordingError
        Missing file, not MCAP, corrupted summary or records, a length field beyond the file;
        for a bag: see :func:`bag_files`, a file that is not rosbag2 sqlite3 storage, a topic
        whose type differs between the files.

    """

    def __init__(self, path):
        self.path = Path(path)
        storage, files = bag_files(self.path)
        self.channels: Dict[str, str] = {}
        self.metadata: Dict[str, Dict[str, str]] = {}
        self.warnings: List[str] = []
        #: the truncation warning when the file ends inside a record (else None)
        self.truncated: Optional[str] = None
        self._schemas: Dict[int, str] = {}
        self._channel_ids: Dict[int, Tuple[str, str]] = {}
        self._counts: Optional[Dict[int, int]] = None
        self._chunks: List[_Chunk] = []
        self._data_end: Optional[int] = None   # where sequential reading stops
        self._truncated_at: Optional[int] = None
        #: the storage files merged (None: this object reads its one MCAP file itself)
        self._parts: Optional[list] = None
        if storage == 'mcap' and len(files) == 1:
            self.path = files[0]
            self._open_file()
        else:
            self._open_parts([Recording(file) if storage == 'mcap' else _Sqlite3File(file)
                              for file in files])

    def _open_file(self) -> None:
        try:
            self._size = self.path.stat().st_size
            with open(self.path, 'rb') as f:
                self._open(f)
        except OSError as exc:
            raise RecordingError(f'cannot read {self.path}: {exc.strerror or exc}') from None
        except (struct.error, UnicodeDecodeError, ValueError) as exc:
            raise RecordingError(f'{self.path}: corrupted MCAP structure ({exc})') from None

    # -- opening
    def _open_parts(self, parts: list) -> None:
        """
        Unify the channels and metadata of several storage files.

        (a topic is one channel; a later file's metadata record wins over an earlier one of the
        same name).
        """
        self._parts, self._part_ids, self._counts = parts, [], {}
        ids: Dict[str, int] = {}
        for part in parts:
            to_global = {}
            for cid, (topic, msgtype) in sorted(part._channel_ids.items()):
                known = self.channels.setdefault(topic, msgtype)
                if known != msgtype:
                    raise RecordingError(f'{self.path}: topic {topic} has type {known} in one '
                                         f'file and {msgtype} in {part.path.name}')
                to_global[cid] = ids.setdefault(topic, len(ids))
                self._channel_ids[to_global[cid]] = (topic, msgtype)
            for cid, n in (part._counts or {}).items():
                if cid in to_global:
                    self._counts[to_global[cid]] = self._counts.get(to_global[cid], 0) + n
            self._part_ids.append(to_global)
            self.metadata.update(part.metadata)
            self.warnings += [f'{part.path.name}: {w}' for w in part.warnings]
            if part.truncated is not None and self.truncated is None:
                self.truncated = f'{part.truncated} ({part.path.name})'

    def _part_blocks(self, wanted, ordered: bool) -> List[Iterator[list]]:
        """Per storage file, its blocks on the channels ``wanted`` with the unified ids."""
        streams = []
        for part, to_global in zip(self._parts, self._part_ids):
            local = {cid for cid, gid in to_global.items() if gid in wanted}
            streams.append(
                [(t, to_global[cid], p, d) for t, cid, p, d in block]
                for block in part._blocks(local, ordered))
        return streams

    def _merged_parts(self, wanted, ordered: bool) -> Iterator[list]:
        """
        Yield the messages of every storage file (each in log-time order) merged in log-time order.

        (ties in file order), in blocks; file after file when not ``ordered``.
        """
        streams = self._part_blocks(wanted, ordered)
        if not ordered or len(streams) == 1:
            for stream in streams:
                yield from stream
            return
        merged = heapq.merge(*map(itertools.chain.from_iterable, streams), key=itemgetter(0))
        while True:
            block = list(itertools.islice(merged, _BLOCK))
            if not block:
                return
            yield block

    def _open(self, f) -> None:
        head = f.read(len(_MAGIC))
        if head != _MAGIC:
            raise RecordingError(f'{self.path} is not an MCAP file (no MCAP magic at its start)')
        summary = None
        if self._size >= 2 * len(_MAGIC) + 9 + _FOOTER.size:
            f.seek(self._size - len(_MAGIC) - _FOOTER.size)
            tail = f.read(_FOOTER.size + len(_MAGIC))
            if tail[-len(_MAGIC):] == _MAGIC:
                op, length, summary_start, _, _ = _FOOTER.unpack_from(tail)
                if op != _OP_FOOTER or length != 20:
                    raise RecordingError(f'{self.path}: corrupted MCAP footer')
                footer_at = self._size - len(_MAGIC) - _FOOTER.size
                if summary_start:
                    if not len(_MAGIC) < summary_start <= footer_at:
                        raise RecordingError(f'{self.path}: corrupted MCAP footer '
                                             f'(summary offset {summary_start} outside the file)')
                    f.seek(summary_start)
                    summary = f.read(footer_at - summary_start)
                self._data_end = summary_start or footer_at
        if summary is not None:
            self._read_summary(f, summary)
        else:
            self._scan(f)

    def _check_length(self, offset: int, length: int, limit: int) -> None:
        if offset + 9 + length > limit:
            raise RecordingError(f'{self.path}: corrupted record at byte {offset}: its length '
                                 f'field claims {length} bytes, only '
                                 f'{max(limit - offset - 9, 0)} remain')

    def _read_summary(self, f, summary: bytes) -> None:
        pos, metadata_offsets, counts = 0, [], None
        while pos < len(summary):
            op, length = _OPLEN.unpack_from(summary, pos)
            self._check_length(pos, length, len(summary))
            body, end = pos + 9, pos + 9 + length
            if op == _OP_SCHEMA:
                self._add_schema(summary, body, end)
            elif op == _OP_CHANNEL:
                self._add_channel(summary, body, end)
            elif op == _OP_CHUNK_INDEX:
                start_ns, end_ns, offset = struct.unpack_from('<QQQ', summary, body)
                self._chunks.append(_Chunk(offset, start_ns, end_ns))
            elif op == _OP_STATISTICS:
                # message_count u64, schema u16, channel u32, attachment u32, metadata u32,
                # chunk u32, start u64, end u64, then map<u16, u64> of per-channel counts
                (n,) = _U32.unpack_from(summary, body + 42)
                table = body + 46
                counts = {cid: c for cid, c in struct.iter_unpack('<HQ', summary[table:table + n])}
            elif op == _OP_METADATA_INDEX:
                (offset,) = _U64.unpack_from(summary, body)
                metadata_offsets.append(offset)
            pos = end
        for offset in metadata_offsets:
            f.seek(offset)
            op, length = _OPLEN.unpack(f.read(9))
            self._check_length(offset, length, self._size)
            if op != _OP_METADATA:
                raise RecordingError(f'{self.path}: corrupted metadata index '
                                     f'(no metadata record at byte {offset})')
            self._add_metadata(f.read(length), 0, length)
        self._counts = counts
        if not self._chunks:
            self._index_chunks(f)
        self._chunks.sort()
        if self._counts is None:
            self._counts = self._count_messages()

    def _scan(self, f) -> None:
        """Index a file without a summary (truncated, or written without one) by reading it all."""
        f.seek(len(_MAGIC))
        counts: Dict[int, int] = {}
        last_ns = None
        for offset, op, content, complete in self._top_records(f):
            if op == _OP_METADATA:
                self._add_metadata(content, 0, len(content))
            elif op == _OP_CHUNK:
                records = self._chunk_records(content, offset, complete)
                if records is None:
                    continue
                start_ns, end_ns = _CHUNK_HEAD.unpack_from(content)[:2]
                self._chunks.append(_Chunk(offset, start_ns, end_ns))
                for op2, buf, body, end in self._records(records, offset, complete):
                    if op2 == _OP_SCHEMA:
                        self._add_schema(buf, body, end)
                    elif op2 == _OP_CHANNEL:
                        self._add_channel(buf, body, end)
                    elif op2 == _OP_MESSAGE:
                        cid, _, log_ns, _ = _MSG.unpack_from(buf, body)
                        counts[cid] = counts.get(cid, 0) + 1
                        last_ns = log_ns if last_ns is None else max(last_ns, log_ns)
            elif op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                if op == _OP_SCHEMA:
                    self._add_schema(content, 0, len(content))
                elif op == _OP_CHANNEL:
                    self._add_channel(content, 0, len(content))
                elif complete:
                    cid, _, log_ns, _ = _MSG.unpack_from(content, 0)
                    counts[cid] = counts.get(cid, 0) + 1
                    last_ns = log_ns if last_ns is None else max(last_ns, log_ns)
        self._counts = counts
        if self._truncated_at is not None:
            upto = (f'up to t={last_ns * 1e-9:.3f} s' if last_ns is not None
                    else 'none of them complete')
            self.truncated = (f'truncated: read {self._size} of {self._truncated_at} bytes '
                              f'(file ends inside a record); {sum(counts.values())} messages '
                              f'recovered, {upto}')
            self.warnings.append(self.truncated)

    def _top_records(self, f) -> Iterator[Tuple[int, int, bytes, bool]]:
        """Top-level records from the current position: (offset, opcode, content, complete)."""
        offset = f.tell()
        limit = self._data_end if self._data_end is not None else self._size
        while offset < limit:
            head = f.read(9)
            if len(head) < 9:
                self._truncated_at = self._truncated_at or offset + 9
                return
            op, length = _OPLEN.unpack(head)
            if op == _OP_FOOTER or op == _OP_DATA_END:
                return
            if offset + 9 + length > limit:
                if self._data_end is not None:
                    self._check_length(offset, length, limit)
                self._truncated_at = offset + 9 + length
                if op == _OP_CHUNK:      # the chunk's beginning may still hold whole messages
                    yield offset, op, f.read(limit - offset - 9), False
                return
            if op in (_OP_CHUNK, _OP_METADATA, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                yield offset, op, f.read(length), True
            else:
                f.seek(length, os.SEEK_CUR)
            offset += 9 + length

    def _chunk_records(self, content: bytes, offset: int, complete: bool):
        """Decompressed records of a chunk record's content (None: too little of it to decode)."""
        try:
            _, _, size, crc = _CHUNK_HEAD.unpack_from(content)
            compression, pos = _string(content, _CHUNK_HEAD.size, len(content))
            (n,) = _U64.unpack_from(content, pos)
        except struct.error:
            if complete:
                raise RecordingError(
                    f'{self.path}: corrupted chunk header at byte {offset}') from None
            return None
        pos += 8
        data = content[pos:pos + n]
        if size > MAX_CHUNK_BYTES or (complete and pos + n != len(content)):
            raise RecordingError(f'{self.path}: corrupted chunk at byte {offset} '
                                 f'(claims {size} bytes uncompressed, {n} compressed)')
        try:
            if compression == 'zstd':
                if complete:
                    records = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
                else:
                    records = zstandard.ZstdDecompressor().decompressobj().decompress(data)
            elif compression == 'lz4':
                if complete:
                    records = lz4.frame.decompress(data)
                else:
                    records = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size)
            elif compression == '':
                records = data
            else:
                raise RecordingError(f'{self.path}: chunk at byte {offset} uses unsupported '
                                     f'compression {compression!r}')
        except (zstandard.ZstdError, RuntimeError) as exc:
            raise RecordingError(
                f'{self.path}: corrupted chunk at byte {offset} ({exc})') from None
        if complete and (len(records) != size or (crc and zlib.crc32(records) != crc)):
            raise RecordingError(
                f'{self.path}: corrupted chunk at byte {offset} (CRC or size mismatch)')
        return records

    def _records(self, buf, offset: int, complete: bool):
        """(opcode, buf, body, end) of the records in a decompressed chunk."""
        pos, n = 0, len(buf)
        while pos + 9 <= n:
            op, length = _OPLEN.unpack_from(buf, pos)
            end = pos + 9 + length
            if end > n:
                if complete:
                    raise RecordingError(
                        f'{self.path}: corrupted record in the chunk at byte {offset}')
                return
            yield op, buf, pos + 9, end
            pos = end
        if complete and pos != n:
            raise RecordingError(f'{self.path}: corrupted record in the chunk at byte {offset}')

    def _add_schema(self, buf, body: int, end: int) -> None:
        (sid,) = _U16.unpack_from(buf, body)
        name, _ = _string(buf, body + 2, end)
        self._schemas[sid] = name

    def _add_channel(self, buf, body: int, end: int) -> None:
        cid, sid = struct.unpack_from('<HH', buf, body)
        topic, _ = _string(buf, body + 4, end)
        if sid and sid not in self._schemas:
            raise RecordingError(f'{self.path}: channel {topic} refers to an unknown schema {sid}')
        msgtype = self._schemas.get(sid, '')
        self._channel_ids[cid] = (topic, msgtype)
        self.channels[topic] = msgtype

    def _add_metadata(self, buf, body: int, end: int) -> None:
        name, pos = _string(buf, body, end)
        self.metadata[name], _ = _string_map(buf, pos, end)

    # -- message stream
    def _chunk_buffers(self) -> Iterator[Tuple[int, bytes, bool]]:
        """(offset, records, complete) for each chunk in file order, or top-level message runs."""
        with open(self.path, 'rb') as f:
            f.seek(len(_MAGIC))
            for offset, op, content, complete in self._top_records(f):
                if op == _OP_CHUNK:
                    records = self._chunk_records(content, offset, complete)
                    if records is not None:
                        yield offset, records, complete
                elif op == _OP_MESSAGE and complete:
                    yield offset, _OPLEN.pack(op, len(content)) + content, True

    def _chunk_messages(self, offset: int, buf, complete: bool, wanted) -> list:
        """
        Return (log_ns, channel_id, publish_ns, data) of one chunk's messages on ``wanted``.

        The messages are on the channels ``wanted``, sorted by log time.
        """
        out = []
        append = out.append
        unpack_head, unpack_msg = _OPLEN.unpack_from, _MSG.unpack_from
        known = self._channel_ids
        view = memoryview(buf)
        pos, n, last, ordered = 0, len(buf), -1, True
        while pos + 9 <= n:
            op, length = unpack_head(buf, pos)
            end = pos + 9 + length
            if end > n:
                if complete:
                    raise RecordingError(
                        f'{self.path}: corrupted record in the chunk at byte {offset}')
                break
            if op == 5 and length >= 22:
                cid, _, log_ns, pub_ns = unpack_msg(buf, pos + 9)
                if cid in wanted:
                    if log_ns < last:
                        ordered = False
                    last = log_ns
                    append((log_ns, cid, pub_ns, view[pos + 31:end]))
                elif cid not in known:
                    raise RecordingError(f'{self.path}: corrupted message (unknown channel {cid}) '
                                         f'in the chunk at byte {offset}')
            pos = end
        if not ordered:
            out.sort(key=lambda m: m[0])
        return out

    def _blocks(self, wanted, ordered: bool = True) -> Iterator[list]:
        """
        Yield lists of (log_ns, channel_id, publish_ns, data) that concatenate in log-time order.

        In file order when not ``ordered``.

        Chunks that follow one another in log time are read one after the other; chunks that
        overlap in log time (or come out of log-time order in the file) are merged by
        :meth:`_merged`, which holds only the chunks overlapping the current log time.
        """
        if self._parts is not None:
            return self._merged_parts(wanted, ordered)
        chunks = self._chunks
        if ordered and any(b.start_ns < a.end_ns for a, b in zip(chunks, chunks[1:])):
            return self._merged(wanted)
        return (self._chunk_messages(o, b, c, wanted) for o, b, c in self._chunk_buffers())

    def _merged(self, wanted) -> Iterator[list]:
        """
        Yield the messages of overlapping chunks in log-time order, with bounded memory.

        Chunks are read by their offsets in the order of their start times; a chunk is read
        only once the merge has reached its start time, and dropped once its last message is
        out, so memory holds the chunks that overlap the current log time (plus the messages
        stored outside chunks, streamed in file order).
        """
        chunks = sorted(self._chunks, key=lambda c: (c.start_ns, c.offset))
        count, heap, seq = len(chunks), [], 0
        heappush, heappop = heapq.heappush, heapq.heappop

        def push(batches) -> None:
            nonlocal seq
            for batch in batches:
                if batch:
                    seq += 1
                    heappush(heap, (batch[0][0], seq, batch, 0, batches))
                    return

        with open(self.path, 'rb') as f, open(self.path, 'rb') as loose:
            push(self._loose_batches(loose, wanted))
            k = 0
            while True:
                while k < count and (not heap or chunks[k].start_ns <= heap[0][0]):
                    push(iter((self._read_chunk(f, chunks[k].offset, wanted),)))
                    k += 1
                if not heap:
                    return
                _, order, batch, i, batches = heappop(heap)
                limit = heap[0][0] if heap else math.inf
                if k < count and chunks[k].start_ns < limit:
                    limit = chunks[k].start_ns
                j, n = i + 1, len(batch)
                while j < n and batch[j][0] <= limit:
                    j += 1
                yield batch if i == 0 and j == n else batch[i:j]
                if j < n:
                    heappush(heap, (batch[j][0], order, batch, j, batches))
                else:
                    push(batches)

    def _read_chunk(self, f, offset: int, wanted) -> list:
        """Return the messages (see :meth:`_chunk_messages`) of the chunk record at ``offset``."""
        limit = self._data_end if self._data_end is not None else self._size
        f.seek(offset)
        head = f.read(9)
        if len(head) < 9:
            return []
        op, length = _OPLEN.unpack(head)
        if op != _OP_CHUNK:
            raise RecordingError(f'{self.path}: corrupted chunk index (no chunk at byte {offset})')
        complete = offset + 9 + length <= limit
        if not complete and self._data_end is not None:
            self._check_length(offset, length, limit)
        content = f.read(length if complete else max(limit - offset - 9, 0))
        records = self._chunk_records(content, offset, complete)
        return [] if records is None else self._chunk_messages(offset, records, complete, wanted)

    def _loose_batches(self, f, wanted) -> Iterator[list]:
        """Yield runs of the messages stored outside chunks, in file order (chunks skipped)."""
        limit = self._data_end if self._data_end is not None else self._size
        offset = len(_MAGIC)
        f.seek(offset)
        run = []
        while offset + 9 <= limit:
            head = f.read(9)
            if len(head) < 9:
                break
            op, length = _OPLEN.unpack(head)
            if op == _OP_FOOTER or op == _OP_DATA_END or offset + 9 + length > limit:
                break
            if op == _OP_MESSAGE:
                record = head + f.read(length)
                run += self._chunk_messages(offset, record, True, wanted)
                if len(run) >= 1024:
                    yield sorted(run, key=lambda m: m[0])
                    run = []
            else:
                f.seek(length, os.SEEK_CUR)
            offset += 9 + length
        if run:
            yield sorted(run, key=lambda m: m[0])

    def _index_chunks(self, f) -> None:
        """
        Read the chunks' offsets and log-time spans from their own headers.

        For a summary without chunk indexes; no chunk content is read.
        """
        limit = self._data_end if self._data_end is not None else self._size
        offset = len(_MAGIC)
        f.seek(offset)
        while offset + 9 <= limit:
            head = f.read(9)
            if len(head) < 9:
                break
            op, length = _OPLEN.unpack(head)
            if op == _OP_FOOTER or op == _OP_DATA_END:
                break
            self._check_length(offset, length, limit)
            if op == _OP_CHUNK and length >= 16:
                start_ns, end_ns = struct.unpack('<QQ', f.read(16))
                self._chunks.append(_Chunk(offset, start_ns, end_ns))
                f.seek(length - 16, os.SEEK_CUR)
            else:
                f.seek(length, os.SEEK_CUR)
            offset += 9 + length

    def _count_messages(self) -> Dict[int, int]:
        counts: Dict[int, int] = {}
        for block in self._blocks(set(self._channel_ids), ordered=False):
            for m in block:
                counts[m[1]] = counts.get(m[1], 0) + 1
        return counts

    def messages(self, topics=None) -> Iterator[RawMessage]:
        """
        Yield the stored messages in log-time order: all, or those on ``topics``.

        Raises
        ------
        RecordingError
            On corrupted data met while reading (a truncated end just stops the stream).

        """
        ids = self._channel_ids
        chosen = None if topics is None else set(topics)
        wanted = {cid for cid, (t, _) in ids.items() if chosen is None or t in chosen}
        for block in self._blocks(wanted):
            for log_ns, cid, pub_ns, data in block:
                topic, msgtype = ids[cid]
                yield RawMessage(topic, msgtype, log_ns, pub_ns, data)

    def riser_topics(self) -> List[str]:
        """Return the contract's riser load topics present, sorted."""
        return sorted(t for t in self.channels if t.startswith(RISER_LOAD_PREFIX))

    def check_contract(self) -> None:
        """
        Raise :class:`RecordingError` unless the recording keeps the contract.

        The contract topics must have the contract's types, and a riser load topic or the
        payload IMU topic must exist.
        """
        for topic, msgtype in sorted(self.channels.items()):
            required = recording_type(topic)
            if required and msgtype != required:
                raise RecordingError(f'{self.path}: topic {topic} has type {msgtype or "(none)"}, '
                                     f'the recording contract requires {required}')
        if not self.riser_topics() and IMU_TOPIC not in self.channels:
            raise RecordingError(f'{self.path}: no riser load topics ({RISER_LOAD_PREFIX}<cell>) '
                                 f'nor {IMU_TOPIC} in the recording')

    def events(self) -> Iterator[Union[AirspeedSample, RiserLoadSample]]:
        """
        Yield the contract topics' messages as core input events, in log-time order.

        ``/drop/airspeed`` -> :class:`AirspeedSample` (``twist.linear``, m/s);
        ``/drop/riser_load/<cell>`` -> :class:`RiserLoadSample` with tension |force| (N), negative
        when force.z is (a cell's noise around zero keeps its sign).
        Stamps are ``header.stamp`` (s). Other topics are skipped.

        Raises
        ------
        RecordingError
            Contract violations (:meth:`check_contract`), undecodable messages, corrupted data.

        """
        self.check_contract()
        dispatch = {}
        for cid, (topic, _) in self._channel_ids.items():
            if topic == AIRSPEED_TOPIC:
                dispatch[cid] = (True, topic, '')
            elif topic.startswith(RISER_LOAD_PREFIX):
                dispatch[cid] = (False, topic, topic[len(RISER_LOAD_PREFIX):])
        decode = decode_stamped6
        for block in self._blocks(set(dispatch)):
            for log_ns, cid, _, data in block:
                is_airspeed, topic, cell = dispatch[cid]
                try:
                    stamp, frame_id, x, y, z, _, _, _ = decode(data)
                except CdrError as exc:
                    raise RecordingError(f'{self.path}: undecodable message on {topic} at '
                                         f't={log_ns * 1e-9:.3f} s ({exc})') from None
                if is_airspeed:
                    yield AirspeedSample(topic, stamp, x, y, z, frame_id)
                else:
                    yield RiserLoadSample(topic, stamp, cell, tension(x, y, z))

    def message_counts(self) -> Dict[str, int]:
        """Topic -> number of messages (for a truncated file: those recovered)."""
        counts = {topic: 0 for topic in self.channels}
        for cid, n in (self._counts or {}).items():
            if cid in self._channel_ids:
                counts[self._channel_ids[cid][0]] += n
        return counts

    # -- metadata
    def drop_parameters(self, overrides: Optional[dict] = None) -> DropParameters:
        """
        Return the drop parameters from the ``drop`` metadata; ``overrides`` (name -> value) win.

        Raises
        ------
        RecordingError
            No ``drop`` metadata and incomplete overrides, or a non-physical value (named).

        """
        values = dict(self.metadata.get('drop', {}))
        values.update({k: v for k, v in (overrides or {}).items() if v is not None})
        try:
            return DropParameters.from_mapping(values)
        except ValueError as exc:
            where = '' if 'drop' in self.metadata else \
                ' (the recording has no "drop" metadata; give them as parameters)' \
                if self.truncated is None else \
                f' (the recording is {self.truncated}; no "drop" metadata was read: it may ' \
                f'have been cut off; give them as parameters)'
            raise RecordingError(f'{self.path}: {exc}{where}') from None

    def truth(self) -> Optional[Dict[str, float]]:
        """Return the ``truth`` metadata as floats (simulated recordings), else None."""
        values = self.metadata.get('truth')
        if values is None:
            return None
        try:
            return {k: float(v) for k, v in values.items()}
        except ValueError as exc:
            raise RecordingError(f'{self.path}: bad "truth" metadata ({exc})') from None
