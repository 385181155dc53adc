"""Strict-feedback plants of any order n end to end (issue 21, item 1).

A chain ``f_1 = -x1``, ``f_i = 0.1 sin x_{i-1} - x_i``, ``d_i = 0.1 sin(t + i)``, ``b = 1``
of order n, from a user's module (``chain_plants:chainN``) with a declared basis, runs under
the paper's method and the predictor (declared basis) at tau = 0.02 s in ``simulate``;
the order-4 plant of ``examples/my_plant4.py`` runs in ``run`` lock-step equal to
``simulate`` bit for bit. Its ``sweep`` and ``study`` on an embedded Dask cluster (the
workers import the user's module), its ``margin`` and the declared coefficient a study
perturbs by name are checked on docs/own-plant.md's own commands
(``test/test_own_plant_doc.py``), which run the same commands on it. The figures asserted
are the ones measured (docs/own-plant.md gives the commands); the criterion: tracked =
finished and the rms of y - y_d over the last 10 s <= 0.05.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dosc_ros.core.config import load_suite_params
from dosc_ros.core.parameters import ConfigError, defaults, validate
from dosc_ros.core.recording import read_csv
from dosc_ros.core.simulator import simulate, summarise

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

#: The Padé comparator's arrays at n = 4.
PADE4 = {"pade.k": [5.0] * 4, "pade.Lambda": [0.01] * 4, "pade.sigma": [5.0] * 4,
         "pade.c": [8.0] * 4, "pade.l": [20.0] * 4, "pade.beta": [0.05] * 3}


def _chain_orders():
    sys.path.insert(0, str(EXAMPLES))
    try:
        import chain_orders
    finally:
        sys.path.remove(str(EXAMPLES))
    return chain_orders


chain_orders = _chain_orders()
#: examples/chain_orders.py: the chain's parameters at order n.
chain_params = chain_orders.chain_params


@pytest.fixture
def chain_dir(tmp_path, monkeypatch):
    """A folder holding the user's module (examples/chain_plants.py), importable here and
    (as cwd) by the commands."""
    shutil.copy(EXAMPLES / "chain_plants.py", tmp_path / "chain_plants.py")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop("chain_plants", None)


def command(*args, cwd, timeout=600):
    """``dosc-ros ARGS`` as a user runs it, from ``cwd`` (PYTHONPATH untouched)."""
    return subprocess.run([sys.executable, "-m", "dosc_ros.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def test_every_per_step_array_is_sized_by_n_with_its_name_and_lengths(chain_dir):
    base = {**defaults(), **chain_params(4)}
    validate(base)
    for name, want in (("k", 4), ("h", 4), ("g", 3), ("Lambda", 4), ("sigma", 4), ("p", 4),
                       ("l", 4), ("eps", 3), ("x0", 4), ("predictor.k", 4),
                       ("predictor.eps", 3)):
        with pytest.raises(ConfigError) as caught:
            validate({**base, name: [1.0] * (want + 1)})
        assert str(caught.value) == (f"{name}: must have {want} entries "
                                     f"({'n' if want == 4 else 'n-1'} with n = 4), got "
                                     f"{want + 1}")
    with pytest.raises(ConfigError, match=r"^pade.k: must have 4 entries \(n with n = 4\), "
                                          r"got 3$"):
        validate({**base, "method": "pade"})             # its n = 3 default, now read
    pade = {**base, "method": "pade", **PADE4}
    validate(pade)
    for name, want in (("pade.k", 4), ("pade.c", 4), ("pade.beta", 3)):
        with pytest.raises(ConfigError, match=rf"^{name}: must have {want} entries"):
            validate({**pade, name: [1.0] * (want + 2)})
    with pytest.raises(ConfigError, match=r"^predictor.regressor_mask: must be n \(n \+ 1\) = "
                                          r"20 entries"):
        validate({**base, "predictor.basis": "generic", "predictor.regressor_mask": [1.0] * 12})
    with pytest.raises(ConfigError, match=r"^predictor.harmonic_channels: entry 1 must be an "
                                          r"integer in 1..n = 4, got 5.0"):
        validate({**base, "method": "predictor", "predictor.disturbance_model": "harmonic",
                  "predictor.harmonic_frequencies": [1.0, 2.0],
                  "predictor.harmonic_channels": [4.0, 5.0]})
    # The paper's method at n = 4 reads none of the predictor's or Padé's arrays: their
    # n = 3 defaults stay unread; given, they must fit.
    assert validate({**defaults(), **chain_params(4), "predictor.k": [3.0, 3.0, 3.0],
                     "method": "paper"})["n"] == 4
    with pytest.raises(ConfigError, match=r"^pade.k: must have 4 entries"):
        validate({**base, "method": "paper", "pade.k": [1.0, 2.0]})


@pytest.mark.slow
@pytest.mark.parametrize("n, method, duration, tracked", [
    (2, "paper", 20.0, True), (2, "predictor", 20.0, True),
    (4, "paper", 20.0, True), (4, "predictor", 12.0, True)])
def test_a_chain_of_order_n_runs_in_simulate(chain_dir, n, method, duration, tracked):
    params = validate({**defaults(), **chain_params(n), "method": method,
                       "duration": duration})
    result = simulate(params)
    summary = summarise(result, params)
    assert result.finished, result.diagnosis
    assert len(result.trajectory.columns) == 1 + n + 4 + 5 * n
    assert summary["truth"] == {"available": True}
    assert np.isfinite(result.trajectory.column(f"Dtrue{n}")).all()
    assert (summary["rms_error_last10s"] <= 0.05) is tracked, summary["rms_error_last10s"]


def test_order_6_is_simulated_to_a_one_line_divergence(chain_dir):
    """What order 6 does under the paper's method with these gains (docs/own-plant.md): the
    first commands after the delay blow the state up, reported as a divergence."""
    params = validate({**defaults(), **chain_params(6), "duration": 0.1})
    result = simulate(params)
    assert not result.finished and result.diverged_at < 0.05
    assert result.diagnosis.startswith(f"diverged at t = {result.diverged_at:g} s: |x")
    assert len(result.trajectory.columns) == 1 + 6 + 4 + 5 * 6


@pytest.mark.slow
def test_the_pade_comparator_serves_order_4(chain_dir):
    """Its design is written for any n (n + 1 steps): it validates, builds and runs."""
    params = validate({**defaults(), **chain_params(4), "method": "pade", "duration": 1.0,
                       **PADE4})
    result = simulate(params)
    assert result.steps == 1000 and result.trajectory.columns[-1] == "Wnorm4"


@pytest.mark.slow
@pytest.mark.ros
def test_run_lockstep_of_a_user_order_4_plant_equals_simulate_bit_for_bit(ros_domain, tmp_path,
                                                                        monkeypatch):
    pytest.importorskip("rclpy")
    for name in ("my_plant4.py", "my_plant4.yaml"):
        (tmp_path / name).write_text((EXAMPLES / name).read_text(), encoding="utf-8")
    done = command("run", "--config", "my_plant4.yaml", "--duration", "0.3", "--no-figures",
                   "--out", "run", cwd=tmp_path, timeout=180)
    assert done.returncode == 0, done.stderr
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        params = load_suite_params(tmp_path / "my_plant4.yaml", {"duration": 0.3})
        reference = simulate(params).trajectory
    finally:
        sys.modules.pop("my_plant4", None)
    header, data = read_csv(tmp_path / "run" / "trajectory.csv")
    assert header == reference.columns and header[1:5] == ["x1", "x2", "x3", "x4"]
    assert data.shape == reference.data.shape == (300, len(header))
    assert np.array_equal(data, reference.data)            # bit for bit
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["mode"] == "lockstep" and summary["finished"] is True
