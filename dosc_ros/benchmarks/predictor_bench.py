"""Predictor benchmarks: `cost` (µs per update), `cases` (the issue-6 table), `realtime`.

`cost` times every ``update`` of the predictor controller in a closed loop of
Example 2 (default tau = 2 s) and prints p50 / p99 / max and the largest
sample rate at which the p99 update takes under half the period. `cases`
runs the offline simulator over the issue's cases (Example 1 and 2 at
tau = 1, 1.5, 2 and the paper's tau(t), with and without the identification
phase; Example 2 with its disturbances moved; the true-f bound) on at most
--jobs processes and writes a JSON file with one summary per case.
`forecast` runs issue 10's table: Example 2 with each disturbance set of
:data:`DISTURBANCE_SETS` at each delay, for one configuration (default
``config/predictor_example2.yaml``), and prints the tracking error, the verdict and
max |v| overall and after t = 2 tau.
`noise` gives the forecaster white noise through the observer's lag and prints the
back-test's figures (forecast, hold and mean squared errors, share of origins using the
forecast). `realtime` runs the predictor as the three ROS node processes in real time
(Example 2, identification phase, tau = 2 s) at each of --rates and prints
the missed / late samples, the controller's skipped samples, the latency and
the tracking error beside the offline simulator's at the same sample period,
with the load average and the share of CPU time stolen by the hypervisor
during the run (on a virtual machine the second decides whether it holds).
A rate is called sustained when the run finished, at most 1 % of its samples
missed or were late, and it tracked under the sweep's criterion (rms error
over the last 10 s <= 0.05). Nothing here fails on a missed target: it
prints what it measures.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .machine import (StallProbes, cpu_times, load_average, steal_share,
                      summary_slips_explained)

PAPER_TAU = "paper"
IDENTIFY = {"predictor.identification": True, "predictor.plant_open_loop_stable": True}


def case_params(example: int, tau, method: str, identification: bool, plant=None,
                duration: float = 30.0) -> dict:
    """The validated parameters of one case (``tau = "paper"``: the example's own delay)."""
    from ..core.config import example_config_path, load_suite_params
    overrides = {"method": method, "duration": duration}
    if tau != PAPER_TAU:
        overrides.update({"tau.offset": float(tau), "tau.amplitude": 0.0})
    if identification:
        overrides.update(IDENTIFY)
    if plant is not None:
        overrides["plant"] = plant
    return load_suite_params(example_config_path(example), overrides)


def run_case(case: dict) -> dict:
    """One offline run; returns the case with its summary (or the refusal's message)."""
    from ..core.parameters import ConfigError
    from ..core.simulator import simulate, summarise
    try:
        params = case_params(case["example"], case["tau"], case["method"],
                             case["identification"], case.get("plant"), case["duration"])
        result = simulate(params)
    except ConfigError as exc:
        return {**case, "refused": str(exc)}
    summary = summarise(result, params)
    keep = ("finished", "diverged_at", "diagnosis", "rms_error", "rms_error_last10s",
            "max_abs_error_last10s", "max_abs_v", "wall_s", "tau", "plant")
    return {**case, **{k: summary.get(k) for k in keep}}


def issue_cases(duration: float = 30.0, oracle: bool = True) -> list[dict]:
    """The cases issue 6 asks for: the admissible method first, then the (slow) bound.

    The bound runs on Example 2 and its shifted-disturbance variant (with the
    identification phase, as the admissible method's best case) and on
    Example 1 at tau = 1 s only: it costs ~10 ms per sample at tau = 2 s.
    """
    taus = [1.0, 1.5, 2.0, PAPER_TAU]
    plants = ((2, None), (2, "example2-shifted-disturbance"), (1, None))
    cases = [{"example": example, "plant": plant, "tau": tau, "method": "predictor",
              "identification": ident, "duration": duration}
             for example, plant in plants for tau in taus for ident in (True, False)]
    if oracle:
        cases += [{"example": 2, "plant": plant, "tau": tau, "method": "predictor-true-f",
                   "identification": True, "duration": duration}
                  for plant in (None, "example2-shifted-disturbance")
                  for tau in (2.0, 1.5, 1.0, PAPER_TAU)]
        cases.append({"example": 1, "plant": None, "tau": 1.0, "method": "predictor-true-f",
                      "identification": False, "duration": duration})
    return cases


def measure_cost(tau: float = 2.0, duration: float = 10.0, identification: bool = True,
                 method: str = "predictor", dt: float | None = None,
                 config: str | None = None, overrides: dict | None = None) -> dict:
    """Per-update wall time (µs) of the controller in a closed loop of Example 2.

    With ``config`` the parameters come from that file (``tau`` constant, ``method``
    and ``overrides`` applied) instead of Example 2's with the identification phase.
    """
    import numpy as np

    from ..core.actuator import Actuator
    from ..core.builders import (make_controller_from_params, make_deadzone_from_params,
                                 make_delay_from_params, make_plant_from_params)
    from ..core.simulator import sample_count, sample_time
    if config is not None:
        from ..core.config import load_suite_params
        params = load_suite_params(config, {"method": method, "duration": duration,
                                            "tau.offset": float(tau), "tau.amplitude": 0.0,
                                            **(overrides or {})})
    else:
        params = case_params(2, tau, method, identification, duration=duration)
    if dt is not None:
        from ..core.parameters import validate
        params = validate({**params, "dt": dt})
    plant = make_plant_from_params(params)
    deadzone = make_deadzone_from_params(params)
    actuator = Actuator(deadzone, make_delay_from_params(params))
    controller = make_controller_from_params(params)
    dt = params["dt"]
    steps = sample_count(duration, dt)
    times = np.empty(steps)
    cpu = np.empty(steps)
    x = list(plant.x0)
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    for k in range(steps):
        t = sample_time(k, dt)
        start, cpu_start = clock(), cpu_clock()
        out = controller.update(t, x, dt)
        times[k] = (clock() - start) / 1000.0
        cpu[k] = (cpu_clock() - cpu_start) / 1000.0
        x = plant.step(t, x, actuator.apply(t, out.v), dt)
    p50, p99 = np.percentile(times, [50, 99])
    cpu50, cpu99 = np.percentile(cpu, [50, 99])
    # Largest rate with the p99 update under half the period: 0.5 / p99. Wall time
    # includes preemption by other processes; CPU time is what the update itself costs.
    return {"tau": tau, "dt": params["dt"], "method": method, "samples": steps,
            "mean_us": float(times.mean()),
            "p50_us": float(p50), "p99_us": float(p99), "max_us": float(times.max()),
            "cpu_p50_us": float(cpu50), "cpu_p99_us": float(cpu99),
            "max_rate_hz_p99_half_period": float(0.5e6 / p99),
            "max_rate_hz_cpu_p99_half_period": float(0.5e6 / cpu99),
            "load_average_1min": load_average()}


#: A rate is sustained when missed + late samples are at most this share of all samples.
SUSTAINED_MISS_SHARE = 0.01


def realtime_rates(rates, duration: float, out_dir: Path, tau: float = 2.0,
                   stall_probe: bool = True) -> list[dict]:
    """One real-time ROS run of the predictor per rate (Hz); a summary row for each."""
    import os

    from ..analysis.criterion import DEFAULT_THRESHOLD
    from ..commands.run import run_suite
    from ..core.config import load_suite_params
    from ..core.simulator import simulate, summarise

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    config = Path(__file__).resolve().parents[2] / "config" / "predictor_example2.yaml"
    rows = []
    for rate in rates:
        dt = 1.0 / rate
        base = {"tau.offset": tau, "tau.amplitude": 0.0, "duration": duration, "dt": dt}
        offline_params = load_suite_params(config, base)
        offline = summarise(simulate(offline_params), offline_params)
        params = load_suite_params(config, {**base, "mode": "realtime"})
        cpu_before = cpu_times()
        run_dir = out_dir / f"realtime_{rate:g}hz"
        run_dir.mkdir(parents=True, exist_ok=True)
        with StallProbes(enabled=stall_probe, save_to=run_dir / "machine_stalls.json") as probes:
            code, summary = run_suite(params, run_dir, figures=False, quiet=True)
        steal = steal_share(cpu_before, cpu_times())
        summary = summary or {}
        steps = summary.get("steps") or 0
        slips = summary.get("missed") or 0   # held-torque samples; late ones are among them
        rms = summary.get("rms_error_last10s")
        sustained = bool(summary.get("finished") and steps
                         and slips <= SUSTAINED_MISS_SHARE * steps
                         and rms is not None and rms <= DEFAULT_THRESHOLD)
        rows.append({"rate_hz": rate, "dt": dt, "status": code, "outcome": summary.get("outcome"),
                     "steps": steps, "missed": summary.get("missed"),
                     "late": summary.get("late"),
                     "controller_gaps": summary.get("controller_gaps"),
                     "released_ahead": summary.get("released_ahead"),
                     "latency_median_ms": _ms(summary.get("latency_median_s")),
                     "latency_p99_ms": _ms(summary.get("latency_p99_s")),
                     "rms_error_last10s": rms, "diverged_at": summary.get("diverged_at"),
                     "offline_rms_error_last10s": offline.get("rms_error_last10s"),
                     "missed_within_tau_of_5ms_of_machine_stalls":
                     summary_slips_explained(summary, dt, tau, probes.report),
                     "machine_stalls_5ms": len(probes.report.stalls()) if probes.report.cpus
                     else None,
                     "sustained": sustained, "load_average_1min": load_average(),
                     "cpu_steal_share": steal})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _ms(seconds):
    return None if seconds is None else 1e3 * seconds


#: Example 2's disturbance sets of issue 10 (amplitudes 0.3, 0.2, 0.3 as the paper's):
#: name -> parameter overrides. ``shifted`` is the registered plant's own set.
DISTURBANCE_SETS = {
    "paper": {},
    "shifted": {"plant": "example2-shifted-disturbance"},
    "set-b": {"disturbance.source": "parameters", "disturbance.amplitudes": [0.3, 0.2, 0.3],
              "disturbance.frequencies": [0.55, 1.3, 2.3],
              "disturbance.phases": [0.5, 1.0, 2.0], "disturbance.channels": [1, 2, 3]},
    "set-c": {"disturbance.source": "parameters", "disturbance.amplitudes": [0.3, 0.2, 0.3],
              "disturbance.frequencies": [0.8, 2.6, 0.45],
              "disturbance.phases": [1.2, 0.3, 2.5], "disturbance.channels": [1, 2, 3]},
}


def forecast_case(case: dict) -> dict:
    """One run of issue 10's table: ``case`` has config, example, set, tau, overrides."""
    import numpy as np

    from ..core.config import load_suite_params
    from ..core.parameters import ConfigError
    from ..core.simulator import simulate, summarise
    overrides = {**DISTURBANCE_SETS[case["set"]], **case.get("overrides", {}),
                 "duration": case.get("duration", 30.0)}
    if case["tau"] != PAPER_TAU:
        overrides.update({"tau.offset": float(case["tau"]), "tau.amplitude": 0.0})
    else:
        overrides.update({"tau.offset": 0.8, "tau.amplitude": 0.5, "tau.frequency": 1.0})
    try:
        params = load_suite_params(case["config"], overrides)
        result = simulate(params)
    except ConfigError as exc:
        return {**case, "refused": str(exc)}
    summary = summarise(result, params)
    t, v = result.trajectory.column("t"), result.trajectory.column("v")
    late = t >= 2 * (params["tau.offset"] + abs(params["tau.amplitude"]))
    return {**case, **{k: summary.get(k) for k in (
        "finished", "diverged_at", "rms_error_last10s", "max_abs_v", "wall_s")},
        "tracked": bool(summary.get("finished") and summary.get("rms_error_last10s") is not None
                        and summary["rms_error_last10s"] <= 0.05),
        "max_abs_v_after_2tau": float(np.max(np.abs(v[late]))) if late.any() else None,
        "load_average": load_average()}


def forecast_cases(config: str, sets, taus, method: str, duration: float,
                   overrides=None) -> list[dict]:
    """Issue 10's cases: every disturbance set at every delay, for one configuration."""
    return [{"config": config, "example": 2, "set": name, "tau": tau, "method": method,
             "duration": duration, "overrides": {"method": method, **(overrides or {})}}
            for name in sets for tau in taus]


def white_noise_backtest(seed: int, gain: float = 20.0, dt: float = 0.001,
                         horizon: float = 2.0, duration: float = 600.0) -> dict:
    """The forecaster on white noise seen through the observer's lag ``l / (s + l)``.

    Unit-intensity white noise is filtered as the observer filters ``F`` (forward Euler
    at ``dt``) and given to :class:`ARForecaster` with the shipped settings; returns the
    mean squared errors ``N = ceil(horizon / 0.1)`` samples ahead of its forecast, of the
    hold and of the signal's mean (0), the variance, the lag-1 correlation of the 0.1 s
    samples and the share of origins at which the back-test used the forecast.
    """
    import numpy as np

    from ..core.forecaster import ARForecaster
    rng = np.random.default_rng(seed)
    steps = int(round(duration / dt))
    noise = rng.normal(size=steps) / np.sqrt(dt)
    forecaster = ARForecaster(1, lag=1.0 / gain)
    every = int(round(forecaster.sample_period / dt))
    ahead = int(np.ceil(horizon / forecaster.sample_period - 1e-9))
    value, samples, pending, errors, used = 0.0, [], {}, [], []
    for k in range(steps):
        if k % every == 0:
            forecaster.observe(k * dt, [value], horizon)
            index = len(samples)
            samples.append(value)
            if index in pending:
                forecast, hold = pending.pop(index)
                errors.append(((forecast - value) ** 2, (hold - value) ** 2, value ** 2))
            if forecaster.knots is not None:
                pending[index + ahead] = (float(forecaster.knots[1 + ahead, 0]), value)
            if len(forecaster.errors) == forecaster.backtest_origins:
                used.append(bool(forecaster.active[0]))
        value += dt * gain * (noise[k] - value)
    errors = np.array(errors[forecaster.backtest_origins:])
    series = np.array(samples[100:])
    return {"seed": seed, "variance": float(series.var()),
            "lag1_correlation": float(np.corrcoef(series[:-1], series[1:])[0, 1]),
            "ahead": ahead, "ar_mse": float(errors[:, 0].mean()),
            "hold_mse": float(errors[:, 1].mean()), "mean_mse": float(errors[:, 2].mean()),
            "ar_over_hold": float(errors[:, 0].mean() / errors[:, 1].mean()),
            "forecast_used_share": float(np.mean(used))}


def add_arguments(parser) -> None:
    parser.add_argument("what", choices=("cost", "cases", "realtime", "forecast", "noise"),
                        help="which benchmark (forecast: issue 10's disturbance sets; noise: "
                             "the forecaster's back-test on white noise through the "
                             "observer's lag)")
    parser.add_argument("--config", type=str, default=None,
                        help="forecast: the configuration (default "
                             "config/predictor_example2.yaml); cost: a configuration to "
                             "time instead of Example 2 with the identification phase")
    parser.add_argument("--sets", type=str, default="shifted,set-b,set-c,paper",
                        help=f"forecast: disturbance sets ({', '.join(DISTURBANCE_SETS)})")
    parser.add_argument("--taus", type=str, default="1,1.5,2,paper",
                        help="forecast: delays (s, or 'paper' for 0.8 + 0.5 sin t)")
    parser.add_argument("--method", type=str, default="predictor", help="forecast: method")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        help="forecast, cost: NAME=JSON parameter override (repeatable)")
    parser.add_argument("--rates", type=str, default="100,200,500,1000",
                        help="realtime: comma-separated sample rates (Hz)")
    parser.add_argument("--tau", type=float, default=2.0, help="cost: the constant delay (s)")
    parser.add_argument("--dt", type=float, default=None, help="cost: sample period (s)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (cost: 10, cases and realtime: 30)")
    parser.add_argument("--jobs", type=int, default=2, help="cases: processes (at most 2)")
    parser.add_argument("--no-oracle", action="store_true", help="cases: skip the true-f bound")
    parser.add_argument("--no-stall-probe", action="store_true",
                        help="realtime: do not watch the machine's own stalls beside the runs")
    parser.add_argument("--only", type=str, default=None,
                        help="cases: comma-separated methods to keep")
    parser.add_argument("--out", type=str, default=None,
                        help="cases: JSON output file (default results/predictor_cases.json); "
                             "realtime: output folder (default results/predictor_realtime)")


def main(args) -> int:
    overrides = {}
    for item in args.overrides:
        name, _, value = item.partition("=")
        overrides[name] = json.loads(value)
    if args.what == "cost":
        for method in ("predictor",):
            figures = measure_cost(args.tau, args.duration or 10.0, method=method, dt=args.dt,
                                   config=args.config, overrides=overrides)
            figures["config"] = args.config
            print(json.dumps(figures))
        return 0
    if args.what == "noise":
        for seed in (1, 2, 3):
            print(json.dumps(white_noise_backtest(seed)), flush=True)
        return 0
    if args.what == "realtime":
        out = Path(args.out or "results/predictor_realtime")
        rows = realtime_rates([float(r) for r in args.rates.split(",")],
                              args.duration or 30.0, out, stall_probe=not args.no_stall_probe)
        (out / "realtime.json").write_text(json.dumps(rows, indent=1))
        done = [row["rate_hz"] for row in rows if row["sustained"]]
        print(f"sustained (finished, <= {100 * SUSTAINED_MISS_SHARE:g} % of samples integrated "
              f"with a held torque, rms error last 10 s <= 0.05): "
              f"{', '.join(f'{r:g} Hz' for r in done) or 'none'}")
        return 0
    from concurrent.futures import ProcessPoolExecutor

    jobs = max(1, min(2, args.jobs))
    if args.what == "forecast":
        from ..core.config import config_dir
        cases = forecast_cases(args.config or str(config_dir() / "predictor_example2.yaml"),
                               args.sets.split(","),
                               [t if t == PAPER_TAU else float(t) for t in args.taus.split(",")],
                               args.method, args.duration or 30.0, overrides)
        out = Path(args.out or "results/predictor_forecast.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        results = []
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for row in pool.map(forecast_case, cases):
                results.append(row)
                print(json.dumps(row), flush=True)
                out.write_text(json.dumps(results, indent=1))
        return 0
    cases = issue_cases(args.duration or 30.0, oracle=not args.no_oracle)
    if args.only:
        keep = set(args.only.split(","))
        cases = [c for c in cases if c["method"] in keep]
    out = Path(args.out or "results/predictor_cases.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    results = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for row in pool.map(run_case, cases):
            results.append(row)
            print(json.dumps(row), flush=True)
            out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(description=__doc__)
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
