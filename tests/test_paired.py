"""Paired comparison of rows on shared test episodes (``stats.paired_differences``) and the power plan
(``eval.power``), on hand-made outcomes whose answers are worked out in the comments."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from rclip_policy.eval.power import (
    VarianceComponents,
    episodes_needed,
    pair_components,
    power_markdown,
    power_rows,
    row_components,
    seeds_needed,
    write_power_tables,
    z_factor,
)
from rclip_policy.eval.records import RunRecord, config_hash, run_id
from rclip_policy.eval.stats import (
    bonferroni,
    difference_of_means,
    paired_difference,
    paired_differences,
    paired_episode_differences,
    paired_ratio,
    stratified_bootstrap_ci,
)
from rclip_policy.eval.tables import build_tables, episode_cells, pair_order

TEST_SEEDS = list(range(1_000_000, 1_000_010))


def cell(*seed_outcomes: list[int], test_seeds: list[int] = TEST_SEEDS) -> dict[int, dict[int, float]]:
    """Training seed i -> test seed -> outcome, from one outcome list per training seed."""
    return {i: dict(zip(test_seeds, map(float, o))) for i, o in enumerate(seed_outcomes)}


def record(encoder: str, task: str, seed: int, outcomes: list[bool], test_seeds: list[int] | None) -> RunRecord:
    cfg = {"encoder": encoder, "details": {} if test_seeds is None else {"test_seeds": test_seeds}}
    return RunRecord(encoder=encoder, task=task, seed=seed, config=cfg, commit="abc", versions={},
                     outcomes=outcomes, run_id=run_id(encoder, task, seed, config_hash(cfg)))


def test_identical_rows_differ_by_exactly_zero() -> None:
    rows = {"a": {"t": cell([1, 0, 1, 1, 0, 0, 1, 0, 1, 1], [0, 0, 1, 1, 1, 0, 0, 0, 1, 1])}}
    rows["b"] = rows["a"]
    (p,) = paired_differences(rows, n_resamples=999)
    assert (p.diff, p.ci, p.family_ci) == (0.0, (0.0, 0.0), (0.0, 0.0))
    assert (p.units, p.unmatched, p.common_tasks) == (10, 0, 1) and not p.separated


def test_known_episodes_give_the_known_difference() -> None:
    """Task t1: both succeed on episodes 0-4, only A on 5-6, neither on 7-9 -> per-task difference 2/10; task t2:
    the rows agree -> 0. Aggregate (mean over tasks) 0.1. Bootstrap: t2's differences are all 0; t1's mean is
    Binomial(10, 0.2) / 10, whose 2.5% quantile is 0 (P(0) = 0.107) and 97.5% quantile 5/10 (P(<= 4) = 0.967,
    P(<= 5) = 0.994), halved by the mean over two tasks -> CI [0, 0.25]."""
    a1, b1 = [1] * 7 + [0] * 3, [1] * 5 + [0] * 5
    same = [0, 1, 1, 0, 0, 1, 0, 0, 1, 0]
    a = {"t1": cell(a1, a1), "t2": cell(same, same)}
    b = {"t1": cell(b1, b1, b1), "t2": cell(same, same, same)}  # three seeds: averaged within each episode
    diff, ci = paired_difference(a, b, n_resamples=9999)
    assert diff == pytest.approx(0.1) and ci == pytest.approx((0.0, 0.25))
    back, back_ci = paired_difference(b, a, n_resamples=9999)
    assert back == pytest.approx(-0.1) and back_ci == pytest.approx((-0.25, 0.0))
    diffs, unmatched = paired_episode_differences(a, b)
    assert list(diffs) == ["t1", "t2"] and unmatched == 0
    np.testing.assert_array_equal(diffs["t1"], [0, 0, 0, 0, 0, 1, 1, 0, 0, 0])


def test_pairing_narrows_against_the_unpaired_table() -> None:
    """One task, 4 test episodes, 2 seeds a row. Seed-averaged per episode: A [1, .5, 1, .5], B [.5, 0, .5, 0]:
    the difference is 0.5 on every episode, so the paired CI is the point. The unpaired table resamples runs:
    A's per-seed rates {1, .5}, B's {.5, 0}; the difference of resampled means is 0 or 1 with p 1/16 each
    (> 2.5%), so its 95% CI is [0, 1]."""
    a = {"t": cell([1, 1, 1, 1], [1, 0, 1, 0], test_seeds=[0, 1, 2, 3])}
    b = {"t": cell([1, 0, 1, 0], [0, 0, 0, 0], test_seeds=[0, 1, 2, 3])}
    diff, ci = paired_difference(a, b, n_resamples=9999)
    assert (diff, ci) == (0.5, (0.5, 0.5))
    unpaired = difference_of_means({"t": [1.0, 0.5]}, {"t": [0.5, 0.0]}, n_resamples=9999)
    assert unpaired == (0.5, (0.0, 1.0))


def test_pairing_removes_the_shared_episode_difficulty() -> None:
    """20 test episodes, both seeds alike: A succeeds on episodes 0-9, B on 0-7 (the same easy ones). Paired:
    2 differences of 1 in 20, mean ~ Binomial(20, .1) / 20 -> CI [0, 5/20] (P(0) = .12, P(<= 4) = .957,
    P(<= 5) = .989). Resampling each row's episodes independently keeps the difficulty in: sd of the difference
    sqrt(.25 / 20 + .24 / 20) = .157, a 95% width near .6. The unpaired table's run bootstrap treats the
    episodes as fixed: both seeds score the same, so it collapses to the point 0.1."""
    ea, eb = [1] * 10 + [0] * 10, [1] * 8 + [0] * 12
    seeds = list(range(20))
    a, b = {"t": cell(ea, ea, test_seeds=seeds)}, {"t": cell(eb, eb, test_seeds=seeds)}
    diff, ci = paired_difference(a, b, n_resamples=9999)
    assert diff == pytest.approx(0.1) and ci == pytest.approx((0.0, 0.25))
    lo, hi = stratified_bootstrap_ci([np.array(ea, float), np.array(eb, float)],
                                     lambda s, axis: s[0].mean(axis=axis) - s[1].mean(axis=axis), n_resamples=9999)
    assert hi - lo > 2 * (ci[1] - ci[0])
    point, (ulo, uhi) = difference_of_means({"t": [0.5, 0.5]}, {"t": [0.4, 0.4]})
    assert point == ulo == uhi == pytest.approx(0.1)


def test_retained_fraction_of_identical_rows_is_exactly_one() -> None:
    same = {"t": cell([1, 0, 1, 1, 0, 0, 1, 0, 1, 1], [0, 0, 1, 1, 1, 0, 0, 0, 1, 1])}
    assert paired_ratio(same, same, n_resamples=999) == (1.0, (1.0, 1.0))


def test_known_episodes_give_the_known_retained_fraction() -> None:
    """B (canonical) succeeds on all 10 episodes of t1, A (shifted) on 7 of them: the ratio is 0.7 and a resample
    of the episodes gives Binomial(10, .7) / 10 over 1. Its 2.5% quantile is 4/10 (P(<= 3) = .011, P(<= 4) =
    .047) and its 97.5% quantile 10/10 (P(<= 9) = .972). Task t2 adds the same episodes to both rows, so the ratio
    over both tasks is (0.7 + 0.5) / (1 + 0.5) = 0.8."""
    a1, b1 = [1] * 7 + [0] * 3, [1] * 10
    ratio, ci = paired_ratio({"t1": cell(a1)}, {"t1": cell(b1, b1)}, n_resamples=9999)
    assert ratio == pytest.approx(0.7) and ci == pytest.approx((0.4, 1.0))
    same = [1, 0] * 5
    ratio, _ = paired_ratio({"t1": cell(a1), "t2": cell(same)}, {"t1": cell(b1), "t2": cell(same)}, n_resamples=999)
    assert ratio == pytest.approx(0.8)


def test_retained_fraction_without_canonical_successes_is_undefined() -> None:
    """No canonical success: nothing to retain. One success in 10: (9/10)^10 = 35% of the resamples have none,
    far over the 1% that an interval may leave out, so the point stands and the interval is open."""
    shifted = {"t": cell([1] + [0] * 9)}
    ratio, ci = paired_ratio(shifted, {"t": cell([0] * 10)}, n_resamples=999)
    assert math.isnan(ratio) and all(math.isnan(x) for x in ci)
    ratio, ci = paired_ratio(shifted, {"t": cell([1] + [0] * 9)}, n_resamples=999)
    assert ratio == 1.0 and all(math.isnan(x) for x in ci)
    with pytest.raises(ValueError, match="both rows ran"):
        paired_ratio(shifted, {"u": cell([1] * 10)})


def test_pairs_without_common_units_are_reported() -> None:
    a = {"t": cell([1] * 10, [0] * 10)}
    b = {"t": cell([0] * 8, test_seeds=TEST_SEEDS[:8])}  # 2 of a's test seeds have no partner
    c = {"u": cell([1] * 10)}  # another task: nothing in common with a or b
    pairs = paired_differences({"a": a, "b": b, "c": c}, n_resamples=999)
    assert [(p.a, p.b, p.units, p.unmatched) for p in pairs] == [("a", "b", 8, 2), ("a", "c", 0, 20),
                                                                  ("b", "c", 0, 18)]
    assert pairs[0].diff == pytest.approx(0.5)
    assert all(math.isnan(p.diff) and not p.separated and not p.separated_family for p in pairs[1:])
    assert pairs[0].family_confidence == bonferroni(0.95, 1)  # the family: the one pair with units
    with pytest.raises(ValueError, match="test_seeds"):
        paired_difference(a, c)


def test_episode_cells_from_records() -> None:
    recs = [record("clip", "t", s, [True, False], [7, 9]) for s in (0, 1)]
    recs.append(record("alpha", "t", 0, [True, True], None))  # an older record: no test seeds, no unit
    cells = episode_cells(recs)
    assert cells == {"clip": {"t": {0: {7: 1.0, 9: 0.0}, 1: {7: 1.0, 9: 0.0}}}, "alpha": {"t": {}}}
    with pytest.raises(ValueError, match="must name each of its 2 outcomes once"):
        episode_cells([record("clip", "t", 0, [True, False], [7])])
    with pytest.raises(ValueError, match="must name each"):
        episode_cells([record("clip", "t", 0, [True, False], [7, 7])])


def test_build_tables_puts_the_paired_columns_next_to_the_unpaired(tmp_path) -> None:
    """alpha succeeds on episodes 0-5 of 10 with both seeds, clip on 0-3 (shared difficulty): +20 pp either way;
    the unpaired run bootstrap is the point (every seed scores the same), the paired CI is not. proprio has no
    test seeds: listed, not paired."""
    tasks = ("open_microwave", "slide_cabinet")
    recs = [record("alpha", t, s, [i < 6 for i in range(10)], TEST_SEEDS) for t in tasks for s in (0, 1)]
    recs += [record("clip", t, s, [i < 4 for i in range(10)], TEST_SEEDS) for t in tasks for s in (0, 1)]
    recs += [record("proprio", t, s, [i < 2 for i in range(10)], None) for t in tasks for s in (0, 1)]
    recs += [record("expert", t, 0, [True] * 10, TEST_SEEDS) for t in tasks]
    paths = build_tables(recs, tmp_path, n_resamples=999)
    with paths["pairwise_csv"].open() as fh:
        rows = {(r["a"], r["b"]): r for r in csv.DictReader(fh)}
    ac = rows[("alpha", "clip")]
    assert (ac["diff_pp"], ac["ci_low_pp"], ac["ci_high_pp"]) == ("+20.0", "+20.0", "+20.0")
    assert (ac["paired_diff_pp"], ac["paired_units"], ac["paired_tasks"]) == ("+20.0", "20", "2")
    assert float(ac["paired_ci_low_pp"]) < 20.0 < float(ac["paired_ci_high_pp"])
    ap = rows[("alpha", "proprio")]
    assert (ap["paired_units"], ap["paired_diff_pp"], ap["paired_separated"]) == ("0", "", "")
    md = paths["pairwise_md"].read_text()
    assert "paired Bonferroni CI, 1 pairs" in md and "not paired: alpha - proprio, clip - proprio" in md
    assert "| alpha | proprio (floor) | 2 | +40.0 |" in md and "| 0 | – | – | – | – | – |" in md
    assert pair_order(recs) == ["alpha", "clip", "proprio"]
    # the plain statement names the pairs whose Bonferroni CI excludes 0, winner first, per kind of interval; with
    # 2 seeds per row the unpaired (seed) bootstrap is a point here, so it judges no pair by it
    paired_hit = "alpha > clip" if float(ac["paired_bonferroni_ci_low_pp"]) > 0 else "none"
    assert ac["min_seeds"] == "2" and ac["separated_bonferroni"] == "yes"
    assert ("Separated family-wise (3 pairs, Bonferroni): unpaired over training seeds: not judged (fewer than 5 "
            "training seeds per row and task, too few for a bootstrap over seeds); paired over test episodes: "
            f"{paired_hit} (2 pair(s) not judged: fewer than 10 paired test episodes on a task, too few for a "
            "bootstrap over them).") in md  # proprio has no test seeds: nothing paired to judge
    assert (ac["min_paired_episodes"], ap["min_paired_episodes"]) == ("10", "0")


def test_the_statement_judges_paired_intervals_from_ten_shared_episodes_on(tmp_path) -> None:
    """3 of 10 episodes against none on one task: with 2 episodes on each of 5 tasks (as in a small planning
    table) the paired bootstrap is not trusted (a sign-flip test gives p = 1/8); with 10 episodes a task it is."""
    tasks = ("open_microwave", "open_left_door", "slide_cabinet", "switch_on_light", "turn_on_stove")
    few = [record("oracle", t, 0, [t == "slide_cabinet", t in ("slide_cabinet", "turn_on_stove")][::-1],
                  TEST_SEEDS[:2]) for t in tasks]
    few += [record("clip", t, 0, [False, False], TEST_SEEDS[:2]) for t in tasks]
    md = build_tables(few, tmp_path / "few", n_resamples=999)["pairwise_md"].read_text()
    assert "paired over test episodes: not judged (fewer than 10 paired test episodes on a task" in md
    many = [record("oracle", t, 0, [i < 6 for i in range(10)], TEST_SEEDS) for t in tasks]
    many += [record("clip", t, 0, [False] * 10, TEST_SEEDS) for t in tasks]
    md = build_tables(many, tmp_path / "many", n_resamples=999)["pairwise_md"].read_text()
    assert "paired over test episodes: oracle reward (ceiling) > clip." in md


def test_the_statement_judges_seed_intervals_from_five_seeds_on(tmp_path) -> None:
    """Five seeds per row and task: the unpaired pairs are judged; a row with four seeds on a task is not."""
    tasks = ("open_microwave", "slide_cabinet")
    recs = [record("alpha", t, s, [i < 6 + s % 2 for i in range(10)], TEST_SEEDS) for t in tasks for s in range(5)]
    recs += [record("clip", t, s, [i < 2 + s % 2 for i in range(10)], TEST_SEEDS) for t in tasks for s in range(5)]
    recs += [record("proprio", t, s, [i < 1 for i in range(10)], TEST_SEEDS) for t in tasks for s in range(4)]
    md = build_tables(recs, tmp_path, n_resamples=999)["pairwise_md"].read_text()
    assert ("unpaired over training seeds: alpha > clip (2 pair(s) not judged: fewer than 5 training seeds per "
            "row and task, too few for a bootstrap over seeds); paired over test episodes:") in md


def test_row_components_by_hand() -> None:
    # seeds alike on average (rates .5, .5): MS_seed 0; residuals Y - column means = +-.5 on 4 cells: sum 1 over
    # (2 - 1) (4 - 1) = 3 degrees of freedom -> 1/3; seed component max(0, (0 - 1/3) / 4) = 0
    assert row_components(np.array([[1, 1, 0, 0], [1, 0, 1, 0]])) == pytest.approx((0.0, 1 / 3))
    # one seed always, one never: MS_seed = 4 * var([1, 0], ddof=1) = 2, no residual -> seed (2 - 0) / 4 = 0.5
    assert row_components(np.array([[1, 1, 1, 1], [0, 0, 0, 0]])) == pytest.approx((0.5, 0.0))
    assert all(math.isnan(x) for x in row_components(np.array([[1, 0, 1]])))  # one seed: not estimable


def test_pair_components_by_hand() -> None:
    # A: seed 0 [1, 1, 0, 0], seed 1 [1, 0, 1, 0] -> (seed, residual) (0, 1/3), episode means [1, .5, .5, 0];
    # B: [1, 1, 0, 0] twice -> (0, 0), means [1, 1, 0, 0]. d = [0, -.5, .5, 0]: var (ddof 1) = .5 / 3 = 1/6;
    # episode component 1/6 - (1/3) / 2 - 0 = 0
    ca = cell([1, 1, 0, 0], [1, 0, 1, 0], test_seeds=[0, 1, 2, 3])
    cb = cell([1, 1, 0, 0], [1, 1, 0, 0], test_seeds=[0, 1, 2, 3])
    comps, var_d, design = pair_components(ca, cb)
    assert (comps.seed_a, comps.seed_b, comps.residual_b) == (0.0, 0.0, 0.0)
    assert comps.residual_a == pytest.approx(1 / 3) and comps.episode == pytest.approx(0.0, abs=1e-12)
    assert var_d == pytest.approx(1 / 6) and design == (2, 2, 4)
    # A [1, 1, 0, 0] twice -> (0, 0), means [1, 1, 0, 0]; B seed 0 [1, 0, 1, 0], seed 1 [1, 0, 0, 1] -> residuals
    # +-.5 on 4 cells: (0, 1/3), means [1, 0, .5, .5]. d = [0, 1, -.5, -.5]: var 1.5 / 3 = .5; episode
    # component .5 - 0 / 2 - (1/3) / 2 = 1/3
    comps2, var_d2, _ = pair_components(cb, cell([1, 0, 1, 0], [1, 0, 0, 1], test_seeds=[0, 1, 2, 3]))
    assert (var_d2, comps2.residual_b) == (pytest.approx(0.5), pytest.approx(1 / 3))
    assert comps2.episode == pytest.approx(1 / 3)


def test_z_factor_by_hand() -> None:
    # one pair, 5% two-sided, 80% power: (1.95996 + 0.84162)^2 = 7.849; 10 pairs: (2.80703 + 0.84162)^2 = 13.312
    assert z_factor(0.05, 0.8, 1) == pytest.approx(7.849, abs=1e-3)
    assert z_factor(0.05, 0.8, 10) == pytest.approx(13.312, abs=1e-3)


def test_episodes_and_seeds_needed_by_hand() -> None:
    """seed 0.01 + 0.01, episode 0.04, residual 0.02 + 0.02; diff 0.1 on 4 tasks, k = 8: budget
    B = 4 * 0.01 / 8 = 0.005. 5 seeds: (0.04 + 0.04 / 5) / (0.005 - 0.02 / 5) = 0.048 / 0.001 = 48 episodes;
    10 seeds: 0.044 / 0.003 = 14.7 -> 15; 4 seeds: 0.02 / 4 = B leaves nothing -> none. Fewest seeds:
    floor(0.02 / 0.005) + 1 = 5."""
    c = VarianceComponents(seed_a=0.01, seed_b=0.01, episode=0.04, residual_a=0.02, residual_b=0.02)
    assert episodes_needed(0.1, c, 4, 5, 8.0) == 48
    assert episodes_needed(0.1, c, 4, 10, 8.0) == 15
    assert episodes_needed(0.1, c, 4, 4, 8.0) is None
    assert seeds_needed(0.1, c, 4, 8.0) == 5
    # at the plan the aggregate variance V = V_t / T meets the requirement, one episode fewer does not
    assert c.variance(10, 10, 15) / 4 <= 0.1 ** 2 / 8 < c.variance(10, 10, 14) / 4
    assert episodes_needed(0.0, c, 4, 10, 8.0) is None and seeds_needed(0.0, c, 4, 8.0) is None


def test_power_rows_by_hand() -> None:
    """One task, 2 seeds a row: A succeeds on episodes 0-1 of 4 with both seeds, B never. d = [1, 1, 0, 0]:
    diff 0.5, var_j(d) = 1/3, all seed and residual components 0, episode 1/3. One pair: k = 7.849, so
    N = k (1/3) / (1 * 0.25) = 10.47 -> 11 with any number of seeds, and 1 seed is enough."""
    seeds = [0, 1, 2, 3]
    a = {"t": cell([1, 1, 0, 0], [1, 1, 0, 0], test_seeds=seeds)}
    b = {"t": cell([0, 0, 0, 0], [0, 0, 0, 0], test_seeds=seeds)}
    (row,) = power_rows({"a": a, "b": b}, seed_counts=(2, 10))
    assert (row.a, row.b, row.tasks, row.seeds, row.diff) == ("a", "b", 1, (2, 2, 4), 0.5)
    assert row.components.episode == pytest.approx(1 / 3) and row.components.seed_a == 0.0
    assert row.se_now == pytest.approx(math.sqrt(1 / 3 / 4))
    assert (row.episodes_now, row.plan, row.min_seeds) == (11, ((2, 11), (10, 11)), 1)
    rows = power_rows({"a": a, "b": b, "c": b}, seed_counts=(2,))  # b and c identical: never resolved
    assert [(r.a, r.b) for r in rows] == [("a", "b"), ("a", "c"), ("b", "c")]
    assert rows[0].episodes_now == 14  # 3 pairs: k = (2.3940 + 0.8416)^2 = 10.469 -> 10.469 (1/3) / 0.25 = 13.96
    assert (rows[2].diff, rows[2].episodes_now, rows[2].plan, rows[2].min_seeds) == (0.0, None, ((2, None),), None)
    md = power_markdown(rows)
    assert "| a | b | +50.0 | 2/2, 4 |" in md and "Bonferroni over 3 pairs" in md and "| never |" in md
    with pytest.raises(ValueError, match="strictly between"):
        power_rows({"a": a, "b": b}, power=1.0)


def test_write_power_tables(tmp_path) -> None:
    recs = [record("alpha", "t", s, [i < 6 for i in range(10)], TEST_SEEDS) for s in (0, 1)]
    recs += [record("clip", "t", s, [i < 4 for i in range(10)], TEST_SEEDS) for s in (0, 1)]
    path = write_power_tables(recs, tmp_path)["power_md"]
    assert "| alpha | clip | +20.0 | 2/2, 10 |" in path.read_text()
    with pytest.raises(ValueError, match="test_seeds"):
        write_power_tables([record("alpha", "t", 0, [True], None), record("clip", "t", 0, [False], None)], tmp_path)
