"""world.world.slowest_first: the tick order of the lockstep world (timing only)."""
from world.world import slowest_first


def test_slowest_host_first_config_order_among_equals_and_untimed():
    hosts = ["h0", "h1", "h2", "h3"]
    assert slowest_first(hosts, {}) == hosts
    assert slowest_first(hosts, {"h0": 0.003, "h1": 0.003, "h2": 0.002, "h3": 0.009}) == \
        ["h3", "h0", "h1", "h2"]
    assert slowest_first(hosts, {"h2": 0.004}) == ["h2", "h0", "h1", "h3"]
