"""A block of samples' messages into a rosbags MCAP bag at once, the bytes rosbags writes.

A bag of a run holds, for each sample, the same few messages (one per topic) of a fixed
size each. Written one ``Writer.write`` call at a time they cost rosbags about 6 µs a
message in Python (a record built field by field); :func:`write_frames` builds the
records of a whole block with numpy and hands rosbags' MCAP writer the same bytes, the
same message index and the same chunk boundaries as those calls would
(``test_bag.py::test_a_bag_written_in_frames_is_the_bag_rosbags_writes_message_by_message``
compares the files byte for byte). Where the writer is not the one this follows
(another storage plugin, per-message compression, a rosbags whose MCAP writer keeps
other fields), it writes the messages one by one through ``Writer.write``.
"""

from __future__ import annotations

import numpy as np

#: An MCAP Message record up to its data: opcode, record length, channel id, sequence,
#: log time, publish time (little-endian, packed: 31 bytes).
RECORD_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                        ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
MESSAGE_OPCODE = 0x05


def payloads(head: bytes, values: np.ndarray) -> np.ndarray:
    """Each row's message bytes, ``head`` then the row of ``values`` as in memory:
    shape (rows, len(head) + row bytes), uint8."""
    values = np.ascontiguousarray(values)
    rows = len(values)
    body = values.view(np.uint8).reshape(rows, -1)
    out = np.empty((rows, len(head) + body.shape[1]), dtype=np.uint8)
    out[:, :len(head)] = np.frombuffer(head, dtype=np.uint8)
    out[:, len(head):] = body
    return out


def _storage(bag):
    """rosbags' MCAP writer behind ``bag`` if :func:`write_frames` can append to it."""
    try:
        from rosbags.rosbag2.enums import CompressionMode
        from rosbags.rosbag2.storage_mcap import McapWriter
    except ImportError:
        return None
    storage = getattr(bag, "storage", None)
    if not all(hasattr(bag, name) for name in ("counts", "min_timestamp", "max_timestamp",
                                                "connections")):
        return None
    if type(storage) is not McapWriter or bag.compression_mode == CompressionMode.MESSAGE:
        return None
    chunk = getattr(storage, "chunk", None)
    needed = ("message_start_time", "message_end_time", "bio", "msgs")
    if chunk is None or not all(hasattr(chunk, name) for name in needed) or not all(
            hasattr(storage, name) for name in ("message_start_time", "message_end_time",
                                                "channel_stats", "close_chunk")):
        return None
    return storage


#: rosbags closes a chunk after the message that takes it over this many bytes.
CHUNK_LIMIT = 2 ** 20


def write_frames(bag, slots) -> None:
    """Write ``rows`` samples' messages: sample by sample, in each the slots in order.

    Parameters
    ----------
    bag : rosbags.rosbag2.Writer
        An open writer; every connection given is one of its own.
    slots : list of (connection, stamps, data)
        Per message of a sample: its connection, the (rows,) int stamps (ns) and the
        (rows, size) uint8 message bytes (:func:`payloads`).
    """
    if not slots:
        return
    rows = len(slots[0][1])
    storage = _storage(bag)
    if storage is None:
        for i in range(rows):
            for connection, stamps, data in slots:
                bag.write(connection, int(stamps[i]), data[i].tobytes())
        return
    for connection, _, _ in slots:
        if connection not in bag.connections:
            raise ValueError(f"write_frames: unknown connection {connection!r}")
    # One frame per sample: the slots' records side by side.
    parts, sizes = [], []
    for connection, stamps, data in slots:
        head = np.zeros(rows, dtype=RECORD_HEAD)
        head["opcode"] = MESSAGE_OPCODE
        head["length"] = RECORD_HEAD.itemsize - 9 + data.shape[1]  # after opcode and length
        head["channel"] = connection.id
        head["log_time"] = head["publish_time"] = np.asarray(stamps, dtype=np.int64)
        parts += [head.view(np.uint8).reshape(rows, -1), data]
        sizes.append(RECORD_HEAD.itemsize + data.shape[1])
    stream = np.concatenate(parts, axis=1).reshape(-1)
    count = rows * len(slots)
    size = np.tile(np.asarray(sizes, dtype=np.int64), rows)
    end = np.cumsum(size)                      # each message's end in the stream
    start = end - size
    channel = np.tile([connection.id for connection, _, _ in slots], rows)
    stamp = np.stack([np.asarray(s, dtype=np.int64) for _, s, _ in slots], axis=1).reshape(-1)
    first = 0
    while first < count:
        chunk = storage.chunk
        base = chunk.bio.tell() - int(start[first])   # stream offset -> offset in the chunk
        # The message after which rosbags would close this chunk (its bio passes the limit).
        over = int(np.searchsorted(end, CHUNK_LIMIT - base, side="right"))
        last = min(over, count - 1)      # over >= first: the chunk was not over before it
        stop = last + 1
        chunk.bio.write(stream[start[first]:end[last]].tobytes())
        piece = slice(first, stop)
        stamps, offsets, channels = stamp[piece], start[piece] + base, channel[piece]
        for cid in dict.fromkeys(channels.tolist()):   # first appearance order, as rosbags
            mine = channels == cid
            chunk.msgs[cid].extend(zip(stamps[mine].tolist(), offsets[mine].tolist()))
            hits = int(mine.sum())
            storage.channel_stats[cid] += hits
            bag.counts[cid] += hits
        low, high = int(stamps.min()), int(stamps.max())
        chunk.message_start_time = min(low, chunk.message_start_time)
        chunk.message_end_time = max(high, chunk.message_end_time)
        storage.message_start_time = min(low, storage.message_start_time)
        storage.message_end_time = max(high, storage.message_end_time)
        bag.min_timestamp = min(low, bag.min_timestamp)
        bag.max_timestamp = max(high, bag.max_timestamp)
        if chunk.bio.tell() > CHUNK_LIMIT:
            storage.close_chunk()
        first = stop
