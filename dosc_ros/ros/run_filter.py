"""Another run's loop messages kept out of a run's reader queues: a DDS content filter.

A lock-step reader queue is ``LOOP_DEPTH`` deep (``ros/qos.py``). A flood of another run's
messages on a loop topic (thousands a second) used to fill it and push the run's own
samples out, before the node's run-id check could refuse a single one. With a run id,
each loop reader of a node (:meth:`~dosc_ros.ros.base.SuiteNode.array_subscription`) is a
content-filtered subscription: the middleware (Fast DDS) delivers only messages whose
layout label ends in the run's tag (``layout.dim[0].label MATCH '.*\\|run=<id>'``), so a
foreign message never takes a place in the queue. The node still checks the id of what
it gets (a publisher in the node's own DDS participant is not filtered, nor is anything
on an rmw without content filters) and counts those ``foreign``.

What the filter keeps out is counted by :class:`ForeignWatch` (the recorder of
``dosc-ros run``): a reader with the opposite filter on each loop topic.
"""

from __future__ import annotations

import re

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .messages import RUN_TAG, TOPICS, MessageError, decode_labelled_array, run_tag

#: The field the filters look at: the first layout dimension's label, which ends in the tag.
LABEL_FIELD = "layout.dim[0].label"
#: The loop topics a flood of another run's messages can fill.
LOOP_TOPICS = (TOPICS["state"], TOPICS["command"], TOPICS["torque"])
#: The watcher's queue: it only counts, and a message that falls out of it is not seen.
WATCH_DEPTH = 1000


def _pattern(run_id: str) -> str | None:
    """The quoted regular expression of ``run_id``'s labels, or None (no filter possible)."""
    if not run_id or not re.fullmatch(r"[0-9A-Za-z_-]+", run_id):
        return None   # run ids are hex (core/parameters.py); anything else is not filtered
    return "'.*" + RUN_TAG.replace("|", "\\|") + run_id + "'"   # '.*\|run=<id>'


def _label_filter(run_id: str, expression: str):
    """``ContentFilterOptions`` of ``expression`` (``%0``: ``run_id``'s label pattern), or
    None without a filterable run id."""
    from rclpy.subscription_content_filter_options import ContentFilterOptions

    pattern = _pattern(run_id)
    if pattern is None:
        return None
    return ContentFilterOptions(filter_expression=expression, expression_parameters=[pattern])


def own_run_filter(run_id: str):
    """``ContentFilterOptions`` passing only ``run_id``'s messages (None without a run id)."""
    return _label_filter(run_id, f"{LABEL_FIELD} MATCH %0")


def foreign_filter(run_id: str):
    """``ContentFilterOptions`` passing only messages of another run (labelled otherwise)."""
    return _label_filter(run_id, f"NOT ({LABEL_FIELD} MATCH %0)")


def watch_qos() -> QoSProfile:
    """BEST_EFFORT (it matches reliable and best-effort writers alike), VOLATILE."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=WATCH_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


class ForeignWatch:
    """Counts the messages of other runs seen on the loop topics (``foreign_seen``).

    One best-effort reader per loop topic on ``node``, filtered to messages whose layout
    label is not ``run_id``'s, so the run's own messages never reach it (no work on the
    loop's path). ``counts`` is *messages seen*, a lower bound of those sent: a best-effort
    reader can miss some, a message that falls out of its queue (``WATCH_DEPTH``) before
    it is taken is not counted, and a message without any layout dimension matches no
    filter (DDS drops it for every filtered reader, the nodes' too) and is not seen here.
    ``filtered`` says whether the middleware applies the filters (Fast DDS does); without
    them the nodes count what reaches them as ``foreign`` and this watch counts nothing.
    """

    def __init__(self, node, run_id: str, topics=LOOP_TOPICS):
        from std_msgs.msg import Float64MultiArray

        self.counts = {topic: 0 for topic in topics}
        self.subs = []
        options = foreign_filter(run_id)
        if options is None:
            self.filtered = False
            return
        self.tag = run_tag(run_id)
        for topic in topics:
            sub = node.create_subscription(
                Float64MultiArray, topic, lambda raw, topic=topic: self._count(topic, raw),
                watch_qos(), raw=True, content_filter_options=options)
            self.subs.append(sub)
        self.filtered = all(sub.is_cft_enabled for sub in self.subs)
        if not self.filtered:   # it would count every message of the run: not a count
            for sub in self.subs:
                node.destroy_subscription(sub)
            self.subs = []

    def _count(self, topic: str, raw: bytes) -> None:
        # DDS does not filter between endpoints of one participant (a suite in one
        # process): the run's own messages reach this reader there, and are not counted.
        try:
            label = decode_labelled_array(raw, topic)[1]
        except MessageError:
            label = None
        if label is None or not label.endswith(self.tag):
            self.counts[topic] += 1

    def close(self, node) -> None:
        """Destroy the readers on ``node`` (the counts stay)."""
        for sub in self.subs:
            node.destroy_subscription(sub)
        self.subs = []

    def summary(self) -> dict:
        """``{"filtered": bool, "total": int, "by_topic": {topic: count}}``."""
        return {"filtered": self.filtered, "total": sum(self.counts.values()),
                "by_topic": dict(self.counts)}
