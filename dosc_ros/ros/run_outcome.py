"""What a watched run leaves when it ends (:class:`Outcome`): the recorded rows as a
:class:`~dosc_ros.core.simulator.RunResult`, how the run ended, and the nodes' last
statuses and counts. The supervisor (:mod:`.supervisor`) decides when a run ended and why;
this module turns that and the recorder's tables into the outcome."""

from __future__ import annotations

from dataclasses import dataclass

from ..core.simulator import RunResult
from .executors import spin_until


#: Lock-step outcomes whose trajectory keeps every sample received, whole or not (a run
#: cut short by a dead, silent, stopped or deactivated node); a finished or diverged one
#: keeps whole rows.
PARTIAL_STATES = ("died", "stalled", "interrupted", "stopped")


@dataclass
class Outcome:
    """How a supervised run ended."""

    result: RunResult
    # finished | diverged | stalled | died | interrupted | incomplete | stopped (a node of
    # the run deactivated through its lifecycle before the run ended)
    state: str
    fault: str | None = None   # one line naming the node, for stalled / died
    plant_status: dict | None = None
    recorder_status: dict | None = None   # role -> last status of each node
    recorder_counters: dict | None = None  # what the recorder refused, by reason
    recorder_foreign_publishers: list | None = None  # others seen on the recorded topics


def drain(recorder, executor, rows: int, idle: float) -> None:
    """Spin until the recorder holds ``rows`` complete rows or receives nothing for ``idle`` s.

    A recorder that fell behind keeps receiving, so the wait is bounded by
    silence, not by a fixed time that a loaded machine could overrun. Only
    messages for those rows count: in real time a plant that outlives a dead
    controller keeps publishing newer samples, which must not hold the run.
    """

    def complete():
        recorder.poll()
        return recorder.complete_rows(rows)

    while not complete():
        before = recorder.filled_rows(rows)
        spin_until(executor, complete, idle, check_every=0.2)
        if recorder.filled_rows(rows) == before:
            return


def received_rows(recorder) -> tuple:
    """Lock-step, a run cut short: ``(rows, partial)``, every sample the recorder received.

    With the release ahead the plant's record runs up to ``LOCKSTEP_WINDOW`` samples
    ahead of the controller's (and a killed plant may leave the controller's newest
    row without its own): those last rows are kept, the columns no record brought NaN.
    ``partial`` (None when every row is whole) says from which row and what is missing.
    """
    if recorder.internals is None:
        return 0, None   # no controller row at all: the trajectory has no columns of it
    rows = min(max(recorder.last_k["truth"], recorder.last_k["internals"]) + 1, recorder.steps)
    whole = rows
    while whole > 0 and not recorder.complete_rows(whole):
        whole -= 1
    if whole == rows:
        return rows, None

    def missing_in(table) -> int:   # of rows whole..rows-1, those table has no row of
        return rows - whole - (table.present(rows) - table.present(whole))

    return rows, {"from": whole, "count": rows - whole,
                  "without_plant_record": missing_in(recorder.applied),
                  "without_controller_record": missing_in(recorder.internals),
                  "note": (f"samples {whole}..{rows - 1} were received from one node "
                           "only: the columns of the other are empty (NaN) in "
                           "trajectory.csv (without the plant's record: x, u and the "
                           "truth; without the controller's: y_d, e, v, mu, z, D_hat, "
                           "||W|| and the truth)")}


def run_outcome(recorder, executor, params: dict, state: str, fault: str | None,
                wall: float, plant_diverged: bool = False, joined_at=None) -> Outcome:
    """What a watched run leaves: its trajectory of the recorded rows (waiting, bounded,
    for the rows on their way), how it ended, the nodes' last statuses and counts.

    ``plant_diverged``: a plant node of ours exited on a divergence; ``joined_at``: a
    host without the plant, the plant's state when this host joined (or None).
    """
    dt = params["dt"]
    plant = recorder.status["plant"] or {}
    controller = recorder.status["controller"] or {}
    diverged_at, diagnosis = None, fault
    if state == "finished":
        rows = recorder.steps
    elif state == "diverged" and plant.get("state") == "diverged":
        # The simulator's step count at a divergence (statuses are schema-checked).
        rows = plant.get("k", recorder.last_k["truth"] + 1)
        diverged_at, diagnosis = plant.get("diverged_at"), plant.get("diagnosis")
    elif state == "diverged" and plant_diverged:
        # Its last step's state was past the bound: the samples it was given are the run's.
        rows = recorder.last_k["truth"] + 1
        diverged_at = rows * dt
    elif state == "diverged":
        rows = controller.get("k", recorder.last_k["truth"] + 1)
        diverged_at, diagnosis = controller.get("diverged_at"), controller.get("diagnosis")
    else:
        rows = recorder.last_k["truth"] + 1
    rows = max(0, min(int(rows), recorder.steps))
    realtime = params["mode"] == "realtime"
    drain(recorder, executor, rows, idle=1.0 if realtime else 3.0)
    wanted = rows
    partial = None
    if not realtime and state in PARTIAL_STATES:
        rows, partial = received_rows(recorder)
    elif not realtime:
        while rows > 0 and not recorder.complete_rows(rows):
            rows -= 1     # keep every complete row of a run that stopped on a fault
        if rows < wanted and state in ("finished", "diverged"):
            # The loop ran further than the recorder received: say so, never hide it.
            fault = (f"recorder received only samples 0..{rows - 1} of {wanted} "
                     f"(newest per topic: {recorder.last_k}); trajectory truncated")
            if joined_at is not None and joined_at != "running":
                fault += (f" (this host joined after the plant's run had ended: its "
                          f"first plant status said {joined_at}; the other "
                          "nodes' writers keep the last samples)")
            diagnosis = fault if state != "diverged" else f"{diagnosis}; {fault}"
            state = "incomplete"
    traj, gaps = recorder.trajectory(rows, dt, fill_gaps=realtime)
    result = RunResult(traj, state == "finished", diverged_at, diagnosis, rows, wall)
    fault = fault if state != "finished" else None
    result.extras = {"controller_gaps": gaps, "first_gap": recorder.first_gap,
                     "partial_rows": partial}
    watch = getattr(recorder, "foreign_watch", None)
    if watch is not None:
        recorder.stop_foreign_watch()
    result.extras["foreign_seen"] = watch.summary() if watch is not None else None
    return Outcome(result, state, fault, plant, dict(recorder.status), dict(recorder.counters),
                   list(recorder.foreign_publishers))
