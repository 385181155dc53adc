"""Find each method's delay margin: the largest constant tau that still tracks.

For each method, brackets the boundary (doubling up from --start while runs
track, halving down while they do not) and bisects it to --resolution
(0.01 s), judging each run by the tracking criterion (finished without
divergence and rms_error_last10s <= --threshold). Reports the margin with
the two runs that bracket it and every run tested. The search assumes
tracking is monotone in tau: it cannot see a delay that tracks again above
one that did not (cross-check with a sweep). --check-dt [DTS] reruns the
two bracketing runs at finer sample periods (default 0.0005,0.00025 s) and
reports whether any verdict changes. Writes DIR/margin.md and DIR/margin.json.
The searches run on Dask workers (--jobs) or on a running Dask cluster
(--scheduler tcp://HOST:PORT; each task carries its full parameter set).
"""

from __future__ import annotations

import json
import math

from ..errors import EXIT_INTERRUPTED, EXIT_OK, CommandLineError
from .common import engine_errors, make_out_dir
from .outputs import SignalGuard, output_errors
from .sweep import add_common_arguments, parse_positive, parse_taus, resolve_common

DEFAULT_CHECK_DTS = "0.0005,0.00025"


def add_arguments(parser) -> None:
    parser.add_argument("--start", type=str, default="0.5",
                        help="first delay tested (s; default 0.5)")
    parser.add_argument("--max-tau", type=str, default="10",
                        help="largest delay searched (s; default 10)")
    parser.add_argument("--resolution", type=str, default="0.01",
                        help="bisection resolution (s; default 0.01)")
    parser.add_argument("--check-dt", type=str, nargs="?", const=DEFAULT_CHECK_DTS,
                        default=None, metavar="DTS",
                        help="rerun the bracketing runs at these sample periods (s; "
                             f"default {DEFAULT_CHECK_DTS}) and report verdict changes")
    add_common_arguments(parser, out_root="results/margin")


def describe_run(outcome: dict | None) -> str:
    from ..analysis.tables import cell_text
    if outcome is None:
        return "none"
    return f"tau = {outcome['tau']:g} s: {cell_text(outcome)}"


def margin_lines(result: dict) -> list[str]:
    """The report of one method's search."""
    from ..analysis.tables import method_label
    label = method_label(result["method"])
    if result["margin"] is None:
        head = (f"{label}: no margin: it does not track even at tau = "
                f"{result['first_fail']:g} s")
    elif result["capped"]:
        head = f"{label}: margin >= {result['margin']:g} s (the largest delay searched tracked)"
    else:
        head = (f"{label}: margin {result['margin']:.2f} s "
                f"(bracketed to {result['resolution']:g} s)")
    lines = [head,
             f"    last run that tracked:  {describe_run(result['last_pass'])}",
             f"    first run above it that did not: {describe_run(result['first_fail_run'])}",
             "    runs tested, in order: " + "; ".join(
                 f"{o['tau']:g} {'tracked' if o['verdict'] == 'tracked' else o['verdict']}"
                 for o in result["runs"])]
    return lines


def dt_check_lines(rows: list[dict]) -> list[str]:
    from ..analysis.tables import cell_text
    lines = []
    for row in rows:
        change = "CHANGED" if row["changed"] else "same"
        lines.append(f"{row['method']}, tau = {row['tau']:g} s: dt {row['base_dt'] * 1e3:g} ms "
                     f"{row['base_verdict']} -> dt {row['dt'] * 1e3:g} ms "
                     f"{cell_text(row['outcome'])} [{change}]")
    changed = sum(row["changed"] for row in rows)
    lines.append(f"discretisation check: {changed} of {len(rows)} verdicts changed")
    return lines


def main(args) -> int:
    from ..analysis.escape import describe_escape, escape_time_of_config
    from ..analysis.margin import MarginTask, check_discretisation, search_margins
    from ..core.recording import finite_json, write_atomically

    settings = resolve_common(args)
    start = parse_taus(args.start, "--start")[0]
    max_tau = parse_positive(args.max_tau, "--max-tau")
    resolution = parse_positive(args.resolution, "--resolution")
    if start > max_tau:
        raise CommandLineError(f"--start {start:g} is beyond --max-tau {max_tau:g}")
    check_dts = None
    if args.check_dt is not None:
        check_dts = parse_taus(args.check_dt, "--check-dt")
        if any(not (dt > 0 and math.isfinite(dt)) for dt in check_dts):
            raise CommandLineError(f"--check-dt: every period must be > 0, got {args.check_dt!r}")
    config, criterion = settings["config"], settings["criterion"]
    out_dir = make_out_dir(settings["out"])
    escape = escape_time_of_config(config)
    print(describe_escape(settings["label"], escape, settings["bound"]))
    print(f"Criterion: {criterion.describe()}; {settings['duration']:g} s runs, "
          f"dt {settings['dt'] * 1e3:g} ms", flush=True)
    tasks = [MarginTask(args.example, settings["params"], method, criterion,
                        settings["duration"], settings["dt"], start=start,
                        resolution=resolution, max_tau=max_tau)
             for method in settings["methods"]]
    with engine_errors():
        results = search_margins(tasks, jobs=settings["jobs"], scheduler=settings["scheduler"],
                                 label=f"margin {settings['label']}")
    lines = [f"{settings['label']} delay margins",
             describe_escape(settings["label"], escape, settings["bound"]),
             f"Criterion: {criterion.describe()}; {settings['duration']:g} s runs, "
             f"dt {settings['dt'] * 1e3:g} ms; bisection to {resolution:g} s from "
             f"{start:g} s, up to {max_tau:g} s.", ""]
    for result in results:
        lines.extend(margin_lines(result))
    rows = []
    if check_dts:
        with engine_errors():
            rows = check_discretisation(tasks, results, dts=check_dts, jobs=settings["jobs"],
                                        scheduler=settings["scheduler"],
                                        label="discretisation check")
        lines += ["", "Discretisation check (the bracketing delays rerun at finer dt):"]
        lines.extend(dt_check_lines(rows))
    print("\n".join(lines))
    text = "\n".join(line if line.startswith("    ") or not line else line + "  "
                     for line in lines) + "\n"
    document = {"example": args.example, "criterion": criterion.describe(),
                "threshold": criterion.threshold, "escape_time": escape,
                "duration": settings["duration"], "dt": settings["dt"], "margins": results,
                "dt_check": rows}

    def write_json(stream):
        json.dump(finite_json(document), stream, indent=2, allow_nan=False)
        stream.write("\n")
    # Each file whole, signals deferred until they are, a full disk told in one line.
    with SignalGuard("dosc-ros margin") as writing, output_errors(out_dir):
        write_atomically(out_dir / "margin.md", lambda stream: stream.write(text))
        write_atomically(out_dir / "margin.json", write_json)
    print(f"wrote {out_dir}/margin.md, margin.json")
    return EXIT_INTERRUPTED if writing.requested() else EXIT_OK
