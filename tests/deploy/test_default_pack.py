"""The default pack size: one process per robot for small swarms, a few packed hosts for big ones."""
from deploy.supervisor import HOSTS_PER_CORE, PROCESSES_PER_CORE, default_pack


def test_small_swarms_get_one_process_per_robot():
    assert default_pack(54, cores=2) == 1
    assert default_pack(PROCESSES_PER_CORE * 2, cores=2) == 1


def test_big_swarms_get_a_few_hosts_per_core():
    for robots, cores in ((1032, 2), (316, 2), (5000, 8), (PROCESSES_PER_CORE * 4 + 1, 4)):
        for clock, per_core in HOSTS_PER_CORE.items():
            pack = default_pack(robots, cores=cores, clock=clock)
            hosts = -(-robots // pack)
            assert pack > 1 and hosts <= per_core * cores, (robots, cores, pack)
            assert -(-robots // (pack - 1)) > per_core * cores  # the smallest such pack
    assert default_pack(1032, cores=2) == 516  # lockstep: one host per core
    assert default_pack(1032, cores=2, clock="realtime") == 258  # real time: two per core


def test_unknown_clock_is_named():
    import pytest

    with pytest.raises(ValueError, match="clock: 'wallclock'; accepted: lockstep, realtime"):
        default_pack(1032, cores=2, clock="wallclock")
