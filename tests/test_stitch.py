"""StitchMP generator: exact boundaries, continuity, determinism, regimes."""

import numpy as np
import pytest

from probseg.stitch import StitchConfig, stitch


def _speed(x, dt):
    return np.linalg.norm(np.diff(x, axis=0), axis=1) / dt


def test_tasks_follow_the_graph_and_boundaries_are_exact(toy_library):
    lib = toy_library
    ds = stitch(lib, 60, seed=3, config=StitchConfig(n_primitives=(2, 5)))
    assert len(ds) == 60
    assert ds.dt == 0.01 and ds.view_names == ["cartesian"]
    for i in range(len(ds)):
        task = ds[i]
        x = task["cartesian"].astype(np.float64)
        b, lab = task.boundaries, task.labels
        assert 2 <= len(lab) <= 5 and len(b) == len(lab) - 1
        for a_, c_ in zip(lab[:-1], lab[1:], strict=True):
            assert c_ in lib.successors(a_)
        edges = np.concatenate([[0], b, [len(x)]])
        for s, e, name in zip(edges[:-1], edges[1:], lab, strict=True):
            piece = x[s:e]
            # each piece is a sample of its own primitive: it starts and ends near
            # that primitive's mean start and end
            k = lib.index(name)
            assert np.linalg.norm(piece[0] - lib.start_mean[k]) < 0.03
            assert np.linalg.norm(piece[-1] - lib.end_mean[k]) < 0.03
        # continuity: no jump larger than the fastest demo step
        assert np.abs(np.diff(x, axis=0)).max() < 0.01


def test_pieces_match_their_primitive_shape(toy_library):
    lib = toy_library
    ds = stitch(lib, 30, seed=5)
    hits = total = 0
    for task in ds:
        x = task["cartesian"].astype(np.float64)
        edges = np.concatenate([[0], task.boundaries, [len(x)]])
        for s, e, name in zip(edges[:-1], edges[1:], task.labels, strict=True):
            piece = x[s:e]
            errs = {
                n: np.mean((lib.promps[n].mean_trajectory(len(piece)) - piece) ** 2)
                for n in lib.names
            }
            hits += min(errs, key=errs.get) == name
            total += 1
    assert hits == total


def test_rest_regime_stops_at_boundaries_blend_does_not(toy_library):
    rest = stitch(toy_library, 40, seed=1, config=StitchConfig(regime="rest"))
    blend = stitch(toy_library, 40, seed=1, config=StitchConfig(regime="blend"))
    v_rest, v_blend, peaks = [], [], []
    for r, b in zip(rest, blend, strict=True):
        sr = _speed(r["cartesian"].astype(float), 0.01)
        sb = _speed(b["cartesian"].astype(float), 0.01)
        v_rest += [sr[i - 1] for i in r.boundaries]
        v_blend += [sb[i - 1] for i in b.boundaries]
        peaks.append(sr.max())
    peak = np.median(peaks)
    assert np.median(v_rest) < 0.05 * peak
    assert np.median(v_blend) > 0.1 * peak
    # blended tasks are shorter: neighbours overlap
    assert blend.lengths.sum() < rest.lengths.sum()


def test_rest_junction_is_one_shared_sample(toy_library):
    # the next piece starts on the previous piece's last sample: no duplicated
    # sample (an exact zero-velocity step) at the boundary
    ds = stitch(toy_library, 20, seed=4, dtype=np.float64)
    for task in ds:
        x = task["cartesian"]
        step = np.linalg.norm(np.diff(x, axis=0), axis=1)
        for b in task.boundaries:
            assert step[b - 1] > 0 and step[b] > 0


def test_same_seed_same_bits_any_worker_count(toy_library):
    a = stitch(toy_library, 300, seed=11, workers=1)
    b = stitch(toy_library, 300, seed=11, workers=2)
    np.testing.assert_array_equal(a.view_array("cartesian"), b.view_array("cartesian"))
    assert [x.tolist() for x in a.boundaries] == [x.tolist() for x in b.boundaries]
    assert a.labels == b.labels
    c = stitch(toy_library, 300, seed=12)
    assert not np.array_equal(a.lengths, c.lengths) or not np.array_equal(
        a.view_array("cartesian"), c.view_array("cartesian")
    )


def test_noise_and_dt_options(toy_library):
    clean = stitch(toy_library, 5, seed=2, dtype=np.float64)
    noisy = stitch(toy_library, 5, seed=2, config=StitchConfig(noise=0.01), dtype=np.float64)
    diff = noisy.view_array("cartesian") - clean.view_array("cartesian")
    assert 0.008 < diff.std() < 0.012
    fast = stitch(toy_library, 20, seed=2, config=StitchConfig(dt=0.02))
    assert fast.dt == 0.02
    ref = stitch(toy_library, 20, seed=2)
    assert 0.4 < fast.lengths.mean() / ref.lengths.mean() < 0.6
    assert noisy.meta["config"]["noise"] == 0.01


@pytest.mark.parametrize(
    "cfg, match",
    [
        (StitchConfig(n_primitives=(0, 3)), "n_primitives"),
        (StitchConfig(n_primitives=(4, 3)), "n_primitives"),
        (StitchConfig(regime="smooth"), "regime"),
        (StitchConfig(noise=-1.0), "noise"),
        (StitchConfig(dt=0.0), "dt"),
        (StitchConfig(blend_fraction=(0.3, 1.2)), "blend_fraction"),
    ],
)
def test_bad_config(toy_library, cfg, match):
    with pytest.raises(ValueError, match=match):
        stitch(toy_library, 3, config=cfg)


def test_unknown_first_primitive(toy_library):
    with pytest.raises(KeyError, match="unknown primitive"):
        stitch(toy_library, 3, config=StitchConfig(first="zz"))


# ------------------------------------------------------------ plan, then render
def test_the_generator_is_a_random_walk_planner_and_the_renderer(toy_library):
    # one chunk by hand from the public pieces gives the generator's own tasks
    from probseg.planning import RandomWalkPlanner
    from probseg.stitch import Renderer

    lib = toy_library
    cfg = StitchConfig(n_primitives=(2, 4)).validate(lib)
    ds = stitch(lib, 7, seed=11, config=cfg)
    rng = np.random.default_rng(np.random.SeedSequence([11, 0]))
    plans = RandomWalkPlanner(lib, cfg).plan(7, rng)
    tasks, bounds, labels = Renderer(lib, cfg).render(plans, rng)
    for i, (x, b, lab, p) in enumerate(zip(tasks, bounds, labels, plans, strict=True)):
        assert len(x) == p.length
        np.testing.assert_array_equal(ds[i]["cartesian"], x.astype(np.float32))
        np.testing.assert_array_equal(ds.boundaries[i], b)
        assert list(ds.labels[i]) == lab


def test_a_given_sequence_is_rendered_through_its_junctions(toy_library):
    from probseg.planning import EndpointLaws, plan_sequence
    from probseg.stitch import Renderer

    lib = toy_library
    seq = [lib.index("ab"), lib.index("bc"), lib.index("ca")]
    durs = [90, 120, 100]
    plan = plan_sequence(EndpointLaws(lib), seq, durs, np.random.default_rng(0))
    # at rest neighbours share their junction sample
    assert plan.length == sum(durs) - 2
    (x,), (b,), (lab,) = Renderer(lib, StitchConfig().validate(lib)).render(
        [plan], np.random.default_rng(1)
    )
    np.testing.assert_array_equal(b, [89, 89 + 119])
    assert lab == ["ab", "bc", "ca"]
    assert len(x) == plan.length
    # every piece starts on its junction and the task ends on the last end point
    for i, s in enumerate([0, *b]):
        np.testing.assert_allclose(x[s], plan.starts[i], atol=1e-3)
    np.testing.assert_allclose(x[-1], plan.ends[-1], atol=1e-3)


def test_plans_with_holds_render_continuous_tasks_whose_holds_do_not_move(toy_library):
    from probseg.planning import EndpointLaws, plan_sequence
    from probseg.stitch import Renderer

    lib = toy_library
    seq = [lib.index("ab"), lib.index("bc"), lib.index("ca"), lib.index("ab")]
    durs = [90, 120, 7, 100]
    holds = [False, False, True, False]
    laws = EndpointLaws(lib)
    renderer = Renderer(lib, StitchConfig().validate(lib))
    for smooth in (False, True):
        plan = plan_sequence(laws, seq, durs, np.random.default_rng(2), holds, smooth)
        (x,), (b,), _ = renderer.render([plan], np.random.default_rng(3))
        hold = x[b[1] : b[2]]
        assert len(hold) == 7 and np.ptp(hold, axis=0).max() == 0.0
        step = np.linalg.norm(np.diff(x, axis=0), axis=1)
        assert step.max() < 0.01  # no jump anywhere (velocity continuity: tests/test_simreal.py)


def test_task_plans_refuse_inconsistent_shapes():
    from probseg.planning import TaskPlan

    with pytest.raises(ValueError, match="2 primitives need 2 durations"):
        TaskPlan([0, 1], [10], [1], None, None)
    with pytest.raises(ValueError, match="1 overlaps"):
        TaskPlan([0, 1], [10, 12], [1, 1], None, None)
    with pytest.raises(ValueError, match="at least one piece"):
        TaskPlan([], [], [], None, None)
