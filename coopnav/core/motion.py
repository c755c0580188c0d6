"""Motion controller: the negotiated heading to steering angle and drive force."""

from __future__ import annotations

import functools

from coopnav.core.config import MotionConfig
from coopnav.core.fuzzy import ControlSurface, FuzzyInference
from coopnav.core.fuzzy_rules import FuzzyConfig
from coopnav.core.geometry import wrap
from coopnav.core.types import ActuatorLimits, DriveCommand, MotionState


@functools.lru_cache(maxsize=8)
def _surface_for(fuzzy_json: str) -> ControlSurface:
    return ControlSurface(FuzzyInference(FuzzyConfig.model_validate_json(fuzzy_json)))


class MotionController:
    """Fuzzy steering and force, scaled to the platform's limits (``limits``, which
    the robot's HAL reports).

    The control surface is shared by every controller with the same fuzzy
    configuration (it is built once per process).
    """

    def __init__(
        self, cfg: MotionConfig, backtrack_force_fraction: float, limits: ActuatorLimits
    ) -> None:
        self.cfg = cfg
        self.limits = limits
        self._limit_rad = limits.steering_limit_rad
        self._max_force_n = limits.max_drive_force_n
        self._backtrack_fraction = backtrack_force_fraction
        if cfg.use_surface:
            self._infer = _surface_for(cfg.fuzzy.model_dump_json())
        else:
            exact = FuzzyInference(cfg.fuzzy)

            def _exact(e: float, p: float) -> tuple[float, float]:
                s, f = exact.infer(e, p)
                return float(s[0]), float(f[0])

            self._infer = _exact

    def command(
        self,
        theta_social_rad: float,
        team_yaw_rad: float,
        placement: float,
        state: MotionState,
        backtrack_dir: int,
    ) -> tuple[DriveCommand, float]:
        """(command, heading error). Backtracking drives at a fixed force in
        ``backtrack_dir``; reversing mirrors the steering so the team still
        turns toward the heading (``mirror_reverse_steering``)."""
        error = wrap(theta_social_rad - team_yaw_rad)
        steer_n, force_n = self._infer(error, placement)
        if state is MotionState.BACKTRACK:
            force = backtrack_dir * self._backtrack_fraction * self._max_force_n
            mirror = backtrack_dir < 0 and self.cfg.mirror_reverse_steering
            steer = -steer_n if mirror else steer_n
        else:
            force = force_n * self._max_force_n
            steer = steer_n
        steering = max(-self._limit_rad, min(self._limit_rad, steer * self._limit_rad))
        return DriveCommand(steering_rad=steering, drive_force_n=force), error
