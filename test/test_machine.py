"""The machine probe of the benchmarks: stalls against slipped samples, and the probe itself."""

from __future__ import annotations

import json
import time

import pytest

from dosc_ros.benchmarks.machine import (ProbeReport, StallProbes, attribute_slips,
                                         chance_explained, steal_share,
                                         summary_slips_explained)


def record(cpu, stalls, fifo=True):
    return {"cpu": cpu, "fifo": fifo, "fifo_refusal": None if fifo else "SCHED_FIFO: denied",
            "wakeups": 1000, "lateness_max_s": max([s[1] for s in stalls], default=0.0),
            "lateness_p99_s": 1e-4, "stalls": stalls}


def test_a_slip_is_explained_by_5_ms_of_stalls_on_one_cpu_up_to_tau_before_it():
    # Loop from t = 100 s at 1 ms, tau = 20 ms: samples 500..509 span 100.500 .. 100.510 s,
    # and their torques answer states of about 20 ms earlier: the span looked at is
    # [100.478, 100.510].
    windows = [(500, 509)]

    def explained(*stalls):
        return attribute_slips(windows, 100.0, 0.001, 0.02, stalls)[0]
    assert explained((100.504, 0.030, 0)) == 10          # 6 ms of it inside the span
    assert explained((100.490, 0.003, 0), (100.495, 0.003, 0)) == 10   # a burst: 6 ms
    assert explained((100.490, 0.0025, 0), (100.495, 0.0025, 1)) == 0    # 2.5 ms a CPU
    assert explained((100.476, 0.004, 1)) == 0           # only 2 ms of it in the span
    assert explained((100.470, 0.006, 0)) == 0           # ended before the span
    assert explained((100.511, 0.030, 0)) == 0           # after the slips: explains nothing
    assert attribute_slips([(1, 1), (500, 509)], 100.0, 0.001, 0.02,
                           [(100.505, 0.03, 1)]) == (10, 11)
    assert attribute_slips([], 0.0, 0.001, 0.02, []) == (0, 0)


def test_by_chance_only_the_windows_near_a_stall_are_explained():
    # 1000 samples from t = 0; one 6 ms stall at 0.5 s. Windows of 10 samples every 10:
    # those whose span [t(k0) - 22 ms, t(k0 + 10)] holds 5 ms of it: k0 = 500, 510, 520
    # (k0 = 490 ends at 0.500 s, k0 = 530 starts at 0.508 s), of the 100 windows.
    stalls = [(0.5, 0.006, 0)]
    share = chance_explained(1000, 10, 0.0, 0.001, 0.02, stalls)
    assert share == pytest.approx(3 / 100, abs=1e-12)
    assert chance_explained(1000, 10, 0.0, 0.001, 0.02, []) == 0.0
    with pytest.raises(ValueError, match="length"):
        chance_explained(1000, 0, 0.0, 0.001, 0.02, stalls)


def test_a_run_summary_is_set_against_the_probes_only_when_both_are_there():
    report = ProbeReport([record(0, [[100.504, 0.030]])])
    summary = {"slip_windows": [[500, 509], [900, 900]], "loop_start_monotonic": 100.0}
    assert summary_slips_explained(summary, 0.001, 0.02, report) == 10
    assert summary_slips_explained(summary, 0.001, 0.02, ProbeReport()) is None
    assert summary_slips_explained({"slip_windows": [[1, 2]]}, 0.001, 0.02, report) is None


def test_attribute_slips_refuses_bad_arguments():
    with pytest.raises(ValueError, match="dt"):
        attribute_slips([], 0.0, 0.0, 0.02, [])
    with pytest.raises(ValueError, match="k0 <= k1"):
        attribute_slips([(5, 4)], 0.0, 0.001, 0.02, [])


def test_the_report_counts_stalls_that_overlap_across_cpus():
    report = ProbeReport([record(0, [[10.0, 0.030], [20.0, 0.006], [30.0, 0.003]]),
                          record(1, [[10.01, 0.040], [25.0, 0.010]])])
    assert report.stalls() == [(10.0, 0.030, 0), (10.01, 0.040, 1), (20.0, 0.006, 0),
                               (25.0, 0.010, 1)]
    assert report.stalls(0.02) == [(10.0, 0.030, 0), (10.01, 0.040, 1)]
    assert report.joint_stalls() == 2     # the two at 10 s overlap; 20 s and 25 s do not
    text = report.describe()
    assert "CPU 0 (SCHED_FIFO" in text and ">= 20 ms: 1" in text
    assert "stopped in stalls > 2 ms: 39 ms in all" in text
    assert "(the whole machine stopped): 2" in text
    fallback = ProbeReport([record(0, [], fifo=False)]).describe()
    assert "default class: SCHED_FIFO: denied" in fallback
    assert "no record" in ProbeReport().describe()


@pytest.mark.serial
def test_the_probes_run_one_per_cpu_and_report_their_wakeups(tmp_path):
    with StallProbes(save_to=tmp_path / "stalls.json") as probes:
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            time.sleep(0.05)
    cpus = probes.report.cpus
    assert len(cpus) >= 1
    assert json.loads((tmp_path / "stalls.json").read_text())["cpus"] == cpus
    for rec in cpus:
        # At most one wake-up per 1 ms; at least a few in 0.5 s even on a loaded machine.
        assert 5 <= rec["wakeups"] <= 600
        assert rec["lateness_max_s"] >= 0 and rec["lateness_p99_s"] is not None
        assert rec["fifo"] or rec["fifo_refusal"]
        assert all(length > 0.002 for _, length in rec["stalls"])
    with StallProbes(enabled=False, save_to=tmp_path / "none.json") as probes:
        pass
    assert probes.report.cpus == [] and not (tmp_path / "none.json").exists()
    with pytest.raises(ValueError, match="threshold"):
        StallProbes(threshold=0.0)


def test_the_periodic_share_finds_stalls_that_keep_one_phase_of_a_period():
    # Three stalls at 7 ms past a 100 ms boundary, one at 52 ms; one too short to count.
    report = ProbeReport([record(0, [[10.107, 0.005], [12.4071, 0.006], [13.052, 0.008]]),
                          record(1, [[20.3072, 0.004], [21.5, 0.003]])])
    assert report.periodic_share() == (3, 4)
    assert "one 5 ms phase of a 100 ms period: 3 of 4" in report.describe()
    assert ProbeReport().periodic_share() == (0, 0)
    with pytest.raises(ValueError, match="width"):
        report.periodic_share(period=0.1, width=0.2)


def test_steal_share_is_the_steal_column_over_the_total():
    before = [0] * 10
    after = [50, 0, 30, 900, 0, 0, 0, 20, 0, 0]
    assert steal_share(before, after) == pytest.approx(0.02, abs=1e-12)
    assert steal_share(None, after) is None
