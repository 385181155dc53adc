"""The suite's methods on a MuJoCo plant, offline: does each track the one-link arm?

Runs ``config/mujoco_arm.yaml`` (the paper's method, tau = 0.02 s) and
``config/mujoco_arm_predictor.yaml`` (the predictor, tau = 1 s) through the offline
simulator with the MuJoCo plant (:mod:`dosc_ros.mujoco_plant`), and prints for each:
finished or diverged (and when), the rms of y - y_d over the last 10 s, the largest |v|,
the wall time and the simulated seconds per wall second. Tracked: the run finished and
that rms is <= 0.05. ``--out DIR`` also writes each run's ``trajectory.csv``,
``summary.json`` and figures into ``DIR/<config name>/``, as ``simulate --out`` does.
The controller knows only the params file (Example 2's gains, and for the predictor the
``predictor.b`` and the declared basis that ``describe()`` reads from the MJCF) and the
plant's state.
"""

from __future__ import annotations

from pathlib import Path

CONFIGS = ("mujoco_arm.yaml", "mujoco_arm_predictor.yaml")


def add_arguments(parser) -> None:
    parser.add_argument("--duration", type=float, default=30.0,
                        help="simulated seconds of each run (default 30)")
    parser.add_argument("--configs", type=str, default=",".join(CONFIGS),
                        help="params files (names under config/, or paths), comma-separated")
    parser.add_argument("--tau", type=float, default=None,
                        help="a constant delay (s) for every config instead of its own")
    parser.add_argument("--out", type=str, default=None,
                        help="write each run's outputs into OUT/<config name>/")


def _config_path(name: str) -> Path:
    from ..core.config import config_dir
    path = Path(name)
    return path if path.is_file() else config_dir() / name


def run_config(path, duration: float, tau: float | None = None) -> tuple[dict, object]:
    """One offline run of ``path`` over ``duration`` s (with a constant delay ``tau`` if
    given): (its summary fields, its result)."""
    from ..core.config import load_suite_params
    from ..core.simulator import Loop, summarise
    overrides = {"duration": duration}
    if tau is not None:
        overrides.update({"tau.offset": float(tau), "tau.amplitude": 0.0})
    params = load_suite_params(path, overrides)
    loop = Loop(params)
    result = loop.run()
    summary = summarise(result, params, mode="offline", config=str(path),
                        truth={"available": False, "reason": loop.plant.truth_reason})
    return summary, result


def _number(value, spec: str) -> str:
    """``value`` formatted, or ``n/a`` (a run that stopped before the figure exists)."""
    return "n/a" if value is None else format(value, spec)


def main(args) -> int:
    rows = []
    for name in [c.strip() for c in args.configs.split(",") if c.strip()]:
        path = _config_path(name)
        summary, result = run_config(path, args.duration, getattr(args, "tau", None))
        rms = summary.get("rms_error_last10s")
        tracked = result.finished and rms is not None and rms <= 0.05
        state = "finished" if result.finished else f"diverged at t = {result.diverged_at:g} s"
        rows.append(f"{path.name:30s} {summary['method']:10s} tau = {summary['tau']!s:8s} "
                    f"{state:24s} rms(last 10 s) = {_number(rms, '.4g')}  max|v| = "
                    f"{_number(summary.get('max_abs_v'), '.4g')}  tracked = {tracked}  wall = "
                    f"{result.wall_s:.1f} s ({_number(summary['realtime_factor'], '.3g')}x "
                    "real time)")
        print(rows[-1], flush=True)
        if args.out:
            from ..commands.outputs import write_run_outputs
            out = Path(args.out) / path.stem
            out.mkdir(parents=True, exist_ok=True)
            write_run_outputs(out, result.trajectory, summary)
            print(f"  wrote {out}/", flush=True)
    return 0
