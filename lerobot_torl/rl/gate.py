"""The route gate in front of the refiners (method §4), pure Python.

A predicted route is accepted only when its confidence exceeds the threshold AND the same mapped route
was predicted (confidently) for ``consecutive`` chunks in a row; otherwise the previous stable route is
kept, which is the base route until something has been accepted. Labels outside the contact windows map
to the base route.
[decision] "Predicted for two consecutive chunks" counts only predictions above the threshold, so one
confident chunk next to an unconfident one never switches the route.
"""

from __future__ import annotations

from dataclasses import dataclass, field

BASE_ROUTE = "base"


def default_route_map(stage_labels: tuple[str, ...], refined: tuple[str, ...]) -> dict[str, str]:
    """Stage label -> route: a refined stage routes to its own refiner, everything else to base."""
    return {label: (label if label in refined else BASE_ROUTE) for label in stage_labels}


@dataclass
class RouteGate:
    route_map: dict[str, str]
    threshold: float = 0.9
    consecutive: int = 2
    stable_route: str = BASE_ROUTE
    _candidate: str | None = field(default=None, repr=False)
    _streak: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        if self.consecutive < 1:
            raise ValueError(f"consecutive must be >= 1, got {self.consecutive}")

    def reset(self) -> None:
        self.stable_route = BASE_ROUTE
        self._candidate, self._streak = None, 0

    def update(self, label: str, confidence: float) -> str:
        """Feed one chunk's prediction; returns the route to execute this chunk with."""
        if label not in self.route_map:
            raise KeyError(f"stage label {label!r} has no route; known labels: {sorted(self.route_map)}")
        route = self.route_map[label]
        if confidence > self.threshold:
            self._streak = self._streak + 1 if route == self._candidate else 1
            self._candidate = route
            if self._streak >= self.consecutive:
                self.stable_route = route
        else:
            self._candidate, self._streak = None, 0
        return self.stable_route
