"""Speed of the numerical core: controller update time and offline simulation rate.

Prints the median and 99th-percentile microseconds per controller update
(``command`` then ``advance`` by one sample; Example 1's controller, n = 3,
11 RBF nodes) and simulated seconds per wall second of an Example 1 run at
dt = 1 ms. Targets are printed beside the figures; a miss never fails.
"""

from __future__ import annotations

import os
import time

#: Targets of the foundation issue (2-core machine).
TARGET_MEDIAN_UPDATE_US = 50.0
TARGET_REALTIME_FACTOR = 10.0

#: Example 1 at its own tau = 1 s diverges at t = 1.85 s, so the rate is measured at a delay
#: at which it runs the whole duration.
DEFAULT_TAU = 0.02


def add_arguments(parser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="a short version (fewer updates, a 3 s run)")
    parser.add_argument("--updates", type=int, default=None,
                        help="controller updates to time (default 20000; 3000 with --quick)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds of the Example 1 run (default 30; 3 with --quick)")
    parser.add_argument("--tau", type=float, default=DEFAULT_TAU,
                        help=f"constant delay of the Example 1 run (default {DEFAULT_TAU} s; "
                             "the example's own 1 s diverges at 1.85 s)")


def _example1_params(tau: float, duration: float) -> dict:
    from ..core.config import example_config_path, load_suite_params
    return load_suite_params(example_config_path(1),
                             {"tau.offset": tau, "tau.amplitude": 0.0, "duration": duration})


def time_controller_updates(params: dict, updates: int) -> list[float]:
    """Microseconds of each of ``updates`` controller updates along a closed-loop run.

    The plant and actuator run too (so the controller sees realistic states), but only
    ``command`` + ``advance`` are inside the timed span.
    """
    from ..core.simulator import Loop, sample_time

    loop = Loop(params)
    controller, actuator, plant = loop.controller, loop.actuator, loop.plant
    dt = loop.dt
    x = list(plant.x0)
    clock = time.perf_counter
    times = []
    for k in range(updates):
        t = sample_time(k, dt)
        start = clock()
        out = controller.command(t, x)
        controller.advance(dt)
        times.append((clock() - start) * 1e6)
        x = plant.step(t, x, actuator.apply(t, out.v), dt)
    return times


def percentile(values: list[float], q: float) -> float:
    """The ``q``-th percentile (nearest rank) of ``values``."""
    ordered = sorted(values)
    rank = min(len(ordered) - 1, max(0, int(round(q / 100 * len(ordered))) - 1))
    return ordered[rank]


def _load() -> str:
    try:
        return "load average %.2f on %d cores" % (os.getloadavg()[0], os.cpu_count() or 0)
    except OSError:          # not on every platform
        return "load average unknown"


def main(args) -> int:
    import statistics

    from ..core.simulator import simulate

    quick = args.quick
    updates = args.updates if args.updates is not None else (3000 if quick else 20000)
    duration = args.duration if args.duration is not None else (3.0 if quick else 30.0)
    if updates < 1 or not duration > 0 or not args.tau >= 0:
        from ..errors import CommandLineError
        raise CommandLineError("--updates must be >= 1, --duration > 0 and --tau >= 0")
    params = _example1_params(args.tau, duration)
    # Wall-clock figures are what the targets are about; on a shared machine they include
    # other processes' time, so the machine's load is printed with them.
    print(f"bench core ({_load()})")

    times = time_controller_updates(params, updates)
    median, p99 = statistics.median(times), percentile(times, 99)
    met = "met" if median <= TARGET_MEDIAN_UPDATE_US else "MISSED"
    print(f"controller update (command + advance, n = 3, N = 11, {updates} updates):")
    print(f"  median {median:8.1f} us   (target <= {TARGET_MEDIAN_UPDATE_US:g} us: {met})")
    print(f"  p99    {p99:8.1f} us")

    cpu_start = time.process_time()
    result = simulate(params)
    cpu = time.process_time() - cpu_start
    simulated = result.steps * params["dt"]
    factor = simulated / result.wall_s if result.wall_s > 0 else float("inf")
    met = "met" if factor >= TARGET_REALTIME_FACTOR else "MISSED"
    state = "finished" if result.finished else f"diverged at {result.diverged_at:g} s"
    print(f"offline Example 1, tau = {args.tau:g} s, dt = {params['dt']:g} s, "
          f"{duration:g} s simulated ({state}):")
    print(f"  {factor:8.1f} x real time ({result.wall_s:.2f} s wall; "
          f"target >= {TARGET_REALTIME_FACTOR:g}x: {met})")
    if cpu > 0:
        print(f"  {simulated / cpu:8.1f} x real time in CPU time ({cpu:.2f} s CPU)")
    return 0
