"""Fuzzy motion controller: rule-based inference (additive by default, or Mamdani),
vectorised with numpy.

Inputs: heading error and placement; outputs: normalised steering and force
(``coopnav.core.config.FuzzyConfig`` documents the variables). The rule base
and membership functions are data. ``FuzzyInference`` is the exact inference
of either kind the configuration names, over a sampled output universe, for
any number of robots at once: ``mamdani`` (min AND, clipping, max
aggregation, centroid) or ``additive`` (product AND, scaling, sum aggregation,
centroid). The additive model's output is a firing-weighted mean of the
consequents' centroids, so it moves monotonically with the heading error; the
min/max model dips slightly where two placement sets overlap. ``ControlSurface`` tabulates it
once on a fine grid and interpolates bilinearly, which is what runs every
control step; its deviation from the exact inference is checked in the tests.
"""

from __future__ import annotations

import math

import numpy as np

from coopnav.core.fuzzy_rules import FuzzyConfig, MembershipFunction


def membership(points: tuple[float, ...], x: np.ndarray) -> np.ndarray:
    """Evaluate a triangle (a, b, c) or trapezoid (a, b, c, d) at ``x``.

    Degenerate edges (a == b or c == d) are shoulders: full membership up to
    the edge, so sets at the ends of a universe cover it.
    """
    if len(points) == 3:
        a, b, c = points
        d = c
        c = b
    else:
        a, b, c, d = points
    x = np.asarray(x, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rise = np.where(x >= b, 1.0, (x - a) / (b - a)) if b > a else np.where(x >= a, 1.0, 0.0)
        fall = np.where(x <= c, 1.0, (d - x) / (d - c)) if d > c else np.where(x <= d, 1.0, 0.0)
    return np.clip(np.minimum(rise, fall), 0.0, 1.0)


def _universe(sets: dict[str, MembershipFunction], resolution: int) -> np.ndarray:
    lo = min(mf.points[0] for mf in sets.values())
    hi = max(mf.points[-1] for mf in sets.values())
    return np.linspace(lo, hi, resolution)


class _SetBank:
    """All membership functions of one variable, evaluated together by broadcasting."""

    def __init__(self, sets: dict[str, MembershipFunction]) -> None:
        self.labels = list(sets)
        pts = [
            mf.points
            if len(mf.points) == 4
            else (mf.points[0], mf.points[1], mf.points[1], mf.points[2])
            for mf in sets.values()
        ]
        a, b, c, d = (np.array(col, dtype=float) for col in zip(*pts, strict=True))
        self._a, self._d = a, d
        # Shoulders (a == b or c == d) become a vertical edge.
        self._inv_rise = np.where(b > a, 1.0 / np.where(b > a, b - a, 1.0), 1e12)
        self._inv_fall = np.where(d > c, 1.0 / np.where(d > c, d - c, 1.0), 1e12)
        # On a vertical edge the point itself belongs fully (as in ``membership``).
        self._rise_edge = (b <= a).astype(float)
        self._fall_edge = (d <= c).astype(float)
        self.lo = float(a.min())
        self.hi = float(d.max())

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Degrees of membership, shape (len(x), n_sets)."""
        xc = x[:, None]
        rise = (xc - self._a) * self._inv_rise + self._rise_edge
        fall = (self._d - xc) * self._inv_fall + self._fall_edge
        return np.clip(np.minimum(rise, fall), 0.0, 1.0)


class FuzzyInference:
    """Exact inference of the configured rule base, of the kind it names (``inference``:
    additive, the default, or mamdani)."""

    def __init__(self, cfg: FuzzyConfig) -> None:
        self.cfg = cfg
        self._additive = cfg.inference == "additive"
        self._error = _SetBank(cfg.heading_error_deg)
        self._placement = _SetBank(cfg.placement)
        s_labels = list(cfg.steering)
        f_labels = list(cfg.force)
        self.steering_universe = _universe(cfg.steering, cfg.resolution)
        self.force_universe = _universe(cfg.force, cfg.resolution)
        self._s_mf = np.stack(
            [membership(cfg.steering[k].points, self.steering_universe) for k in s_labels]
        )
        self._f_mf = np.stack(
            [membership(cfg.force[k].points, self.force_universe) for k in f_labels]
        )
        e_idx, p_idx = self._error.labels.index, self._placement.labels.index
        s_rules = [
            (p_idx(p), e_idx(e), s_labels.index(o))
            for p, row in cfg.steering_rules.items()
            for e, o in row.items()
        ]
        self._s_p = np.array([r[0] for r in s_rules])
        self._s_e = np.array([r[1] for r in s_rules])
        self._s_onehot = np.eye(len(s_labels))[[r[2] for r in s_rules]]
        f_rules = [(e_idx(e), f_labels.index(o)) for e, o in cfg.force_rules.items()]
        self._f_e = np.array([r[0] for r in f_rules])
        self._f_onehot = np.eye(len(f_labels))[[r[1] for r in f_rules]]
        self.error_range_deg = (self._error.lo, self._error.hi)
        self.placement_range = (self._placement.lo, self._placement.hi)

    def _defuzzify(
        self, firing: np.ndarray, onehot: np.ndarray, out_mf: np.ndarray, universe: np.ndarray
    ) -> np.ndarray:
        if self._additive:
            # Sum of scaled consequents: centroid = Σ s_k m_k / Σ s_k a_k, with
            # a_k, m_k the area and first moment of output set k.
            strength = firing @ onehot
            area = strength @ out_mf.sum(axis=1)
            moment = strength @ (out_mf @ universe)
            return np.where(
                area > 0.0,
                moment / np.where(area > 0.0, area, 1.0),
                0.5 * (universe[0] + universe[-1]),
            )
        # Strength of each output set: max over the rules that conclude it.
        strength = (firing[:, :, None] * onehot[None, :, :]).max(axis=1)
        aggregated = np.minimum(strength[:, :, None], out_mf[None, :, :]).max(axis=1)
        area = aggregated.sum(axis=1)
        centroid = (aggregated @ universe) / np.where(area > 0.0, area, 1.0)
        # No rule fired: the centre of the universe (straight / mid force).
        return np.where(area > 0.0, centroid, 0.5 * (universe[0] + universe[-1]))

    def infer(
        self, heading_error_rad: np.ndarray | float, placement: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Normalised (steering, force) for arrays of inputs (broadcast together)."""
        e_deg, p = np.broadcast_arrays(
            np.degrees(np.atleast_1d(heading_error_rad)),
            np.atleast_1d(np.asarray(placement, dtype=float)),
        )
        e_deg = np.clip(e_deg.ravel(), *self.error_range_deg)
        p = np.clip(p.ravel(), *self.placement_range)
        mu_e = self._error(e_deg)
        mu_p = self._placement(p)
        if self._additive:
            s_fire = mu_p[:, self._s_p] * mu_e[:, self._s_e]
        else:
            s_fire = np.minimum(mu_p[:, self._s_p], mu_e[:, self._s_e])
        steering = self._defuzzify(s_fire, self._s_onehot, self._s_mf, self.steering_universe)
        force = self._defuzzify(mu_e[:, self._f_e], self._f_onehot, self._f_mf, self.force_universe)
        return steering, force

    def infer_chunked(
        self, heading_error_rad: np.ndarray, placement: np.ndarray, chunk: int = 2048
    ) -> tuple[np.ndarray, np.ndarray]:
        """``infer`` over large arrays in bounded memory."""
        s_parts, f_parts = [], []
        for k in range(0, heading_error_rad.size, chunk):
            s, f = self.infer(heading_error_rad[k : k + chunk], placement[k : k + chunk])
            s_parts.append(s)
            f_parts.append(f)
        return np.concatenate(s_parts), np.concatenate(f_parts)


class ControlSurface:
    """The inference tabulated over (heading error, placement), bilinearly interpolated."""

    def __init__(self, inference: FuzzyInference, shape: tuple[int, int] | None = None) -> None:
        n_e, n_p = shape or inference.cfg.surface_shape
        e_lo, e_hi = inference.error_range_deg
        self._e0 = math.radians(e_lo)
        self._e1 = math.radians(e_hi)
        self._p0, self._p1 = inference.placement_range
        self._ne, self._np = n_e, n_p
        self._de = (self._e1 - self._e0) / (n_e - 1)
        self._dp = (self._p1 - self._p0) / (n_p - 1)
        e_grid = np.linspace(self._e0, self._e1, n_e)
        p_grid = np.linspace(self._p0, self._p1, n_p)
        E, P = np.meshgrid(e_grid, p_grid, indexing="ij")
        s, f = inference.infer_chunked(E.ravel(), P.ravel())
        self.steering = s.reshape(n_e, n_p)
        self.force = f.reshape(n_e, n_p)
        # Plain nested lists: scalar lookups in Python are faster than numpy indexing.
        self._s_rows = self.steering.tolist()
        self._f_rows = self.force.tolist()

    def __call__(self, heading_error_rad: float, placement: float) -> tuple[float, float]:
        """Normalised (steering, force) for one robot."""
        ue = (min(max(heading_error_rad, self._e0), self._e1) - self._e0) / self._de
        up = (min(max(placement, self._p0), self._p1) - self._p0) / self._dp
        i = min(int(ue), self._ne - 2)
        j = min(int(up), self._np - 2)
        te, tp = ue - i, up - j
        s0, s1 = self._s_rows[i], self._s_rows[i + 1]
        f0, f1 = self._f_rows[i], self._f_rows[i + 1]
        a, b = 1.0 - te, 1.0 - tp
        steer = a * (b * s0[j] + tp * s0[j + 1]) + te * (b * s1[j] + tp * s1[j + 1])
        force = a * (b * f0[j] + tp * f0[j + 1]) + te * (b * f1[j] + tp * f1[j + 1])
        return steer, force

    def batch(
        self, heading_error_rad: np.ndarray, placement: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised interpolation for many robots."""
        ue = (np.clip(heading_error_rad, self._e0, self._e1) - self._e0) / self._de
        up = (np.clip(placement, self._p0, self._p1) - self._p0) / self._dp
        i = np.minimum(ue.astype(int), self._ne - 2)
        j = np.minimum(up.astype(int), self._np - 2)
        te, tp = ue - i, up - j
        out = []
        for grid in (self.steering, self.force):
            v = (1 - te) * ((1 - tp) * grid[i, j] + tp * grid[i, j + 1]) + te * (
                (1 - tp) * grid[i + 1, j] + tp * grid[i + 1, j + 1]
            )
            out.append(v)
        return out[0], out[1]
