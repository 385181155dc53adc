"""Field layouts of the suite's ``std_msgs/msg/Float64MultiArray`` topics.

Every array message carries one ``layout.dim`` entry whose ``label`` names the
fields in order (``"k,t,x1,x2,x3"``), ``size`` is the field count and
``stride`` the same, so ``ros2 topic echo`` output reads without the source.
The first two fields are always the sample index ``k`` (a float holding an
integer) and the sample time ``t = k dt`` (simulated seconds).

Run identity: a run started by ``dosc-ros run`` has a random ``run_id``; the
label of each array message ends in ``|run=<run_id>`` (``"k,t,x1,x2,x3,u|run=3fa9c2d1"``)
and each status carries ``"run_id"``, so a node tells its own run's messages
from another suite's on the same domain and namespace (counted ``foreign``).
A run's plant is started on ``plant/start_run`` (``std_msgs/String``, the run id); the
plain ``plant/start`` (``std_msgs/Empty``, what ``ros2 topic pub`` sends) starts only a
plant without a run id (:func:`start_is_for`).
"""

from __future__ import annotations

import array
import json
import math
import struct

from std_msgs.msg import Float64MultiArray, MultiArrayDimension

#: Topic names relative to the suite's namespace (``plant/state`` on a node in ``/dosc`` is
#: ``/dosc/plant/state``); only ``/clock`` is absolute.
TOPICS = {
    "state": "plant/state",
    # The plant's record: x_k and the torque it applied over sample k (k, t, x, u).
    "applied": "plant/applied",
    # What D_hat should follow: computed from the record (no node publishes it live; the
    # run's bag holds it).
    "disturbance_truth": "plant/disturbance_truth",
    "plant_status": "plant/status",
    "start": "plant/start",
    "start_run": "plant/start_run",
    "command": "controller/command",
    "estimates": "controller/estimates",
    "internals": "controller/internals",
    "controller_status": "controller/status",
    "torque": "actuator/torque",
    "actuator_status": "actuator/status",
}


#: The node (by name, in the suite's namespace) that publishes each loop topic.
LOOP_PUBLISHER = {TOPICS["state"]: "plant", TOPICS["command"]: "controller",
                  TOPICS["torque"]: "actuator"}


def numbered(stem: str, count: int, first: int = 1) -> list[str]:
    """``[stem1, stem2, ...]``."""
    return [f"{stem}{i}" for i in range(first, first + count)]


def state_fields(n: int) -> list[str]:
    """``k, t, x1..xn, u``: the plant state at sample k, and the torque it applied over
    sample k - 1 (0 at k = 0); a controller may use u as a torque measurement."""
    return ["k", "t"] + numbered("x", n) + ["u"]


#: Real time: on plant state k the actuator releases the torques of samples k .. k + this
#: that its recorded commands already fix; the plant keeps torques that far ahead. Torques
#: are fixed about tau / dt samples ahead, so a stall of the machine shorter than that is
#: ridden out; the bound only caps what is queued (64: tau up to 64 ms at 1 kHz).
TORQUE_LOOKAHEAD = 64

#: Lock-step: the actuator releases the torque of sample k once no command to come can
#: change it and k <= (the newest command) + this, so the plant runs at most this many
#: samples ahead of the controller (the loop's reader queues, ``LOOP_DEPTH`` = 100, hold
#: a window's messages with room to spare). 0 where the delay is shorter than a sample.
LOCKSTEP_WINDOW = 32

#: Lock-step: how many of its latest messages the plant (states) and the controller
#: (commands) keep, by sample index, to send again. When no torque comes within
#: ``retry_period`` the plant re-sends its last ``RESEND_WINDOW`` states, the controller
#: answers each state it has answered before with that sample's command from its cache, and
#: the actuator a repeat of its last command with every torque it released since: one
#: message lost on any link (state, command, torque) is made good, and nothing is applied
#: twice (each node takes each sample index once). The plant is at most
#: ``LOCKSTEP_WINDOW`` + 1 samples past the newest command, hence the size.
RESEND_WINDOW = LOCKSTEP_WINDOW + 2

COMMAND_FIELDS = ["k", "t", "v"]
#: The torque u of sample k: all the plant needs (the disturbance truth, which also needs
#: the command, is computed from the record, off the loop).
TORQUE_FIELDS = ["k", "t", "u"]


def applied_fields(n: int) -> list[str]:
    """``k, t, x1..xn, u``: the plant's record of sample k, the state x_k and the torque u
    it integrated over [t_k, t_k + dt] (the recorder needs no reader on the loop's state
    topic; with the controller's v_k it gives the disturbance truth of sample k)."""
    return ["k", "t"] + numbered("x", n) + ["u"]


def truth_fields(n: int) -> list[str]:
    """``k, t, x1..xn, Dtrue1..Dtruen, u, v``: what D_hat should follow at x_k, and the
    inputs (the bag's ``plant/disturbance_truth``, from the record)."""
    return ["k", "t"] + numbered("x", n) + numbered("Dtrue", n) + ["u", "v"]


def estimate_fields(n: int) -> list[str]:
    return ["k", "t"] + numbered("Dhat", n)


def internals_fields(n: int, extras: dict | None = None) -> list[str]:
    """``k, t, v, yd, u_delayed, z.., mu.., Dhat.., Wnorm.., alpha1..alpha_{n-1}``, then extras.

    An extra named ``name`` is one field ``name`` for a float and
    ``name1..namem`` for a list of m floats.
    """
    fields = ["k", "t", "v", "yd", "u_delayed"]
    for stem in ("z", "mu", "Dhat", "Wnorm"):
        fields += numbered(stem, n)
    fields += numbered("alpha", n - 1)
    for name, value in (extras or {}).items():
        if isinstance(value, (list, tuple)):
            fields += numbered(name, len(value))
        else:
            fields.append(name)
    return fields


def flatten_extras(extras: dict) -> list[float]:
    """The values of ``extras`` in :func:`internals_fields` order."""
    out: list[float] = []
    for value in extras.values():
        if isinstance(value, (list, tuple)):
            out.extend(float(v) for v in value)
        else:
            out.append(float(value))
    return out


#: What separates the field names from the run id in a layout label.
RUN_TAG = "|run="


def run_tag(run_id: str) -> str:
    """The label suffix of ``run_id``'s messages (empty without a run identity)."""
    return f"{RUN_TAG}{run_id}" if run_id else ""


def make_array_message(fields: list[str], run_id: str = "") -> Float64MultiArray:
    """A preallocated message whose layout labels ``fields`` (and ``run_id``); fill ``data``
    and publish."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=",".join(fields) + run_tag(run_id),
                                          size=len(fields), stride=len(fields))]
    msg.layout.data_offset = 0
    msg.data = array.array("d", [0.0] * len(fields))
    return msg


def doubles(values) -> array.array:
    """``values`` as an ``array('d')``: assigned to ``msg.data`` (or a slice of it), it
    skips the per-element checks rclpy makes on a list."""
    return array.array("d", values)


def labels(msg: Float64MultiArray) -> list[str]:
    """The field names a message's layout declares (empty if it has none)."""
    if not msg.layout.dim:
        return []
    return msg.layout.dim[0].label.split(RUN_TAG)[0].split(",")


def message_label(msg) -> str | None:
    """The first layout dim's label of a message (or of an :class:`ArrayData`), else None."""
    if isinstance(msg, ArrayData):
        return msg.label
    return msg.layout.dim[0].label if msg.layout.dim else None


def message_run(msg) -> str | None:
    """The run id a message's layout carries (None without one)."""
    label = message_label(msg)
    if label is None:
        return None
    at = label.rfind(RUN_TAG)
    return None if at < 0 else label[at + len(RUN_TAG):]


def from_run(msg, tag: str) -> bool:
    """Whether ``msg`` belongs to the run whose :func:`run_tag` is ``tag`` (any msg if empty)."""
    if not tag:
        return True
    label = message_label(msg)
    return label is not None and label.endswith(tag)


def start_is_for(run_id: str, start_run) -> bool:
    """Whether a start message may start the plant of ``run_id``.

    ``start_run`` is the run id a ``plant/start_run`` carried, or None for a plain
    ``plant/start`` (``std_msgs/Empty``, which carries none). A plant of a run (``run_id``
    set) takes only its own run's start; a plant without one (started by a user) only the
    plain start: a run's start is for that run's plant.
    """
    return start_run == (run_id or None)


class MessageError(ValueError):
    """A message that breaks its topic's layout; the text says what is wrong."""


class NonFiniteValue(MessageError):
    """A message carrying a NaN or an infinity (counted ``non_finite``, not ``length``)."""


def check_array(data, size: int, topic: str) -> None:
    """Refuse a message of the wrong length or with a non-finite value.

    Raises
    ------
    MessageError
        Naming the topic and the fault (``length``; :class:`NonFiniteValue` for
        ``non-finite``).
    """
    if len(data) != size:
        raise MessageError(f"{topic}: expected {size} values, got {len(data)}")
    if math.isfinite(sum(data)):
        return   # a NaN or an infinity makes the sum non-finite: every value is finite
    for value in data:   # (or finite values whose sum overflowed: then none is refused)
        if not math.isfinite(value):
            raise NonFiniteValue(f"{topic}: non-finite value {value!r}")


class BadIndex(MessageError):
    """A sample index that is not a non-negative integer (NaN, inf, fractional, negative)."""


def sample_index(value: float, topic: str) -> int:
    """The integer sample index carried as a float; refuse a fractional, negative or
    non-finite one."""
    if not math.isfinite(value) or value != math.floor(value) or value < 0:
        raise BadIndex(f"{topic}: sample index k = {value!r} is not a non-negative "
                          "integer")
    return int(value)


class ForeignMessage(MessageError):
    """A message of another run (another suite on the same domain and namespace).

    ``run_id`` is the run it carried (None if none).
    """

    def __init__(self, text: str, run_id=None):
        super().__init__(text)
        self.run_id = run_id


#: The states a node's status may report.
STATUS_STATES = ("ready", "waiting", "running", "finished", "diverged", "stalled",
                 "safe_stop", "refused", "stopped")
#: The lifecycle states a node's status may report (``lifecycle``; lifecycle_msgs labels).
LIFECYCLE_STATES = ("unconfigured", "inactive", "active", "finalized")
_NUMBER = {"type": ["number", "null"]}
_COUNT = {"type": ["integer", "null"], "minimum": 0}
#: The JSON schema of ``<role>/status`` (the fields the recorder and the supervisor read;
#: other fields are allowed, but every number anywhere must be finite).
STATUS_SCHEMA = {
    "type": "object",
    "required": ["node", "state", "counters", "unmatched"],
    "properties": {
        "node": {"enum": ["plant", "actuator", "controller"]},
        "state": {"enum": list(STATUS_STATES)},
        "run_id": {"type": "string"},
        "k": {"type": "integer", "minimum": -1},
        "steps": {"type": "integer", "minimum": 0},
        "counters": {"type": "object", "additionalProperties": {"type": "integer",
                                                                "minimum": 0}},
        "unmatched": {"type": "array", "items": {"type": "string"}},
        "foreign_publishers": {"type": "array", "items": {"type": "string"}},
        "diverged_at": _NUMBER,
        "diagnosis": {"type": ["string", "null"]},
        "repeats": _COUNT,
        "live_changes": {"type": "array", "items": {"type": "object"}},
        "latency_median_s": _NUMBER, "latency_p99_s": _NUMBER,
        "latency_samples": _COUNT, "late": _COUNT, "missed": _COUNT,
        "truth_corrections": _COUNT, "first_missed": _COUNT, "torque_lost_at": _COUNT,
        "slip_windows": {"type": "array", "items": {"type": "array", "items": _COUNT,
                                                    "minItems": 2, "maxItems": 2}},
        "slip_windows_dropped": _COUNT, "loop_start_monotonic": _NUMBER,
        "released_ahead": _COUNT, "late_commands": _COUNT, "safe_stops": _COUNT,
        "lifecycle": {"enum": list(LIFECYCLE_STATES)},
        "lifecycle_error": {"type": ["string", "null"]},
    },
}
_STATUS_VALIDATORS: list = []


def _status_validator():
    """The validator of :data:`STATUS_SCHEMA`, made at the first status read: jsonschema
    costs a tenth of a second to import, and ``simulate``, which writes this module's
    topics into its bag, reads no status."""
    if not _STATUS_VALIDATORS:
        import jsonschema

        _STATUS_VALIDATORS.append(jsonschema.Draft202012Validator(STATUS_SCHEMA))
    return _STATUS_VALIDATORS[0]


def _refuse_constant(name: str):
    raise ValueError(f"non-finite number {name}")


def parse_status(text: str, role: str, run_id: str = "") -> dict:
    """A ``<role>/status`` JSON text as a dict, checked against :data:`STATUS_SCHEMA`.

    Raises
    ------
    ForeignMessage
        Its ``run_id`` is not ``run_id`` (when ``run_id`` is set).
    MessageError
        Not JSON, a non-finite number, another node's status, or a field of the
        wrong type or range (the text names the field).
    """
    try:
        body = json.loads(text, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:
        raise MessageError(f"{role}/status: not JSON ({exc})") from None
    if run_id and (not isinstance(body, dict) or body.get("run_id") != run_id):
        got = body.get("run_id") if isinstance(body, dict) else None
        raise ForeignMessage(f"{role}/status: run_id {str(got)[:40]!r} is not this run's "
                             f"{run_id!r}", got if isinstance(got, str) else None)
    from jsonschema.exceptions import best_match

    error = best_match(_status_validator().iter_errors(body))
    if error is not None:
        where = "/".join(str(p) for p in error.absolute_path) or "(the object)"
        raise MessageError(f"{role}/status: {where}: {error.message[:200]}")
    if body["node"] != role:
        raise MessageError(f"{role}/status: node is {body['node']!r}")
    return body


# -- the loop's messages as serialized bytes (no Python message object per sample) ---------
_U32 = struct.Struct("<I")
_U32_BE = struct.Struct(">I")


class ArrayEncoder:
    """Serializes a ``Float64MultiArray`` of ``fields`` from its values alone.

    The CDR bytes of the layout (the part that never changes) are made once by rclpy's
    own serializer; each message is then that prefix and the values' bytes, published as
    a serialized message (``publisher.publish(bytes)``). rclpy's conversion of a Python
    message cost ~10 us a publish on the loop's links, this ~3 us.
    """

    def __init__(self, fields: list[str], run_id: str = ""):
        from rclpy.serialization import serialize_message

        self.size = len(fields)
        whole = serialize_message(make_array_message(fields, run_id))
        self.prefix = whole[:len(whole) - 8 * self.size]

    def encode(self, data) -> bytes:
        """The serialized message with ``data`` (an ``array('d')`` of ``size`` values)."""
        return self.prefix + data.tobytes()


def decode_array(raw: bytes, topic: str) -> array.array:
    """The ``data`` of a serialized ``Float64MultiArray`` (any layout), as ``array('d')``.

    Raises
    ------
    MessageError
        When the bytes are not a well-formed message (named with the topic).
    """
    return decode_labelled_array(raw, topic)[0]


def decode_labelled_array(raw: bytes, topic: str) -> tuple:
    """``(data, label)``: :func:`decode_array`'s data and the first ``layout.dim``'s label
    (None without a dim; the run id is at its end, :func:`from_run`).

    Raises
    ------
    MessageError
        When the bytes are not a well-formed message (named with the topic).
    """
    label = None
    try:
        little = raw[1] & 1
        u32 = _U32 if little else _U32_BE
        pos = 4                     # CDR aligns relative to the payload after this header
        count = u32.unpack_from(raw, pos)[0]
        pos += 4
        for index in range(count):  # layout.dim: label, size, stride
            strlen = u32.unpack_from(raw, pos)[0]
            if index == 0:
                label = raw[pos + 4:pos + 3 + strlen].decode("utf-8", "replace")
            pos += 4 + strlen
            pos += -(pos - 4) % 4 + 8
        pos += -(pos - 4) % 4 + 4   # layout.data_offset
        length = u32.unpack_from(raw, pos)[0]
        pos += 4
        if length:                  # (no alignment padding before an empty sequence)
            pos += -(pos - 4) % 8
        end = pos + 8 * length
        if end > len(raw):
            raise MessageError(f"{topic}: truncated message ({len(raw)} bytes for "
                               f"{length} values)")
        data = array.array("d")
        data.frombytes(raw[pos:end])
    except (IndexError, struct.error) as exc:
        raise MessageError(f"{topic}: malformed message ({exc})") from None
    if not little:
        data.byteswap()
    return data, label


class ArrayData:
    """A received loop message reduced to what the nodes read: ``data``, and the ``label``
    of its first layout dim (None without one) for the run check."""

    __slots__ = ("data", "label")

    def __init__(self, data, label=None):
        self.data = data
        self.label = label
