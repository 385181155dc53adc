"""Is generated straight-line code worth keeping? ``dosc-ros bench integrator``.

The plant and the paper controller integrate each sample with the one integrator
(:func:`dosc_ros.core.integrate.rk_step`, loops over a tableau and over the controller's
steps). Until issue 23 they ran RK4 as straight-line Python generated with ``exec`` for
their order and gains (no loops, every state a local, every gain a literal). This
benchmark keeps those generated forms as its baseline and runs the offline simulation
of Example 1 (``simulate``, 20 s at dt = 1 ms by default) with each, paired and
alternated in one process:

* ``generic``: the product as it is;
* ``generated plant``, ``generated controller``: one of the two on its old generated form;
* ``generated both``: the code as it was.

It prints the median wall and CPU time of each, the speed-up of each generated form over
the generic one, the machine's load before and after, and whether the four give the same
numbers (they must: the same operations in the same order). The project's rule: generated
code stays only where it is worth at least 2x end to end.
"""

from __future__ import annotations

import os
import statistics
import time
import types

#: Speed-up end to end below which generated straight-line code is not kept.
WORTH_KEEPING = 2.0
#: Example 1 at its own tau = 1 s diverges at t = 1.85 s; at this delay it runs 20 s.
DEFAULT_TAU = 0.02

VARIANTS = ("generic", "generated plant", "generated controller", "generated both")


def add_arguments(parser) -> None:
    parser.add_argument("--duration", type=float, default=20.0,
                        help="simulated seconds of each Example 1 run (default 20)")
    parser.add_argument("--pairs", type=int, default=3,
                        help="rounds of the four variants, alternated (default 3)")
    parser.add_argument("--tau", type=float, default=DEFAULT_TAU,
                        help=f"constant delay (default {DEFAULT_TAU} s)")
    parser.add_argument("--quick", action="store_true", help="2 s runs, 1 round")


# --- the baseline: the generated forms the plant and the controller ran before ----------

def _unpack(names) -> str:
    return ", ".join(names) + ","


def generated_plant_step(plant):
    """``plant.step`` as the straight-line RK4 generated for its order (substeps = 1)."""
    if plant.substeps != 1:
        raise ValueError("generated_plant_step: the baseline has no substeps")
    n = plant.n
    idx = range(n)

    def names(stem):
        return _unpack(f"{stem}{i}" for i in idx)

    def rates(k, state):
        nxt = [f"{state}{i + 1}" for i in range(n - 1)] + ["bu"]
        return [f"{names('f')} = f([{', '.join(f'{state}{i}' for i in idx)}])",
                *(f"k{k}_{i} = f{i} + {nxt[i]} + d{i}" for i in idx)]
    body = ["h2 = dt / 2", "d_mid = d(t + h2)", f"{names('x')} = x",
            f"{names('d')} = d(t)", *rates(1, "x"), f"{names('d')} = d_mid"]
    for k, h in ((2, "h2"), (3, "h2"), (4, "dt")):
        body += [f"s{i} = x{i} + {h} * k{k - 1}_{i}" for i in idx]
        if k == 4:
            body.append(f"{names('d')} = d(t + dt)")
        body += rates(k, "s")
    body.append("h6 = dt / 6")
    body.append("return [" + ", ".join(
        f"x{i} + h6 * (k1_{i} + 2 * k2_{i} + 2 * k3_{i} + k4_{i})" for i in idx) + "]")
    rk4 = _define("rk4", "f, d, bu, t, x, dt", body)
    f, d, b = plant._f, plant._d, plant.b

    def step(t, x, u, dt):
        return rk4(f, d, b * u, t, x, dt)
    return step


def _define(name, arguments, body):
    source = f"def {name}({arguments}):\n" + "".join(f"    {line}\n" for line in body)
    namespace: dict = {}
    exec(compile(source, f"<generated {name}>", "exec"), namespace)  # noqa: S102
    return namespace[name]


def _state_names(n):
    return [f"{block}{i}" for block in ("mu", "om", "rho", "phi", "b", "sa") for i in range(n)]


def _generated_rk4(n, step_gains, aux, obs):
    """The controller's RK4 over one sample, straight-line for this n and these gains."""
    lit = _literal

    def rates(s, out):
        lines = []
        for i, (k, h, g, eps, p, l, gain, leak) in enumerate(step_gains):
            last = i == n - 1
            mu = f"mu{i}_{s}" if aux else "0.0"
            mu_next = f"mu{i + 1}_{s}" if aux and not last else "0.0"
            mu_prev = f"mu{i - 1}_{s}" if aux and i > 0 else "0.0"
            z_prev = f"z{i - 1}" if i > 0 else "0.0"
            if i == 0:
                lines += ["z0 = x0 - yd - " + mu, "od0 = yd_dot"]
            else:
                lines += [f"od{i} = (alpha{i - 1} - om{i}_{s}) / {lit(eps)}",
                          f"z{i} = x{i} - om{i}_{s} - {mu}", f"{out}om{i} = od{i}"]
            lines.append(f"gamma{i} = z{i} - rho{i}_{s}")
            if aux:
                dmu = f"{mu_next} - {lit(h)} * {mu} - {lit(g)} * {mu_prev}"
                lines.append(f"{out}mu{i} = ({dmu}) + u_in" if last else f"{out}mu{i} = {dmu}")
            if obs:
                lines += [f"d_hat{i} = {lit(l)} * (gamma{i} - phi{i}_{s})",
                          f"{out}rho{i} = {lit(p)} * gamma{i} + xn{i} - od{i} - {mu_next}"
                          f" + {lit(h)} * {mu} + {lit(g)} * {mu_prev}",
                          f"{out}phi{i} = {lit(-p)} * gamma{i} + d_hat{i}"]
            d_hat = f"d_hat{i}" if obs else "0.0"
            lines.append(f"{out}b{i} = {lit(gain)} * z{i} - {lit(leak)} * b{i}_{s}")
            if not last:
                ac = f"c{i}" if s == 1 else f"a{s}_{i} * c{i}"
                lines.append(f"alpha{i} = -{z_prev} - {lit(k)} * z{i} - ({ac} + b{i}_{s} * q{i})"
                             f" - {d_hat} - {lit(h)} * {mu} - {lit(g)} * {mu_prev} + od{i}")
        return lines

    moving = ([f"mu{i}" for i in range(n)] if aux else []) + [f"om{i}" for i in range(1, n)] \
        + ([f"rho{i}" for i in range(n)] + [f"phi{i}" for i in range(n)] if obs else []) \
        + [f"b{i}" for i in range(n)]
    names = _state_names(n)
    body = ["h2 = dt / 2", f"{_unpack(f'{v}_1' for v in names)} = y",
            f"{_unpack(f'x{i}' for i in range(n))} = x",
            f"{_unpack(f'xn{i}' for i in range(n))} = x_next",
            f"{_unpack(f'c{i}' for i in range(n))} = c",
            f"{_unpack(f'q{i}' for i in range(n))} = q"]
    for s in (2, 3, 4):
        body.append(f"{_unpack(f'a{s}_{i}' for i in range(n))} = a{s}")
    for s in (1, 2, 3, 4):
        body += rates(s, f"k{s}_")
        if s < 4:
            h = {2: "h2", 3: "h2", 4: "dt"}[s + 1]
            body += [f"{v}_{s + 1} = {v}_1 + {h} * k{s}_{v}" for v in moving]
    for v in sorted(set(names[:5 * n]) - set(moving)):
        body.insert(6, "; ".join(f"{v}_{s} = {v}_1" for s in (2, 3, 4)))
    body.append("h6 = dt / 6")
    final = {v: f"{v}_1 + h6 * (k1_{v} + 2 * (k2_{v} + k3_{v}) + k4_{v})" for v in moving}
    body.append("return [" + ", ".join(final.get(v, f"{v}_1") for v in names) + "]")
    return _define("rk4", "y, x, x_next, yd, yd_dot, c, q, u_in, a2, a3, a4, dt", body)


def _generated_signals(n, step_gains, aux, obs):
    """The controller's ``_signals``, straight-line for this n and these gains."""
    lit = _literal
    body = [f"{_unpack(_state_names(n))} = y", f"{_unpack(f'x{i}' for i in range(n))} = x",
            f"{_unpack(f'c{i}' for i in range(n))} = c",
            f"{_unpack(f'q{i}' for i in range(n))} = q"]
    if not aux:
        body.append("; ".join(f"mu{i} = 0.0" for i in range(n)))
    for i, (k, h, g, eps, p, l, gain, leak) in enumerate(step_gains):
        mu_prev, z_prev = (f"mu{i - 1}", f"z{i - 1}") if i > 0 else ("0.0", "0.0")
        if i == 0:
            body += ["z0 = x0 - yd - mu0", "od0 = yd_dot"]
        else:
            body += [f"z{i} = x{i} - om{i} - mu{i}",
                     f"od{i} = (alpha{i - 1} - om{i}) / {lit(eps)}"]
        body.append(f"d_hat{i} = {lit(l)} * (z{i} - rho{i} - phi{i})" if obs else
                    f"d_hat{i} = 0.0")
        body.append(f"alpha{i} = -{z_prev} - {lit(k)} * z{i} - (c{i} + b{i} * q{i}) - d_hat{i}"
                    f" - {lit(h)} * mu{i} - {lit(g)} * {mu_prev} + od{i}")
    lists = [", ".join(f"{stem}{i}" for i in range(n)) for stem in ("z", "mu", "d_hat", "alpha")]
    body.append("return " + ", ".join(f"[{items}]" for items in lists))
    return _define("signals", "y, x, yd, yd_dot, c, q", body)


def _literal(value) -> str:
    return repr(float(value))


def use_generated_controller(controller) -> None:
    """Run a :class:`~dosc_ros.core.controller.PaperController` on the generated forms."""
    import numpy as np

    controller._multiply, controller._add = np.multiply, np.add
    args = (controller.n, controller._step_gains, controller._aux, controller._obs)
    controller._signals = _generated_signals(*args)
    controller._advance_step = types.MethodType(_generated_advance_step, controller)
    controller._generated_rk4 = _generated_rk4(*args)
    controller._leak_cache = {}


def _leak_stages(self, dt):
    """RK4 of ``a_i' = -leak_i a_i`` from 1 over ``dt``: stage values and end value."""
    cached = self._leak_cache.get(dt)
    if cached is None:
        h2, h6 = dt / 2, dt / 6
        s2, s3, s4, final = [], [], [], []
        for leak in self._w_leak_list:
            k1 = -leak * 1.0
            s2.append(1.0 + h2 * k1)
            k2 = -leak * s2[-1]
            s3.append(1.0 + h2 * k2)
            k3 = -leak * s3[-1]
            s4.append(1.0 + dt * k3)
            k4 = -leak * s4[-1]
            final.append(1.0 + h6 * (k1 + 2 * (k2 + k3) + k4))
        cached = self._leak_cache[dt] = ((s2, s3, s4), final)
    return cached


def _generated_advance_step(self, dt):
    (a2, a3, a4), a_end = _leak_stages(self, dt)
    c = self._c
    x, x_next, yd, yd_dot, q, u_in = self._sample
    y = self._generated_rk4(self._y, x, x_next, yd, yd_dot, c, q, u_in, a2, a3, a4, dt)
    n = self.n
    b = y[4 * n:5 * n]
    ab = self._ab
    ab[0, :, 0] = a_end
    ab[1, :, 0] = b
    current = self._current
    new_w = self._views[1 - current][1]
    self._multiply(self._views[current][0], ab, self._products)
    self._add(*self._product_rows, new_w)
    self._current = 1 - current
    self.W = new_w
    self._w_sq = [max(ai * ai * w + 2 * ai * bi * ci + bi * bi * qi, 0.0)
                  for ai, bi, w, ci, qi in zip(a_end, b, self._w_sq, c, q)]
    y[4 * n:] = [0.0] * n + [1.0] * n
    self._y = y
    self._sample = None


# --- the measurement ----------------------------------------------------------------------

def make_loop(params: dict, variant: str):
    """The offline simulator's loop for ``params`` with ``variant``'s forms."""
    from ..core.controller import PaperController
    from ..core.simulator import Loop

    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    loop = Loop(params)
    if variant in ("generated plant", "generated both"):
        loop.plant.step = generated_plant_step(loop.plant)
    if variant in ("generated controller", "generated both"):
        if not isinstance(loop.controller, PaperController):
            raise ValueError("the generated controller baseline is the paper's controller")
        use_generated_controller(loop.controller)
    return loop


def time_variants(params: dict, pairs: int) -> tuple[dict, bool]:
    """``variant -> [(wall_s, cpu_s), ...]`` over ``pairs`` rounds, each round running the
    variants in an order that alternates; and whether all gave identical records."""
    import numpy as np

    times = {v: [] for v in VARIANTS}
    records = {}
    for round_ in range(pairs):
        order = VARIANTS if round_ % 2 == 0 else VARIANTS[::-1]
        for variant in order:
            loop = make_loop(params, variant)
            wall, cpu = time.perf_counter(), time.process_time()
            result = loop.run()
            times[variant].append((time.perf_counter() - wall, time.process_time() - cpu))
            records.setdefault(variant, np.asarray(result.trajectory.data))
    first = records["generic"]
    same = all(r.shape == first.shape and np.array_equal(r, first, equal_nan=True)
               for r in records.values())
    return times, same


def speed_ups(times: dict) -> dict:
    """``variant -> median over the rounds of generic CPU / variant CPU`` (paired by round)."""
    generic = [c for _, c in times["generic"]]
    return {v: statistics.median(g / c if c > 0 else float("inf")
                                 for g, (_, c) in zip(generic, t))
            for v, t in times.items()}


def _load() -> str:
    try:
        return "load average %.2f on %d cores" % (os.getloadavg()[0], os.cpu_count() or 0)
    except OSError:
        return "load average unknown"


def main(args) -> int:
    from ..core.config import example_config_path, load_suite_params

    duration = 2.0 if args.quick else args.duration
    pairs = 1 if args.quick else args.pairs
    if not duration > 0 or pairs < 1 or not args.tau >= 0:
        from ..errors import CommandLineError
        raise CommandLineError("--duration must be > 0, --pairs >= 1 and --tau >= 0")
    params = load_suite_params(example_config_path(1), {
        "tau.offset": args.tau, "tau.amplitude": 0.0, "duration": duration})
    print(f"bench integrator: simulate Example 1, {duration:g} s at dt = {params['dt']:g} s, "
          f"tau = {args.tau:g} s, {pairs} alternated round(s) of {len(VARIANTS)} variants")
    print(f"  before: {_load()}")
    times, same = time_variants(params, pairs)
    print(f"  after:  {_load()}")
    wall = {v: statistics.median(w for w, _ in t) for v, t in times.items()}
    cpu = {v: statistics.median(c for _, c in t) for v, t in times.items()}
    fastest = {v: min(c for _, c in t) for v, t in times.items()}
    gains = speed_ups(times)
    print(f"  {'variant':<22}{'wall (median)':>15}{'CPU (median)':>15}{'CPU (min)':>12}"
          f"{'speed-up':>11}")
    for variant in VARIANTS:
        print(f"  {variant:<22}{wall[variant]:>13.3f} s{cpu[variant]:>13.3f} s"
              f"{fastest[variant]:>10.3f} s{gains[variant]:>10.2f}x")
    print("  (speed-up: the median over the rounds of the generic run's CPU time over the "
          "variant's in the same round)")
    for variant in VARIANTS[1:]:
        verdict = "worth keeping" if gains[variant] >= WORTH_KEEPING else "not worth keeping"
        print(f"  {variant}: {gains[variant]:.2f}x end to end against the generic step: "
              f"{verdict} (rule: >= {WORTH_KEEPING:g}x)")
    print(f"  same numbers in all four: {'yes' if same else 'NO'}")
    return 0 if same else 1
