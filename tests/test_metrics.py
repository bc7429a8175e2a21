"""Tests of probseg.metrics: the neighbourhood F-score and the label scores."""

import subprocess
import sys
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from probseg.metrics import (
    adjusted_rand_index,
    f_score,
    f_score_curve,
    frame_labels,
    label_ari,
    label_scores,
    match_boundaries,
    segment_label_accuracy,
    segment_majority_accuracy,
)

# --------------------------------------------------------------------------- references


def brute_force_tp(true, pred, margin):
    """Maximum matching size by exhaustive search (exponential; small cases only)."""
    true, pred = tuple(true), tuple(pred)

    @cache
    def best(i, used):
        if i == len(true):
            return 0
        out = best(i + 1, used)  # leave truth i unmatched
        for j, p in enumerate(pred):
            if not used >> j & 1 and abs(true[i] - p) <= margin:
                out = max(out, 1 + best(i + 1, used | 1 << j))
        return out

    return best(0, 0)


def assignment_tp(true, pred, margin):
    """Maximum matching size via scipy's assignment solver (an independent reference)."""
    if len(true) == 0 or len(pred) == 0:
        return 0
    compatible = np.abs(np.subtract.outer(np.asarray(true), np.asarray(pred))) <= margin
    rows, cols = linear_sum_assignment(-compatible.astype(float))
    return int(compatible[rows, cols].sum())


def nearest_prediction_greedy(true, pred, margin):
    """A naive matcher: each truth, in order, takes its nearest unmatched prediction."""
    free = list(pred)
    tp = 0
    for t in true:
        near = [p for p in free if abs(t - p) <= margin]
        if near:
            free.remove(min(near, key=lambda p: abs(t - p)))
            tp += 1
    return tp


def nearest_truth_greedy(true, pred, margin):
    """A naive matcher: each prediction, in order, takes its nearest unmatched truth."""
    free = list(true)
    tp = 0
    for p in pred:
        near = [t for t in free if abs(t - p) <= margin]
        if near:
            free.remove(min(near, key=lambda t: abs(t - p)))
            tp += 1
    return tp


boundary_sets = st.lists(st.integers(1, 40), max_size=7, unique=True).map(sorted)
margins = st.integers(0, 6)


# --------------------------------------------------------------------------- matching


@settings(max_examples=300, deadline=None)
@given(true=boundary_sets, pred=boundary_sets, margin=margins)
def test_matching_is_maximum(true, pred, margin):
    tp, fp, fn, pairs = match_boundaries(true, pred, margin, return_pairs=True)
    assert tp == brute_force_tp(true, pred, margin) == assignment_tp(true, pred, margin)
    assert fp == len(pred) - tp and fn == len(true) - tp
    assert pairs.shape == (tp, 2)
    # a valid one-to-one matching of compatible pairs
    assert len(set(pairs[:, 0])) == tp and len(set(pairs[:, 1])) == tp
    for i, j in pairs:
        assert abs(true[i] - pred[j]) <= margin


@settings(max_examples=150, deadline=None)
@given(
    data=st.lists(st.tuples(boundary_sets, boundary_sets), min_size=1, max_size=6),
    margin=margins,
)
def test_dataset_score_matches_brute_force(data, margin):
    true_list = [t for t, _ in data]
    pred_list = [p for _, p in data]
    s = f_score(true_list, pred_list, margin=margin)
    ref = np.array([brute_force_tp(t, p, margin) for t, p in data])
    np.testing.assert_array_equal(s.per_trajectory.tp, ref)
    np.testing.assert_array_equal(s.per_trajectory.fp, [len(p) for p in pred_list] - ref)
    np.testing.assert_array_equal(s.per_trajectory.fn, [len(t) for t in true_list] - ref)
    assert s.tp == ref.sum()
    assert s.fp == sum(len(p) for p in pred_list) - ref.sum()
    assert s.fn == sum(len(t) for t in true_list) - ref.sum()


@settings(max_examples=100, deadline=None)
@given(
    data=st.lists(st.tuples(boundary_sets, boundary_sets), min_size=1, max_size=5),
    dts=st.lists(st.sampled_from([0.01, 0.02, 0.05, 0.1]), min_size=5, max_size=5),
)
def test_per_trajectory_dt_matches_brute_force(data, dts):
    # one dt per trajectory: each trajectory gets its own margin in samples
    dts = dts[: len(data)]
    s = f_score([t for t, _ in data], [p for _, p in data], margin_s=0.1, dt=dts)
    expected_m = [int(np.floor(0.1 / d + 1e-9)) for d in dts]
    np.testing.assert_array_equal(s.per_trajectory.margin, expected_m)
    ref = [brute_force_tp(t, p, m) for (t, p), m in zip(data, expected_m, strict=True)]
    np.testing.assert_array_equal(s.per_trajectory.tp, ref)


@pytest.mark.parametrize(
    ("true", "pred", "margin", "naive"),
    [
        # truth 10 takes its nearest prediction 11 and leaves 14 nothing
        ([10, 14], [8, 11], 3, nearest_prediction_greedy),
        # prediction 6 takes its nearest truth 8 and leaves 9 (and truth 3) single
        ([3, 8], [6, 9], 3, nearest_truth_greedy),
    ],
)
def test_naive_greedy_undercounts_but_matching_does_not(true, pred, margin, naive):
    assert naive(true, pred, margin) == 1
    assert brute_force_tp(true, pred, margin) == 2
    assert match_boundaries(true, pred, margin) == (2, 0, 0)
    s = f_score([true], [pred], margin=margin)
    assert (s.tp, s.fp, s.fn, s.f) == (2, 0, 0, 1.0)


def test_second_prediction_near_one_boundary_is_a_false_positive():
    assert match_boundaries([50], [48, 52], margin=2) == (1, 1, 0)
    assert match_boundaries([50], [48, 49, 50, 51], margin=2) == (1, 3, 0)


def test_margin_is_inclusive():
    assert match_boundaries([10], [13], margin=3) == (1, 0, 0)
    assert match_boundaries([10], [7], margin=3) == (1, 0, 0)
    assert match_boundaries([10], [13], margin=2) == (0, 1, 1)
    assert match_boundaries([10], [10], margin=0) == (1, 0, 0)
    assert match_boundaries([10], [11], margin=0) == (0, 1, 1)


def test_pairs_of_empty_matching_have_shape_0_2():
    tp, fp, fn, pairs = match_boundaries([], [5], margin=1, return_pairs=True)
    assert (tp, fp, fn) == (0, 1, 0)
    assert pairs.shape == (0, 2)


def test_huge_margin_matches_everything_it_can():
    s = f_score([[5, 900], [3]], [[1, 2, 3], [999]], margin=10**15)
    np.testing.assert_array_equal(s.per_trajectory.tp, [2, 1])
    assert (s.tp, s.fp, s.fn) == (3, 1, 0)


def test_trajectories_do_not_match_across_each_other():
    # the truth of trajectory 0 must not take the prediction of trajectory 1
    s = f_score([[995], []], [[], [1]], margin=10)
    assert (s.tp, s.fp, s.fn) == (0, 1, 1)


# --------------------------------------------------------------------------- empty cases


@pytest.mark.parametrize(
    ("true", "pred", "expected"),
    [
        ([], [], (1.0, 1.0, 1.0)),  # nothing to find, nothing claimed
        ([], [5], (0.0, 1.0, 0.0)),  # every prediction is wrong, nothing missed
        ([5], [], (1.0, 0.0, 0.0)),  # nothing predicted wrongly, everything missed
        ([5], [50], (0.0, 0.0, 0.0)),  # p + r = 0 gives F = 0
    ],
)
def test_empty_cases(true, pred, expected):
    s = f_score([true], [pred], margin=2)
    assert (s.precision, s.recall, s.f) == expected
    pt = s.per_trajectory
    assert (pt.precision[0], pt.recall[0], pt.f[0]) == expected


def test_f_equals_2tp_over_2tp_fp_fn():
    s = f_score([[10, 20, 30], [5]], [[11, 25, 29, 40], [6]], margin=2)
    assert s.f == pytest.approx(2 * s.tp / (2 * s.tp + s.fp + s.fn))
    assert s.f == pytest.approx(2 * s.precision * s.recall / (s.precision + s.recall))


# --------------------------------------------------------------------------- averages


def test_micro_and_macro_averages():
    true_list = [[10, 20, 30, 40], [10]]
    pred_list = [[10, 20, 30, 40], [50]]
    s = f_score(true_list, pred_list, margin=1)
    np.testing.assert_array_equal(s.per_trajectory.f, [1.0, 0.0])
    assert (s.tp, s.fp, s.fn) == (4, 1, 1)
    assert s.precision == pytest.approx(0.8)
    assert s.recall == pytest.approx(0.8)
    assert s.f == pytest.approx(0.8)  # micro: the long trajectory weighs more
    assert s.macro_f == pytest.approx(0.5)
    assert s.macro_precision == pytest.approx(0.5)
    assert s.margin == 1 and s.n_trajectories == 2
    assert s.as_dict()["f"] == s.f


# --------------------------------------------------------------------------- margins


def test_seconds_and_samples_agree():
    true_list, pred_list = [[10, 40], [7]], [[13, 44], [10]]
    in_samples = f_score(true_list, pred_list, margin=3)
    # 0.3 / 0.1 is 2.9999999999999996 in floating point: the 1e-9 makes it 3
    in_seconds = f_score(true_list, pred_list, margin_s=0.3, dt=0.1)
    assert in_seconds.margin == 3
    assert in_seconds.as_dict() == in_samples.as_dict()
    assert f_score(true_list, pred_list, margin_s=0.035, dt=0.01).margin == 3


def test_margin_s_without_dt_is_an_error():
    with pytest.raises(ValueError, match="in samples"):
        f_score([[10]], [[11]], margin_s=0.1)
    with pytest.raises(ValueError, match="in samples"):
        match_boundaries([10], [11], margin_s=0.1)
    with pytest.raises(ValueError, match="in samples"):
        f_score_curve([[10]], [[11]], margins_s=[0.1, 0.2])


@pytest.mark.parametrize(
    "kwargs",
    [
        {},  # neither
        {"margin": 2, "margin_s": 0.1, "dt": 0.01},  # both
        {"margin": 2.0},  # a float margin must come as seconds
        {"margin": -1},
        {"margin": True},
        {"margin_s": -0.1, "dt": 0.01},
        {"margin_s": float("nan"), "dt": 0.01},
        {"margin_s": 0.1, "dt": 0.0},
        {"margin_s": 0.1, "dt": [0.01, 0.01, 0.01]},  # one dt per trajectory: 2 needed
    ],
)
def test_bad_margins_are_errors(kwargs):
    with pytest.raises(ValueError):
        f_score([[10], [20]], [[11], [21]], **kwargs)


def test_per_trajectory_dt_gives_per_trajectory_margins():
    s = f_score([[100], [100]], [[110], [110]], margin_s=0.1, dt=[0.01, 0.0102])
    np.testing.assert_array_equal(s.per_trajectory.margin, [10, 9])
    np.testing.assert_array_equal(s.per_trajectory.tp, [1, 0])
    assert s.margin is None


# --------------------------------------------------------------------------- bad boundaries


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ([20, 10], "sorted and unique"),
        ([10, 10], "sorted and unique"),
        ([-3, 10], "interior"),
        ([0, 10], "interior"),
        ([1.5, 10], "integer"),
        ([float("nan")], "finite"),
        (["a"], "integer"),
        ([[1, 2]], "1-D"),
    ],
)
def test_bad_boundaries_are_errors(bad, match):
    with pytest.raises(ValueError, match=match) as info:
        f_score([[5], bad], [[5], [5]], margin=1)
    assert "true_list[1]" in str(info.value)
    with pytest.raises(ValueError, match=match) as info:
        f_score([[5], [5]], [[5], bad], margin=1, n_steps=100)
    assert "pred_list[1]" in str(info.value)
    with pytest.raises(ValueError, match=match):
        match_boundaries(bad, [5], margin=1)


def test_out_of_range_boundaries_need_n_steps():
    assert f_score([[150]], [[150]], margin=1).tp == 1
    with pytest.raises(ValueError, match="T=100") as info:
        f_score([[50], [150]], [[50], [150]], margin=1, n_steps=100)
    assert "true_list[1]" in str(info.value)
    with pytest.raises(ValueError, match="T=100"):
        f_score([[50], [99]], [[50], [100]], margin=1, n_steps=[200, 100])
    with pytest.raises(ValueError, match="T=100"):
        match_boundaries([100], [5], margin=1, n_steps=100)
    with pytest.raises(ValueError, match="n_steps"):
        f_score([[50], [99]], [[50], [99]], margin=1, n_steps=[200])


def test_integral_floats_and_arrays_are_accepted():
    s = f_score([np.array([10.0, 20.0]), np.array([], dtype=float)], [[10, 21], []], margin=1)
    assert (s.tp, s.fp, s.fn) == (2, 0, 0)


def test_bad_lists_are_errors():
    with pytest.raises(ValueError, match="1 and 2"):
        f_score([[10]], [[10], [20]], margin=1)
    with pytest.raises(ValueError, match="at least one"):
        f_score([], [], margin=1)
    with pytest.raises(ValueError, match="wrap"):
        f_score(np.array([10, 20]), np.array([10, 20]), margin=1)
    with pytest.raises(ValueError, match="wrap"):
        f_score([10, 20], [10, 20], margin=1)


def test_inputs_are_not_mutated():
    t, p = np.array([10, 20]), np.array([12, 30])
    f_score([t], [p], margin=3)
    match_boundaries(t, p, margin=3)
    np.testing.assert_array_equal(t, [10, 20])
    np.testing.assert_array_equal(p, [12, 30])


# --------------------------------------------------------------------------- curve


@settings(max_examples=100, deadline=None)
@given(data=st.lists(st.tuples(boundary_sets, boundary_sets), min_size=1, max_size=5))
def test_curve_is_monotone_and_matches_f_score(data):
    true_list = [t for t, _ in data]
    pred_list = [p for _, p in data]
    ms = list(range(0, 12))
    c = f_score_curve(true_list, pred_list, margins=ms)
    for arr in (c.tp, c.precision, c.recall, c.f):
        assert np.all(np.diff(arr) >= -1e-12)
    for k in (0, 3, 11):
        s = f_score(true_list, pred_list, margin=ms[k])
        assert (c.tp[k], c.fp[k], c.fn[k]) == (s.tp, s.fp, s.fn)
        assert (c.precision[k], c.recall[k], c.f[k], c.macro_f[k]) == (
            s.precision,
            s.recall,
            s.f,
            s.macro_f,
        )


def test_curve_in_seconds():
    c = f_score_curve([[10, 40]], [[12, 45]], margins_s=[0.0, 0.02, 0.05], dt=0.01)
    np.testing.assert_array_equal(c.margins, [0, 2, 5])
    np.testing.assert_array_equal(c.margins_s, [0.0, 0.02, 0.05])
    np.testing.assert_array_equal(c.tp, [0, 1, 2])
    np.testing.assert_allclose(c.f, [0.0, 0.5, 1.0])


def test_curve_bad_margins():
    with pytest.raises(ValueError):
        f_score_curve([[10]], [[10]])
    with pytest.raises(ValueError):
        f_score_curve([[10]], [[10]], margins=[])
    with pytest.raises(ValueError):
        f_score_curve([[10]], [[10]], margins=[1, 2.5])


# --------------------------------------------------------------------------- labels


def ari_by_hand(a, b):
    """Adjusted Rand index from the contingency table (Hubert and Arabie)."""
    from math import comb

    a, b = list(a), list(b)
    n = len(a)
    pairs = {}
    for x, y in zip(a, b, strict=True):
        pairs[x, y] = pairs.get((x, y), 0) + 1
    index = sum(comb(v, 2) for v in pairs.values())
    rows = sum(comb(a.count(x), 2) for x in set(a))
    cols = sum(comb(b.count(y), 2) for y in set(b))
    expected = rows * cols / comb(n, 2)
    return (index - expected) / ((rows + cols) / 2 - expected)


def test_frame_labels():
    np.testing.assert_array_equal(
        frame_labels([2, 5], ["a", "b", "c"], 7), ["a", "a", "b", "b", "b", "c", "c"]
    )
    np.testing.assert_array_equal(frame_labels([], ["a"], 3), ["a", "a", "a"])


def test_label_scores_on_a_hand_made_example():
    # truth aaaabbbbbb, prediction aaaaabbbbb: one sample disagrees
    args = ([4], ["a", "b"], [5], ["a", "b"], 10)
    assert segment_label_accuracy(*args) == pytest.approx(0.9)
    assert segment_majority_accuracy(*args) == 1.0
    expected_ari = ari_by_hand("aaaabbbbbb", "aaaaabbbbb")
    assert expected_ari == pytest.approx(0.597, abs=1e-3)
    assert label_ari(*args) == pytest.approx(expected_ari)
    # renaming the predicted labels changes accuracy, not the ARI
    renamed = ([4], ["a", "b"], [5], ["b", "a"], 10)
    assert segment_label_accuracy(*renamed) == pytest.approx(0.1)
    assert segment_majority_accuracy(*renamed) == 0.0
    assert label_ari(*renamed) == pytest.approx(expected_ari)


def test_majority_label_per_segment():
    # true segments [0, 6) "a" and [6, 10) "b"; the prediction splits the first
    # segment 4 "a" / 2 "c", and gives the second one "c" throughout
    args = ([6], ["a", "b"], [4], ["a", "c"], 10)
    assert segment_majority_accuracy(*args) == 0.5
    assert segment_label_accuracy(*args) == pytest.approx(0.4)


def test_perfect_labels():
    args = ([3, 7], ["a", "b", "a"], [3, 7], ["a", "b", "a"], 10)
    assert segment_label_accuracy(*args) == 1.0
    assert segment_majority_accuracy(*args) == 1.0
    assert label_ari(*args) == 1.0


def test_label_scores_over_a_data_set():
    s = label_scores(
        [[4], [2]],
        [["a", "b"], ["b", "a"]],
        [[5], [2]],
        [["a", "b"], ["b", "a"]],
        n_steps=[10, 6],
    )
    assert s.accuracy == pytest.approx(15 / 16)  # micro over all samples
    np.testing.assert_allclose(s.per_trajectory_accuracy, [0.9, 1.0])
    assert s.segment_accuracy == 1.0
    np.testing.assert_allclose(s.per_trajectory_ari, [ari_by_hand("aaaabbbbbb", "aaaaabbbbb"), 1])
    assert s.ari == pytest.approx(ari_by_hand("aaaabbbbbbbbaaaa", "aaaaabbbbbbbaaaa"))


def test_bad_labels_are_errors():
    with pytest.raises(ValueError, match="one label per segment"):
        segment_label_accuracy([4], ["a"], [5], ["a", "b"], 10)
    with pytest.raises(ValueError, match="string"):
        label_ari([4], ["a", 1], [5], ["a", "b"], 10)
    with pytest.raises(ValueError, match="T=10"):
        segment_label_accuracy([10], ["a", "b"], [5], ["a", "b"], 10)
    with pytest.raises(ValueError, match="n_steps"):
        segment_label_accuracy([4], ["a", "b"], [5], ["a", "b"], 0)
    with pytest.raises(ValueError, match="one entry per trajectory"):
        label_scores([[4]], [["a", "b"]], [], [], 10)


# --------------------------------------------------------------------------- ARI


@pytest.mark.parametrize("seed", range(8))
def test_ari_matches_sklearn_on_random_labelings(seed):
    from sklearn.metrics import adjusted_rand_score

    rng = np.random.default_rng(seed)
    for _ in range(25):
        n = int(rng.integers(2, 400))
        ka, kb = int(rng.integers(1, 12)), int(rng.integers(1, 12))
        a = rng.integers(0, ka, n)
        b = rng.integers(0, kb, n)
        if rng.random() < 0.3:  # correlated labelings as well as independent ones
            b = np.where(rng.random(n) < 0.8, a, b)
        assert adjusted_rand_index(a, b) == pytest.approx(
            adjusted_rand_score(a, b), rel=1e-12, abs=1e-15
        )
        if len(set(a)) > 1 or len(set(b)) > 1:  # the formula by hand has no 0 / 0 rule
            assert adjusted_rand_index(a, b) == pytest.approx(
                ari_by_hand(a, b), rel=1e-9, abs=1e-12
            )
    # string labels and a large sample (pair counts beyond 2**53 need exact integers)
    a = rng.choice(["reach", "grasp", "place"], 200_000)
    b = np.where(rng.random(a.size) < 0.9, a, "other")
    assert adjusted_rand_index(a, b) == pytest.approx(adjusted_rand_score(a, b), rel=1e-12)


@pytest.mark.parametrize(
    "a, b",
    [
        ([], []),  # no sample
        ([3], [7]),  # one sample
        ([0, 0, 0, 0], [1, 1, 1, 1]),  # both a single cluster
        ([0, 1, 2, 3], [5, 6, 7, 8]),  # both all singletons
        ([0, 0, 0, 0], [0, 1, 2, 3]),  # one cluster against singletons
        ([0, 1, 2, 3], [0, 0, 0, 0]),
        ([0, 0, 1, 1], [0, 1, 0, 1]),  # worse than chance
        ([0, 0, 1, 1], [1, 1, 0, 0]),  # renamed
        ([0, 0, 0, 1], [0, 0, 1, 1]),
        (["b", "a", "b"], ["x", "y", "x"]),
    ],
)
def test_ari_edge_cases_match_sklearn(a, b):
    from sklearn.metrics import adjusted_rand_score

    ours = adjusted_rand_index(a, b)
    assert isinstance(ours, float)
    assert ours == pytest.approx(adjusted_rand_score(a, b), rel=1e-12, abs=1e-15)


def test_ari_input_errors():
    with pytest.raises(ValueError, match="same samples"):
        adjusted_rand_index([0, 1, 1], [0, 1])
    with pytest.raises(ValueError, match="1-D"):
        adjusted_rand_index([[0, 1]], [[0, 1]])


def test_metrics_import_without_scikit_learn():
    # probseg.metrics (and the label scores) need numpy, scipy and the standard library only
    code = (
        "import sys\n"
        "sys.modules['sklearn'] = None\n"  # any import of sklearn now fails
        "import probseg.metrics as m\n"
        "print(m.label_ari([4], ['a', 'b'], [5], ['a', 'b'], 10))\n"
        "assert not any(k.split('.')[0] == 'sklearn' for k in sys.modules if sys.modules[k])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) == pytest.approx(ari_by_hand("aaaabbbbbb", "aaaaabbbbb"))


# ------------------------------------------------------------ bootstrap interval
def _naive_bootstrap(tp, fp, fn, groups, n_boot, level, seed):
    """Resample units one by one with Python loops (the reference)."""
    tp, fp, fn = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (tp, fp, fn))
    keys = sorted(set(map(str, groups)))
    members = {k: [i for i, g in enumerate(groups) if str(g) == k] for k in keys}
    rng = np.random.default_rng(seed)
    draws = rng.integers(len(keys), size=(n_boot, len(keys)))
    fs = []
    for row in draws:
        per_run = []
        for r in range(tp.shape[0]):
            a = b = c = 0.0
            for u in row:
                for i in members[keys[u]]:
                    a += tp[r, i]
                    b += fp[r, i]
                    c += fn[r, i]
            per_run.append(1.0 if 2 * a + b + c == 0 else 2 * a / (2 * a + b + c))
        fs.append(np.mean(per_run))
    return tuple(np.quantile(fs, [(1 - level) / 2, (1 + level) / 2]))


def test_bootstrap_interval_equals_a_naive_resampling():
    from probseg.metrics import bootstrap_f_interval

    rng = np.random.default_rng(3)
    tp = rng.integers(0, 8, (3, 11))
    fp = rng.integers(0, 4, (3, 11))
    fn = rng.integers(0, 4, (3, 11))
    groups = ["a", "a", "b", "c", "c", "c", "d", "e", "f", "f", "g"]
    got = bootstrap_f_interval(tp, fp, fn, groups, n_boot=300, level=0.9, seed=5)
    ref = _naive_bootstrap(tp, fp, fn, groups, 300, 0.9, 5)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    # one run, every trajectory its own unit
    got1 = bootstrap_f_interval(tp[0], fp[0], fn[0], n_boot=200, seed=1)
    ref1 = _naive_bootstrap(tp[0], fp[0], fn[0], [f"{i:02d}" for i in range(11)], 200, 0.95, 1)
    np.testing.assert_allclose(got1, ref1, rtol=0, atol=1e-12)


def test_bootstrap_interval_statistical_properties():
    from probseg.metrics import bootstrap_f_interval

    # identical units: every resample has the same F, the interval is a point
    lo, hi = bootstrap_f_interval([3] * 6, [1] * 6, [2] * 6, n_boot=100)
    assert lo == hi == pytest.approx(6 / 9)
    # units that differ: the interval holds the point estimate and narrows with more units
    rng = np.random.default_rng(0)

    def width(n):
        tp = rng.integers(0, 10, n)
        fp = rng.integers(0, 6, n)
        fn = rng.integers(0, 6, n)
        lo, hi = bootstrap_f_interval(tp, fp, fn, n_boot=1000, seed=2)
        f = 2 * tp.sum() / (2 * tp.sum() + fp.sum() + fn.sum())
        assert lo <= f <= hi
        return hi - lo

    assert width(400) < 0.5 * width(20)
    # groups drawn together: two groups with the same sums are one point again
    lo, hi = bootstrap_f_interval([4, 0, 2, 2], [0, 2, 1, 1], [1, 1, 1, 1], ["x", "x", "y", "y"])
    assert lo == hi


def test_bootstrap_interval_bad_input():
    from probseg.metrics import bootstrap_f_interval

    with pytest.raises(ValueError, match="one shape"):
        bootstrap_f_interval([1, 2], [1], [0, 0])
    with pytest.raises(ValueError, match="one key per trajectory"):
        bootstrap_f_interval([1, 2], [0, 0], [0, 0], groups=["a"])
    with pytest.raises(ValueError, match="level"):
        bootstrap_f_interval([1], [0], [0], level=1.0)
    with pytest.raises(ValueError, match="finite"):
        bootstrap_f_interval([np.nan], [0], [0])
