"""Gap acceptance: does a pedestrian approaching the kerb continue across or stop?

The pedestrian, at the decision instant, predicts when they would occupy each lane if they
kept walking (entering at ``t_enter``, leaving at ``t_leave``) and compares it with the
interval during which each approaching vehicle covers the crossing line (constant-speed
extrapolation, i.e. the vehicle's time to arrival). The *safety margin* against one vehicle
is how long before the vehicle reaches the crossing the pedestrian would have left its
lane::

    margin = t_vehicle_in - t_leave

(negative when the two intervals overlap); vehicles gone before the pedestrian enters their
lane (``t_vehicle_gone <= t_enter``) do not count. The pedestrian crosses when the smallest margin
over all vehicles, plus decision noise ``N(0, noise_sd)``, exceeds their personal critical
gap (drawn per pedestrian from ``N(critical_gap_mean, critical_gap_sd)``, at least
``min_critical_gap``). A vehicle that is near and fast has a short time to arrival, hence a
small or negative margin, hence makes stopping more likely.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .world import RoadLayout, Traffic


@dataclass(frozen=True)
class GapAcceptance:
    """Parameters of the behaviour rule (seconds)."""

    critical_gap_mean: float = 1.5
    critical_gap_sd: float = 0.6
    min_critical_gap: float = 0.3
    noise_sd: float = 0.5

    def draw_critical_gap(self, rng: np.random.Generator) -> float:
        """A pedestrian's personal critical gap."""
        return max(self.min_critical_gap, float(rng.normal(self.critical_gap_mean,
                                                           self.critical_gap_sd)))

    def accept_probability(self, margin: float, critical_gap: float | None = None) -> float:
        """P(cross | margin) for a given personal critical gap, or averaged over the
        population's critical gaps when ``critical_gap`` is None (normal approximation that
        ignores the lower clip)."""
        if critical_gap is None:
            sd = math.hypot(self.noise_sd, self.critical_gap_sd)
            z = (margin - self.critical_gap_mean) / sd
        else:
            z = (margin - critical_gap) / self.noise_sd
        return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))

    def decide(self, margin: float, critical_gap: float, rng: np.random.Generator) -> bool:
        """True to cross, False to stop."""
        return margin + float(rng.normal(0.0, self.noise_sd)) > critical_gap


def vehicle_margins(traffic: Traffic, layout: RoadLayout, t_now: float, t_kerb: float,
                    walk_speed: float, horizon: float = 30.0) -> dict[int, float]:
    """Safety margin (s) against each vehicle (index into ``traffic.vehicles``) approaching
    at ``t_now`` if the pedestrian reaches the kerb (y = 0) at ``t_kerb`` and crosses at
    ``walk_speed``. Only vehicles arriving within ``horizon`` seconds count; vehicles gone
    before the pedestrian enters their lane are left out."""
    if walk_speed <= 0:
        raise ValueError(f"walk_speed must be positive, got {walk_speed}")
    out: dict[int, float] = {}
    for i, v in enumerate(traffic.vehicles):
        if v.arrival + v.length / v.speed <= t_now or v.arrival - t_now > horizon:
            continue  # already past the crossing, or too far to matter
        y_in, y_out = layout.lane_span(v.lane)
        t_enter = t_kerb + y_in / walk_speed
        t_leave = t_kerb + y_out / walk_speed
        v_in, v_gone = v.occupancy(layout)
        if v_gone <= t_enter:
            continue  # gone before the pedestrian steps into its lane
        out[i] = v_in - t_leave
    return out


def crossing_margin(traffic: Traffic, layout: RoadLayout, t_now: float, t_kerb: float,
                    walk_speed: float, horizon: float = 30.0) -> float:
    """Smallest safety margin (s) over the vehicles of :func:`vehicle_margins` (inf when
    none counts)."""
    margins = vehicle_margins(traffic, layout, t_now, t_kerb, walk_speed, horizon)
    return min(margins.values(), default=math.inf)
