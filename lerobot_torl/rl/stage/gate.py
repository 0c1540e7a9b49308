"""The route gate in front of the refiners (paper App. A.3, docs/online.md), pure Python.

A predicted route is accepted only when its confidence exceeds the threshold AND the same mapped route
was predicted (confidently) for ``consecutive`` chunks in a row; otherwise the previous stable route is
kept, which is the base route until something has been accepted. Labels outside the contact windows map
to the base route.
[decision] "Predicted for two consecutive chunks" counts only predictions above the threshold, so one
confident chunk next to an unconfident one never switches the route.
[decision] "Or fall back to base": when the confidence stays at or below the threshold for ``consecutive``
chunks in a row, the stable route becomes base (docs/online.md). One unsure chunk keeps the previous
route; an estimator that stays unsure never leaves a refiner in control of a phase it cannot name.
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
    _unsure: int = field(default=0, repr=False)  # chunks in a row at or below the threshold

    def __post_init__(self) -> None:
        if self.consecutive < 1:
            raise ValueError(f"consecutive must be >= 1, got {self.consecutive}")

    def reset(self) -> None:
        self.stable_route = BASE_ROUTE
        self._candidate, self._streak, self._unsure = None, 0, 0

    def update(self, label: str, confidence: float) -> str:
        """Feed one chunk's prediction; returns the route to execute this chunk with."""
        if label not in self.route_map:
            raise KeyError(f"stage label {label!r} has no route; known labels: {sorted(self.route_map)}")
        route = self.route_map[label]
        if confidence > self.threshold:
            self._unsure = 0
            self._streak = self._streak + 1 if route == self._candidate else 1
            self._candidate = route
            if self._streak >= self.consecutive:
                self.stable_route = route
        else:
            self._candidate, self._streak = None, 0
            self._unsure += 1
            if self._unsure >= self.consecutive:
                self.stable_route = BASE_ROUTE
        return self.stable_route
