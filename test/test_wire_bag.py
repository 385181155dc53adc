"""The wire bag's time-ordered merge of the nodes' records (``dosc_ros.ros.wire_bag``).

The bag of a whole run is tested end to end in ``test_bag.py`` (through ``dosc-ros run``);
here the merge itself, in this process: every message once, in stamp order, ties in
stream order, each message the bytes of its own row, however the window cuts the streams.
"""

import numpy as np
import pytest

from dosc_ros.ros import wire_bag


def _streams(seed: int):
    rng = np.random.default_rng(seed)
    streams = []
    for width, count in ((3, 40), (5, 25), (2, 0), (4, 31)):
        rows = rng.normal(size=(count, width))
        stamps = rng.integers(0, 60, size=count)   # unsorted, with ties across streams
        if width == 5:
            stamps = np.sort(stamps)               # one stream already in order
        streams.append((rows, stamps))
    return streams


def _reference(streams):
    """Every message as (stamp, stream, place in its stream), sorted the slow, plain way."""
    flat = [(int(stamp), i, j) for i, (_, stamps) in enumerate(streams)
            for j, stamp in enumerate(stamps)]
    # Stable in stamp, then stream; within a stream the record's own order for equal stamps.
    return sorted(flat, key=lambda item: (item[0], item[1], item[2]))


@pytest.mark.parametrize("window", [1, 3, 7, 50_000])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_merge_gives_every_message_once_in_stamp_order(monkeypatch, window, seed):
    monkeypatch.setattr(wire_bag, "MERGE_WINDOW", window)
    streams = _streams(seed)
    merged = list(wire_bag._merged(streams))
    expected = _reference(streams)
    assert len(merged) == len(expected) == sum(len(s) for _, s in streams)
    for (i, stamp, raw), (stamp_ref, i_ref, j_ref) in zip(merged, expected):
        assert (i, stamp) == (i_ref, stamp_ref)
        row = streams[i_ref][0][j_ref]
        assert raw == np.ascontiguousarray(row, dtype=np.float64).tobytes()


def test_the_merge_of_no_messages_yields_nothing():
    empty = (np.zeros((0, 3)), np.zeros(0, dtype=np.int64))
    assert list(wire_bag._merged([empty, empty])) == []
