"""SwarmTable.age: an entry goes exactly when it has not been heard for more than max_age
steps, also with the scan skipped between the steps where something can expire."""
from runtime.swarm import SwarmTable


def test_entries_expire_exactly_after_max_age_steps():
    t = SwarmTable(max_age=10)
    a = frozenset({1})
    t.heard(7, a, 5)
    t.age(5)
    t.heard(8, a, 9)
    for step in range(6, 16):
        t.age(step)
        assert t.swarms_of(7) == a, step          # heard at 5: kept up to step 15
    t.age(16)
    assert t.swarms_of(7) == frozenset() and t.swarms_of(8) == a
    assert t.members(1) == {8}
    t.heard(9, a, 12)                             # an older step heard after the scan
    t.age(22)
    assert t.swarms_of(9) == a
    t.age(23)
    assert t.swarms_of(9) == frozenset() and t.swarms_of(8) == frozenset()
    t.heard(8, a, 30)                             # an empty table starts over
    t.age(40)
    assert t.swarms_of(8) == a
    t.age(41)
    assert t.swarms_of(8) == frozenset()
