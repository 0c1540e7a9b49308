import pytest

from lerobot_torl.rl.stage.gate import BASE_ROUTE, RouteGate, default_route_map

LABELS = ("base", "cup_insert", "latch_lock", "egg_grasp", "egg_place", "transport")


def gate():
    return RouteGate(
        default_route_map(LABELS, ("cup_insert", "latch_lock", "egg_grasp", "egg_place")),
        threshold=0.9,
        consecutive=2,
    )


def run(g, seq):
    return [g.update(label, conf) for label, conf in seq]


def test_route_needs_two_consecutive_confident_chunks():
    g = gate()
    assert run(g, [("latch_lock", 0.95), ("latch_lock", 0.97), ("latch_lock", 0.99)]) == [
        "base",
        "latch_lock",
        "latch_lock",
    ]


def test_confidence_must_exceed_threshold_strictly():
    g = gate()
    assert run(g, [("latch_lock", 0.9), ("latch_lock", 0.9), ("latch_lock", 0.9)]) == ["base"] * 3


def test_isolated_noise_keeps_previous_stable_route():
    g = gate()
    seq = [
        ("latch_lock", 0.95),
        ("latch_lock", 0.95),
        ("egg_grasp", 0.99),
        ("latch_lock", 0.95),
        ("latch_lock", 0.2),
        ("egg_grasp", 0.95),
        ("egg_grasp", 0.96),
    ]
    assert run(g, seq) == [
        "base",
        "latch_lock",
        "latch_lock",
        "latch_lock",
        "latch_lock",
        "latch_lock",
        "egg_grasp",
    ]


def test_low_confidence_breaks_the_streak():
    g = gate()
    assert run(
        g, [("cup_insert", 0.95), ("cup_insert", 0.5), ("cup_insert", 0.95), ("cup_insert", 0.95)]
    ) == ["base", "base", "base", "cup_insert"]


def test_labels_outside_contact_windows_map_to_base_and_return_to_base():
    g = gate()
    seq = [("cup_insert", 0.99), ("cup_insert", 0.99), ("transport", 0.99), ("transport", 0.99)]
    assert run(g, seq) == ["base", "cup_insert", "cup_insert", BASE_ROUTE]


def test_reset_and_unknown_label():
    g = gate()
    run(g, [("egg_place", 0.99)] * 2)
    assert g.stable_route == "egg_place"
    g.reset()
    assert g.update("egg_place", 0.99) == "base"
    with pytest.raises(KeyError, match="no route"):
        g.update("nonsense", 0.99)


def test_confidence_that_stays_low_falls_back_to_base():
    g = gate()
    seq = [
        ("latch_lock", 0.95),
        ("latch_lock", 0.95),  # accepted
        ("latch_lock", 0.5),  # one unsure chunk: the refiner keeps the route
        ("latch_lock", 0.95),  # a confident one resets the count of unsure chunks
        ("latch_lock", 0.9),
        ("egg_grasp", 0.3),  # two unsure in a row (0.9 is not above it): base
        ("latch_lock", 0.2),
        ("latch_lock", 0.95),
        ("latch_lock", 0.96),
    ]  # re-acceptance needs two confident again
    assert run(g, seq) == [
        "base",
        "latch_lock",
        "latch_lock",
        "latch_lock",
        "latch_lock",
        "base",
        "base",
        "base",
        "latch_lock",
    ]
