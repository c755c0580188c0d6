"""coopnav's fuzzy motion controller against scikit-fuzzy, same rule base, same run.

scikit-fuzzy implements min/max Mamdani inference (min AND, clipping, max
aggregation, centroid), so the comparison uses coopnav's ``mamdani``
inference with the default membership functions and rules. It checks that
both agree within 1% of each output's range over a grid of inputs, then times
one call each: scikit-fuzzy's ControlSystemSimulation, coopnav's exact
inference, and coopnav's control surface (what runs every control step).

Last line: JSON with ours_us, exact_us, skfuzzy_us, ratio, max_abs_diff.
"""

from __future__ import annotations

import json
import math
import time
import warnings

import numpy as np

from coopnav.core.fuzzy import ControlSurface, FuzzyInference
from coopnav.core.fuzzy_rules import FuzzyConfig


def build_skfuzzy(cfg: FuzzyConfig):
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    def mf(universe, points):
        p = points if len(points) == 4 else (points[0], points[1], points[1], points[2])
        return fuzz.trapmf(universe, list(p))

    error = ctrl.Antecedent(np.arange(-180.0, 180.5, 0.5), "error")
    placement = ctrl.Antecedent(np.linspace(-1.0, 1.0, 201), "placement")
    steering = ctrl.Consequent(np.linspace(-1.0, 1.0, cfg.resolution), "steering")
    force = ctrl.Consequent(np.linspace(0.0, 1.0, cfg.resolution), "force")
    for var, sets in (
        (error, cfg.heading_error_deg),
        (placement, cfg.placement),
        (steering, cfg.steering),
        (force, cfg.force),
    ):
        for label, m in sets.items():
            var[label] = mf(var.universe, m.points)
    rules = [
        ctrl.Rule(placement[p] & error[e], steering[o])
        for p, row in cfg.steering_rules.items()
        for e, o in row.items()
    ]
    rules += [ctrl.Rule(error[e], force[o]) for e, o in cfg.force_rules.items()]
    # cache=False: otherwise repeated inputs are answered from its result cache.
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules), cache=False)


def skfuzzy_eval(sim, e_deg: float, p: float) -> tuple[float, float]:
    sim.input["error"] = e_deg
    sim.input["placement"] = p
    sim.compute()
    return float(sim.output["steering"]), float(sim.output["force"])


def time_per_call(fn, n: int) -> float:
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def main() -> None:
    warnings.filterwarnings("ignore")
    cfg = FuzzyConfig(inference="mamdani")
    exact = FuzzyInference(cfg)
    surface = ControlSurface(exact)
    sim = build_skfuzzy(cfg)

    e_grid = np.linspace(-180.0, 180.0, 49)
    p_grid = np.linspace(-1.0, 1.0, 9)
    diffs_exact, diffs_surface = [], []
    for e in e_grid:
        for p in p_grid:
            ref = skfuzzy_eval(sim, float(e), float(p))
            s_x, f_x = exact.infer(math.radians(e), p)
            s_s, f_s = surface(math.radians(e), float(p))
            # Differences as a fraction of each output's range (steering 2, force 1).
            diffs_exact.append(max(abs(s_x[0] - ref[0]) / 2.0, abs(f_x[0] - ref[1])))
            diffs_surface.append(max(abs(s_s - ref[0]) / 2.0, abs(f_s - ref[1])))

    rng = np.random.default_rng(1)
    inputs = [
        (float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-1, 1))) for _ in range(1000)
    ]

    def run_sk(n):
        for k in range(n):
            e, p = inputs[k % 1000]
            skfuzzy_eval(sim, math.degrees(e), p)

    def run_exact(n):
        for k in range(n):
            e, p = inputs[k % 1000]
            exact.infer(e, p)

    def run_surface(n):
        for k in range(n):
            e, p = inputs[k % 1000]
            surface(e, p)

    sk_us = time_per_call(run_sk, 200)
    exact_us = time_per_call(run_exact, 2000)
    ours_us = time_per_call(run_surface, 100000)
    max_diff = max(diffs_surface)
    print(f"{'':28s}{'per call (us)':>15s}{'vs scikit-fuzzy':>18s}")
    print(f"{'scikit-fuzzy (baseline)':28s}{sk_us:15.1f}{1.0:17.1f}x")
    print(f"{'coopnav exact inference':28s}{exact_us:15.1f}{sk_us / exact_us:17.1f}x")
    print(f"{'coopnav control surface':28s}{ours_us:15.2f}{sk_us / ours_us:17.1f}x")
    print(
        f"max |difference| vs scikit-fuzzy, fraction of output range: exact "
        f"{max(diffs_exact):.4f}, surface {max_diff:.4f} (limit 0.01) over "
        f"{len(diffs_surface)} inputs"
    )
    ok = max_diff <= 0.01
    print("agreement:", "OK" if ok else "FAILED")
    print(
        json.dumps(
            {
                "ours_us": round(ours_us, 3),
                "exact_us": round(exact_us, 2),
                "skfuzzy_us": round(sk_us, 1),
                "ratio": round(sk_us / ours_us, 1),
                "max_abs_diff": round(max_diff, 5),
                "max_abs_diff_exact": round(max(diffs_exact), 5),
                "agree": ok,
            }
        )
    )
    if not ok:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
