"""``dosc-ros`` end to end, run as a subprocess: a short simulate, the divergence path, bad
command-line input (one line on stderr, non-zero exit, no traceback), and ``bench core``."""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).parent / "dosc-ros"


def dosc_ros(*args, timeout=300):
    command = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "dosc_ros.cli"]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(command + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO, env=env)


def _stderr_lines(proc):
    return [line for line in proc.stderr.splitlines() if line.strip()]


def _read(out):
    with open(out / "trajectory.csv", newline="") as stream:
        rows = list(csv.reader(stream))
    return rows[0], [[float(v) for v in row] for row in rows[1:]], \
        json.loads((out / "summary.json").read_text())


HEADER = ("t,x1,x2,x3,yd,e,v,u,mu1,mu2,mu3,z1,z2,z3,Dhat1,Dhat2,Dhat3,Dtrue1,Dtrue2,Dtrue3,"
          "Wnorm1,Wnorm2,Wnorm3").split(",")
FIGURES = ["tracking.png", "tracking_error.png", "states.png", "surfaces.png", "auxiliary.png",
           "weights.png", "disturbance_estimates.png", "control.png"]


def test_simulate_short_run_end_to_end(tmp_path):
    out = tmp_path / "run"
    proc = dosc_ros("simulate", "--example", 2, "--tau", 0.05, "--duration", 0.4, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    header, rows, summary = _read(out)
    assert header == HEADER
    assert len(rows) == 400 == summary["steps"]
    col = {name: [row[i] for row in rows] for i, name in enumerate(header)}
    assert col["t"][:3] == [0.0, 0.001, 0.002] and col["t"][-1] == pytest.approx(0.399)
    for x1, yd, e in zip(col["x1"], col["yd"], col["e"]):
        assert e == pytest.approx(x1 - yd, abs=1e-15)
    # u = D(v(t - tau)): zero before the first command arrives (t < 0.05), then the
    # dead-zone (m = 2.5, b_r = 2, b_l = -2) of the command 50 samples earlier.
    def dz(v):
        return 2.5 * (v - 2.0) if v >= 2.0 else (2.5 * (v + 2.0) if v <= -2.0 else 0.0)
    assert all(u == 0.0 for u in col["u"][:50])
    for k in range(50, 400):
        assert col["u"][k] == pytest.approx(dz(col["v"][k - 50]), rel=1e-12, abs=1e-12)
    for key in ("example", "tau", "dt", "duration", "finished", "diverged_at", "rms_error",
                "rms_error_last10s", "max_abs_error_last10s", "max_abs_v", "steps", "wall_s"):
        assert key in summary, key
    assert summary["example"] == 2 and summary["tau"] == 0.05 and summary["dt"] == 0.001
    assert summary["duration"] == 0.4 and summary["finished"] is True
    assert summary["diverged_at"] is None
    assert summary["max_abs_v"] == pytest.approx(max(abs(v) for v in col["v"]))
    assert summary["rms_error"] == pytest.approx(
        math.sqrt(sum(e * e for e in col["e"]) / len(rows)), rel=1e-12)
    for name in FIGURES:
        assert (out / name).stat().st_size > 1000, name


def test_simulate_time_varying_delay_is_described(tmp_path):
    proc = dosc_ros("simulate", "--example", 2, "--duration", 0.05, "--out", tmp_path,
                    "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert _read(tmp_path)[2]["tau"] == "0.8+0.5*sin(1*t)"


def test_divergence_path(tmp_path):
    # Example 1 at its own delay tau = 1 s diverges at t = 1.85 s (|x| passes the bound
    # 1000). The run must stop there, keep every row up to then and say so in one line.
    proc = dosc_ros("simulate", "--example", 1, "--duration", 3, "--out", tmp_path,
                    "--no-figures")
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    header, rows, summary = _read(tmp_path)
    assert summary["finished"] is False
    assert summary["diverged_at"] == pytest.approx(1.85, abs=0.01)
    assert len(rows) == summary["steps"] == round(summary["diverged_at"] / 0.001)
    assert rows[-1][0] == pytest.approx(summary["diverged_at"] - 0.001)
    diagnosis = [line for line in _stderr_lines(proc) if "diverged" in line]
    assert len(diagnosis) == 1 and "exceeds the divergence bound" in diagnosis[0]


def test_divergence_by_overflow_inside_a_step_is_a_divergence(tmp_path):
    # Without compensation at tau = 0.05 Example 1 blows up so fast that exp(-x3) overflows
    # within an RK4 step while |x| is still below the bound: still exit 3 and data kept.
    proc = dosc_ros("simulate", "--example", 1, "--tau", 0.05, "--method", "no-compensation",
                    "--duration", 1, "--out", tmp_path, "--no-figures")
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    _, rows, summary = _read(tmp_path)
    assert summary["finished"] is False and summary["diverged_at"] is not None
    assert len(rows) == summary["steps"] > 0
    assert "could not be integrated" in summary["diagnosis"]


@pytest.mark.parametrize("args, says", [
    (["--example", 3], "--example"),
    (["--example", "one"], "--example"),
    (["--example", 1, "--duration", -1], "--duration"),
    (["--example", 1, "--duration", "nan"], "--duration"),
    (["--example", 1, "--dt", 0], "--dt"),
    (["--example", 1, "--tau", -0.5], "--tau"),
    (["--example", 1, "--tau", "abc"], "--tau"),
    (["--example", 1, "--config", "/nonexistent/params.yaml"], "--config"),
    (["--example", 1, "--config", "."], "--config"),
    (["--example", 1, "--method", "nope"], "method"),
    (["--example", 1, "--duration", 0.0001], "duration"),         # shorter than dt
    ([], "--example"),
    # Issue 9: a sample count beyond the stated limit, or a run whose files would not fit
    # on the disk, is refused before anything is allocated (each says which). Memory is
    # no limit any more (a constant working set): 1e9 samples need about 1.7 TB of disk
    # (CSV, bag, working record), more than this machine has.
    (["--example", 1, "--dt", "1e-12"], "more than the limit of 1e+09"),
    (["--example", 1, "--duration", "1e15"], "more than the limit of 1e+09"),
    (["--example", 1, "--duration", "1e6"], "needs about"),
])
def test_bad_command_line_input(tmp_path, args, says):
    proc = dosc_ros("simulate", *args, "--out", tmp_path / "out", "--no-figures")
    assert proc.returncode == 2
    lines = _stderr_lines(proc)
    assert len(lines) == 1, proc.stderr
    assert "error" in lines[0] and says in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "trajectory.csv").exists()


@pytest.mark.parametrize("text, says", [
    ("/**: {ros__parameters: {k: [1, 2}", "not valid YAML"),
    ("/**:\n  ros__parameters:\n    k: [20.0, -30.0, 40.0]\n", "k: every entry must be > 0"),
    ("/**: {ros__parameters: {dt: 2001-13-01}}", "config"),
    # Issue 9: each of these was a traceback.
    ("/**: {ros__parameters: {rbf: {centres: []}}}", "rbf.centres: must have at least one"),
    ("/**: {ros__parameters: {rbf: {width: 1.0e-300}}}", "rbf.width: must be >= 1e-150"),
    ("/**/plant: {ros__parameters: {x0: [1.0e+300, 0, 0]}}",
     "x0: |x0[0]| = 1e+300 exceeds divergence_bound 1000"),
    ("/**: {ros__parameters: {dt: 0.001}, foo: 1}", "'foo' beside ros__parameters"),
])
def test_bad_config_file(tmp_path, text, says):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    proc = dosc_ros("simulate", "--example", 1, "--config", path, "--out", tmp_path / "out")
    assert proc.returncode == 2
    lines = _stderr_lines(proc)
    assert len(lines) == 1 and says in lines[0], proc.stderr


def test_bench_core_quick_prints_figures_and_targets():
    proc = dosc_ros("bench", "core", "--quick", "--updates", 500, "--duration", 0.5)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "median" in out and "p99" in out and "x real time" in out
    assert "target <= 50 us" in out and "target >= 10x" in out
    assert "tau = 0.02 s" in out and "finished" in out


@pytest.mark.serial
@pytest.mark.slow
def test_bench_ros_realtime_only_prints_slips_beside_the_machine_probe(tmp_path):
    pytest.importorskip("rclpy")
    proc = dosc_ros("bench", "ros", "--skip-lockstep", "--realtime-rates", "500",
                    "--realtime-duration", 1, "--out", tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "bare three-process ring" not in out   # --skip-lockstep
    # (whether it finishes depends on the machine's load: only the report is asserted)
    assert "real time 500 Hz, Example 1, tau = 0.02 s: " in out, out
    assert "samples: state-to-torque latency median" in out
    assert "slipped (integrated with the held torque)" in out
    assert "slipped samples within tau of >= 5 ms of machine stalls on one CPU" in out
    assert "stall probe CPU 0" in out
    stalls = json.loads((tmp_path / "realtime_500" / "machine_stalls.json").read_text())
    assert stalls["probe_period_s"] == 0.001 and len(stalls["cpus"]) >= 1


@pytest.mark.serial
def test_bench_machine_prints_each_cpu():
    proc = dosc_ros("bench", "machine", "--duration", 0.5)
    assert proc.returncode == 0, proc.stderr
    assert "stall probe CPU 0" in proc.stdout and "wake-ups of 1 ms" in proc.stdout


@pytest.mark.parametrize("args, says", [
    (["bench", "ros", "--realtime-rates", "0"], "--realtime-rates"),
    (["bench", "ros", "--realtime-repeats", 0], "--realtime-repeats"),
    (["bench", "machine", "--duration", -1], "--duration"),
    (["run", "--example", 1, "--namespace", "a b!"], "not a valid ROS 2 namespace"),
    (["run", "--example", 1, "--namespace", "/a//b"], "must not contain repeated '/'"),
    (["run", "--example", 1, "--namespace", "/1abc"], "token that starts with a number"),
    (["run", "--example", 1, "--discovery-timeout", -5], "--discovery-timeout"),
    (["run", "--example", 1, "--discovery-timeout", "nan"], "--discovery-timeout"),
    (["run", "--example", 1, "--silence-timeout", "inf"], "--silence-timeout"),
    (["echo", "bad topic!"], "not a valid ROS 2 topic"),
    (["echo", "/dosc/plant/state", "--every", 0], "--every"),
    (["param", "set", "/dosc/controller", "k", "[1,"], "is not valid YAML"),
    (["param", "get", "/dosc/controller", "k", "--timeout", "-1"], "--timeout"),
    (["param", "get", "bad node!", "k"], "not a valid ROS 2 node"),
    (["param", "get", "/a//controller", "k"], "not a valid ROS 2 node"),
])
def test_bad_ros_side_input_is_one_line_exit_2(tmp_path, args, says):
    pytest.importorskip("rclpy")
    proc = dosc_ros(*args, *(["--out", tmp_path / "out"] if args[0] == "run" else []))
    assert proc.returncode == 2, proc.stderr
    lines = _stderr_lines(proc)
    assert len(lines) == 1 and "error" in lines[0] and says in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()      # refused before the folder was touched


@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--tau"], ["nonsense"],
                                  ["bench", "core", "--bogus"]])
def test_help_and_argument_errors_import_only_the_parser(argv):
    # Their cost is start-up (target 0.15 s, measured by `dosc-ros bench startup`): no
    # command may pull numpy, the core, rclpy, matplotlib, tqdm or dask in to print them.
    heavy = ["numpy", "dosc_ros.core", "rclpy", "matplotlib", "tqdm", "distributed",
             "yaml", "concurrent.futures"]
    code = ("import sys\nfrom dosc_ros.cli import main\ntry:\n    status = main(sys.argv[1:])\n"
            "except SystemExit as exc:\n    status = exc.code\n"
            f"print('LOADED', [m for m in {heavy!r} if m in sys.modules])\n")
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True,
                          text=True, timeout=60)
    assert "LOADED []" in proc.stdout, proc.stdout + proc.stderr
    assert ("usage:" in proc.stdout) if argv == ["--help"] else ("error:" in proc.stderr)


def test_bench_startup_reports_paired_cpu_ratios_against_the_targets():
    from dosc_ros.benchmarks.startup_bench import report

    got = {"plain": [(2.0, 2.5), (4.0, 4.4)], "core": [(0.5, 0.6), (1.0, 1.1)],
           "simulate": [(1.0, 1.5), (4.0, 4.1)],
           "no_figures": [(0.5, 0.9), (1.0, 1.3)], "help": [(0.05, 0.1), (0.07, 0.14)],
           "usage_error": [(0.06, 0.1), (0.06, 0.12)]}
    lines = report(got)
    assert lines[2].startswith("plain numpy script: 3.00 s CPU"), lines
    assert lines[3].startswith("core script (the core's objects in a loop): 0.75 s CPU"), lines
    # Ratios are taken within a round (1.0 / 2.0 and 4.0 / 4.0), then their median.
    assert lines[5] == ("  CPU / plain numpy script 0.75 (paired rounds 0.50, 1.00; target "
                        "<= 0.50: MISSED)"), lines
    assert lines[6] == ("  CPU / core script 3.00 (paired rounds 2.00, 4.00; no target: it "
                        "runs this loop and more)"), lines
    assert "CPU / plain numpy script 0.25 (paired rounds 0.25, 0.25; target <= 0.33: met)" \
        in lines[8], lines
    assert "CPU / core script 1.00 (paired rounds 1.00, 1.00" in lines[9], lines
    assert lines[0] == ("dosc-ros --help: 0.120 s wall, 0.060 s CPU (median; target <= 0.15 s "
                        "wall: met)"), lines[0]
    assert lines[1].endswith("wall: met)") and "0.110 s wall" in lines[1], lines[1]


@pytest.mark.slow
def test_bench_startup_runs_the_three_processes_paired():
    proc = dosc_ros("bench", "startup", "--rounds", 1, "--duration", 0.05)
    assert proc.returncode == 0, proc.stderr
    for says in ("dosc-ros --help: ", "plain numpy script: ", "core script ",
                 "simulate --no-figures: ", "CPU / plain numpy script", "CPU / core script",
                 "load average"):
        assert says in proc.stdout, proc.stdout


def test_every_command_and_bench_suite_answers_help_in_process(capsys):
    # Each sub-command's (and bench suite's) own module builds its arguments here, in this
    # process (the fast lane's module check counts it; the runs themselves are subprocesses).
    from dosc_ros.cli import SUBCOMMANDS, main
    from dosc_ros.commands.bench import SUITES

    for words in [[name] for name in SUBCOMMANDS] + [["bench", name] for name in SUITES]:
        with pytest.raises(SystemExit) as done:
            main([*words, "--help"])
        assert done.value.code == 0, words
        assert capsys.readouterr().out.startswith(f"usage: dosc-ros {' '.join(words)} "), words
