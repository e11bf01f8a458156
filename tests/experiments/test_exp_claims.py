"""The paper's claims are checked on a grid's means, with the spread behind each verdict."""
import pandas as pd

from deploy.experiments.report import claims_section, paper_claims

COLS = ("time_task_allocation", "time_movement", "distortion")


def grid(rows, std=0.0, n=5):
    """rows: (shape, workers, allocation s, movement s, distortion m) means."""
    out = []
    for shape, w, *means in rows:
        row = {"shape": shape, "workers": w, "mission": f"{shape}-{w}"}
        for col, m in zip(COLS, means):
            row.update({f"{col}_mean": m, f"{col}_std": std, f"{col}_n": n})
        out.append(row)
    return pd.DataFrame(out)


PAPER_LIKE = [("clover", 50, 4.0, 1100, 5.0), ("clover", 100, 5.0, 1400, 9.0),
              ("dumbbell", 50, 4.1, 1300, 12.0), ("dumbbell", 100, 5.2, 1500, 10.0),
              ("circle", 50, 4.2, 1000, 3.0), ("circle", 100, 5.1, 1050, 6.0)]


def verdicts(g):
    return {claim: (holds, clear) for claim, holds, clear, _ in paper_claims(g)}


def test_every_claim_holds_clearly_on_a_grid_shaped_like_the_papers():
    v = verdicts(grid(PAPER_LIKE, std=0.1))
    assert set(v.values()) == {(True, True)}, v


def test_the_same_means_with_a_wide_spread_hold_but_not_clearly():
    v = verdicts(grid(PAPER_LIKE, std=200.0))
    assert all(holds is True and clear is False for holds, clear in v.values()), v
    assert "holds, within the spread" in "\n".join(claims_section(grid(PAPER_LIKE, std=200.0)))


def test_single_runs_decide_without_a_spread_and_reversals_do_not_hold():
    rows = [list(r) for r in PAPER_LIKE]
    rows[1][4] = 4.0   # clover distortion falls from 50 to 100 workers
    rows[4][3] = 2000  # the circle moves the slowest at 50 workers
    g = grid([tuple(r) for r in rows], std=float("nan"), n=1)
    v = verdicts(g)
    assert v["Clover distortion grows with N"] == (False, None)
    assert v["The circle has the shortest movement"] == (False, None)
    assert v["Circle distortion grows with N"] == (True, None)
    assert "(one run per configuration)" in "\n".join(claims_section(g))


def test_a_shape_with_one_size_leaves_the_trend_undecided():
    v = verdicts(grid([r for r in PAPER_LIKE if r[:2] != ("dumbbell", 100)], std=0.1))
    assert v["Dumbbell distortion falls with N"] == (None, None)
    assert v["Dumbbell distortion is the highest"] == (True, True)
    assert v["Task allocation time grows with N"][0] is None


def test_equal_means_are_no_trend_even_without_spread():
    """Allocation takes 3 steps at every N: 0.3 s, summed as 0.30000000000000004 in some runs;
    with no spread at all that must not read as "grows, beyond the spread"."""
    rows = [(sh, w, 0.3 if w == 50 else 0.1 + 0.2, mv, d) for sh, w, _a, mv, d in PAPER_LIKE]
    assert rows[1][2] != 0.3  # the float noise the check must see through
    v = verdicts(grid(rows, std=0.0))
    assert v["Task allocation time grows with N"] == (False, False)
    tie = [r for r in PAPER_LIKE if r[1] == 50]
    tie = [(sh, w, a, 1000.0, d) for sh, w, a, _mv, d in tie]  # every shape moves 1000 s
    assert verdicts(grid(tie, std=0.0))["The circle has the shortest movement"] == (False, False)
