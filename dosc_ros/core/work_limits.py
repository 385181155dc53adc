"""Bounds on the work a parameter implies (issue 22 item 5).

A parameter whose implied work (RK4 steps a sample, terms evaluated every sample, memory
held) is beyond what a run can do is refused by a rule that names what it implies and
the limit: the common schema's rules (:mod:`.common_params`) and the methods' groups use
the limits and helpers here.
"""

from __future__ import annotations

#: The most samples a run may have (duration / dt): 1e9 is 11.6 days at dt = 1 ms. A run
#: also has to fit in memory and on the disk; the commands check that before they start.
MAX_SAMPLES = 10 ** 9

#: RK4 steps one sample's prediction may take: (tau.offset + |tau.amplitude|) / max_step.
#: Measured: 2e4 steps took 11 ms a sample (Example 1, predictor); 1e6 is about half a
#: second a sample and 8 MB per array of step inputs (predictor.max_step 1e-300 asked for
#: 1e300 and died with "Maximum allowed size exceeded").
MAX_PREDICTION_STEPS = 10 ** 6
#: RK4 steps of the plant per sample (plant_substeps): 1e5 is about 2 s a sample.
MAX_PLANT_SUBSTEPS = 10 ** 5
#: RBF centres (rbf.centres): n x centres Gaussians four times a sample; measured 55 ms a
#: sample at 1e5 (Example 1), so 1e6 is about half a second a sample and 24 MB a weight set.
MAX_RBF_CENTRES = 10 ** 6
#: States the controller may queue (state_queue_depth), each held in memory.
MAX_STATE_QUEUE = 10 ** 6
#: Terms evaluated every sample: reference sinusoids, disturbance terms, identification
#: frequencies, harmonic frequencies (whose fit is a 2K x 2K system updated every sample).
MAX_TERMS = {"reference.amplitudes": 10 ** 4, "disturbance.amplitudes": 10 ** 4,
             "predictor.identification_frequencies": 10 ** 4,
             "predictor.harmonic_frequencies": 10 ** 3}
#: The AR forecaster: its order (a p x p solve per fit), the samples of its window and the
#: back-test origins it keeps (each a forecast over the horizon).
MAX_AR_ORDER, MAX_AR_WINDOW_SAMPLES, MAX_AR_BACKTEST = 10 ** 3, 10 ** 6, 10 ** 5


def over_limit(p: dict, bounded, terms=()) -> tuple | None:
    """``(name, message)`` for the first count of ``bounded`` (``(name, value, limit,
    what)``) above its limit, else the first of ``terms`` with too many terms, else None."""
    for name, value, limit, what in bounded:
        if isinstance(value, int) and value > limit:
            return name, f"{value} {what}, more than the limit of {limit:.0e}"
    for name in terms:
        broken = too_many_terms(p, name)
        if broken:
            return broken
    return None


def too_many_terms(p: dict, name: str) -> tuple | None:
    """``(name, message)`` when ``p[name]`` has more terms than :data:`MAX_TERMS` allows."""
    limit = MAX_TERMS[name]
    if p.get(name) is not None and len(list(p[name])) > limit:
        return name, (f"{len(list(p[name]))} terms evaluated every sample, more than the "
                      f"limit of {limit:.0e}")
    return None

