"""World model of an unsignalised two-lane crossing: road layout and vehicle traffic.

World frame (metres): ``x`` runs along the road, ``y`` across it (the near sidewalk, where
pedestrians start, is ``y < 0``; the road is ``0 <= y <= 2 * lane_width``), ``z`` is up.
The near lane (``0 <= y <= lane_width``) carries traffic towards ``+x``, the far lane
towards ``-x``. Pedestrians cross along ``+y`` at ``x = crossing_x``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RoadLayout:
    """Geometry of the simulated crossing (metres)."""

    lane_width: float = 3.5
    sidewalk_width: float = 6.0
    crossing_x: float = 20.0
    road_length: float = 200.0  # drawn from x = crossing_x - road_length / 2 to + road_length / 2

    @property
    def road_width(self) -> float:
        return 2.0 * self.lane_width

    def lane_centre(self, lane: int) -> float:
        """y of the centre of lane 0 (near, towards +x) or 1 (far, towards -x)."""
        if lane not in (0, 1):
            raise ValueError(f"lane must be 0 or 1, got {lane!r}")
        return (lane + 0.5) * self.lane_width

    @staticmethod
    def lane_direction(lane: int) -> float:
        """+1 for the near lane (travelling towards +x), -1 for the far lane."""
        return 1.0 if lane == 0 else -1.0

    def lane_span(self, lane: int) -> tuple[float, float]:
        """(y_enter, y_leave) of a lane for a pedestrian crossing along +y."""
        return lane * self.lane_width, (lane + 1) * self.lane_width


@dataclass(frozen=True)
class Vehicle:
    """A vehicle at constant speed; ``arrival`` is when its centre passes ``crossing_x``."""

    lane: int
    speed: float  # m/s, > 0
    arrival: float  # s, scene time
    length: float = 4.5
    width: float = 1.8
    height: float = 1.5
    texture_seed: int = 0

    def x(self, t: np.ndarray | float, layout: RoadLayout) -> np.ndarray:
        """Centre position along the road at scene time(s) ``t``."""
        direction = RoadLayout.lane_direction(self.lane)
        return layout.crossing_x + direction * self.speed * (np.asarray(t, float) - self.arrival)

    def occupancy(self, layout: RoadLayout, margin: float = 0.5) -> tuple[float, float]:
        """Time interval during which the vehicle body (plus ``margin`` metres) covers the
        crossing line."""
        half = self.length / 2.0 + margin
        return self.arrival - half / self.speed, self.arrival + half / self.speed


@dataclass(frozen=True)
class TrafficConfig:
    """Distribution of the traffic in each lane (a Poisson stream of arrivals)."""

    speed_range: tuple[float, float] = (6.0, 15.0)  # m/s (about 22-54 km/h)
    mean_headway_range: tuple[float, float] = (4.0, 18.0)  # s, drawn per lane and scene
    min_headway: float = 1.2  # s
    vehicle_length_range: tuple[float, float] = (3.8, 5.2)
    vehicle_width_range: tuple[float, float] = (1.6, 1.95)
    vehicle_height_range: tuple[float, float] = (1.35, 1.9)


@dataclass
class Traffic:
    """All vehicles of a scene."""

    vehicles: list[Vehicle] = field(default_factory=list)

    def approaching(self, lane: int, t: float) -> list[Vehicle]:
        """Vehicles of ``lane`` whose rear has not yet passed the crossing line at ``t``."""
        return [v for v in self.vehicles if v.lane == lane and v.arrival + v.length / v.speed > t]


def sample_traffic(rng: np.random.Generator, t_start: float, t_end: float,
                   config: TrafficConfig = TrafficConfig()) -> Traffic:
    """Draw the vehicles whose crossing-line arrival falls in ``[t_start, t_end]``, per lane."""
    if t_end <= t_start:
        raise ValueError(f"t_end ({t_end}) must be after t_start ({t_start})")
    vehicles: list[Vehicle] = []
    for lane in (0, 1):
        mean_headway = rng.uniform(*config.mean_headway_range)
        t = t_start - rng.exponential(mean_headway)
        while True:
            t += config.min_headway + rng.exponential(max(mean_headway - config.min_headway, 0.1))
            if t > t_end:
                break
            vehicles.append(Vehicle(
                lane=lane,
                speed=float(rng.uniform(*config.speed_range)),
                arrival=float(t),
                length=float(rng.uniform(*config.vehicle_length_range)),
                width=float(rng.uniform(*config.vehicle_width_range)),
                height=float(rng.uniform(*config.vehicle_height_range)),
                texture_seed=int(rng.integers(0, 2**31 - 1)),
            ))
    vehicles.sort(key=lambda v: v.arrival)
    return Traffic(vehicles)
