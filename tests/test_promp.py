"""ProMP: checked against independent references (lstsq, Gaussian conditionals, scipy)."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from probseg.promp import EndpointSampler, ProMP, ViaPoint, rbf_basis


def _demos(n=12, d=3, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        t = int(rng.integers(60, 120))
        z = np.linspace(0, 1, t)
        amp = 1.0 + 0.1 * rng.standard_normal(d)
        off = 0.05 * rng.standard_normal(d)
        end = 0.05 * rng.standard_normal(d)  # start and end vary independently
        y = np.stack(
            [
                amp[j] * np.sin((j + 1) * np.pi * z) + off[j] + (end[j] - off[j]) * z
                for j in range(d)
            ],
            axis=1,
        )
        out.append(y + 1e-3 * rng.standard_normal(y.shape))
    return out


@pytest.fixture(scope="module")
def promp():
    return ProMP(3, n_basis=10).fit(_demos())


def test_basis_normalised_and_derivative():
    z = np.linspace(-0.2, 1.2, 57)
    phi, dphi = rbf_basis(z, 8, derivative=True)
    assert phi.shape == (57, 8)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, atol=1e-12)
    h = 1e-6
    num = (rbf_basis(z + h, 8) - rbf_basis(z - h, 8)) / (2 * h)
    np.testing.assert_allclose(dphi, num, atol=1e-6)


def test_block_basis_matches_layout(promp):
    z = np.linspace(0, 1, 7)
    psi = promp.block_basis(z)
    assert psi.shape == (7 * 3, 3 * 10)
    w = promp.mu_w_
    y = psi @ w  # DoF-major vec(Y)
    np.testing.assert_allclose(y.reshape(3, 7).T, promp.mean_trajectory(7), atol=1e-12)
    psi_t = promp.block_basis_at(0.3)
    assert psi_t.shape == (30, 3)
    np.testing.assert_allclose(
        psi_t.T @ w, (promp.basis(np.array([0.3])) @ w.reshape(3, 10).T)[0], atol=1e-12
    )


def test_ridge_regression_matches_lstsq():
    p = ProMP(2, n_basis=9, ridge=1e-3)
    rng = np.random.default_rng(1)
    y = rng.standard_normal((50, 2))
    w = p.weights_from_trajectory(y)
    # Ridge as an augmented least-squares problem over the full block basis.
    psi = p.block_basis(p.phase(50))
    a = np.vstack([psi, np.sqrt(1e-3) * np.eye(18)])
    b = np.concatenate([y.T.reshape(-1), np.zeros(18)])
    ref = np.linalg.lstsq(a, b, rcond=None)[0]
    np.testing.assert_allclose(w, ref, atol=1e-10)
    # And the paper's closed form.
    ref2 = np.linalg.solve(psi.T @ psi + 1e-3 * np.eye(18), psi.T @ y.T.reshape(-1))
    np.testing.assert_allclose(w, ref2, atol=1e-10)


def test_fit_statistics_match_weights(promp):
    demos = _demos()
    ws = np.array([promp.weights_from_trajectory(y) for y in demos])
    np.testing.assert_allclose(promp.mu_w_, ws.mean(axis=0), atol=1e-12)
    # covariance is the sample covariance plus a small ridge: SPD
    assert np.all(np.linalg.eigvalsh(promp.sigma_w_) > 0)
    diff = promp.sigma_w_ - np.cov(ws, rowvar=False)
    off = diff - np.diag(np.diag(diff))
    np.testing.assert_allclose(off, 0, atol=1e-12)


def test_condition_matches_joint_gaussian(promp):
    # Independent route: joint Gaussian of (w, y*) and the Schur complement.
    vias = [
        ViaPoint(0.0, np.array([0.1, -0.2, 0.05]), 1e-4),
        ViaPoint(0.6, np.array([0.5, 0.1, -0.3]), np.array([1e-3, 2e-3, 5e-4])),
        ViaPoint(0.3, np.array([1.0, 0.0, -1.0]), 1e-2, kind="velocity", duration=2.0),
    ]
    c = promp.condition(vias)
    rows, ys, rs = [], [], []
    for v in vias:
        phi, dphi = rbf_basis(np.array([v.z]), 10, derivative=True)
        row = phi[0] if v.kind == "position" else dphi[0] / v.duration
        for d in range(3):
            e = np.zeros(30)
            e[d * 10 : (d + 1) * 10] = row
            rows.append(e)
        ys.append(v.value)
        cov = np.asarray(v.cov, dtype=float)
        rs.append(np.diag(np.broadcast_to(cov, (3,))) if cov.ndim < 2 else cov)
    h = np.array(rows)
    y = np.concatenate(ys)
    r = np.zeros((9, 9))
    for i, ri in enumerate(rs):
        r[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = ri
    s = promp.sigma_w_
    syy = h @ s @ h.T + r
    swy = s @ h.T
    mu_ref = promp.mu_w_ + swy @ np.linalg.solve(syy, y - h @ promp.mu_w_)
    sig_ref = s - swy @ np.linalg.solve(syy, swy.T)
    np.testing.assert_allclose(c.mu_w_, mu_ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(c.sigma_w_, sig_ref, rtol=1e-6, atol=1e-12)
    # original unchanged
    assert not np.allclose(promp.mu_w_, c.mu_w_)


def test_conditioned_passes_through_via_point_with_stated_variance(promp):
    target = np.array([0.3, -0.4, 0.2])
    obs_var = 1e-4
    c = promp.condition_position(0.5, target, obs_var)
    n = 101
    # The marginal at the via-point is N(m, P); observing y* with noise R gives
    # the D-dimensional conditional m + P (P + R)^-1 (y* - m), P - P (P + R)^-1 P.
    m = promp.mean_trajectory(n)[50]
    pcov = promp.cov_trajectory(n)[50]
    gain = pcov @ np.linalg.inv(pcov + obs_var * np.eye(3))
    np.testing.assert_allclose(c.mean_trajectory(n)[50], m + gain @ (target - m), atol=1e-9)
    np.testing.assert_allclose(c.cov_trajectory(n)[50], pcov - gain @ pcov, atol=1e-12)
    assert np.all(c.var_trajectory(n)[50] <= obs_var)
    # tight conditioning: the mean passes through the point, variance ~ 0
    c2 = promp.condition_position(0.5, target, 1e-10)
    np.testing.assert_allclose(c2.mean_trajectory(n)[50], target, atol=1e-6)
    assert np.all(c2.var_trajectory(n)[50] < 1e-9)


def test_sample_mean_matches_mean_trajectory(promp):
    s = promp.sample(40, n_samples=10_000, seed=3)
    assert s.shape == (10_000, 40, 3)
    sd = np.sqrt(promp.var_trajectory(40))
    err = np.abs(s.mean(axis=0) - promp.mean_trajectory(40))
    # 5 standard errors
    assert np.all(err <= 5 * sd / np.sqrt(10_000) + 1e-9)
    var = s.var(axis=0)
    np.testing.assert_allclose(var, promp.var_trajectory(40), rtol=0.1)


def test_sample_is_deterministic(promp):
    a = promp.sample(30, 4, seed=7)
    b = promp.sample(30, 4, seed=7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, promp.sample(30, 4, seed=8))


def test_log_likelihood_matches_scipy(promp):
    rng = np.random.default_rng(5)
    t = 25
    y = promp.sample(t, 1, seed=rng)[0] + 0.01 * rng.standard_normal((t, 3))
    psi = promp.block_basis(promp.phase(t))
    cov = psi @ promp.sigma_w_ @ psi.T + np.kron(np.diag(promp.obs_var_), np.eye(t))
    ref = multivariate_normal(psi @ promp.mu_w_, cov).logpdf(y.T.reshape(-1))
    np.testing.assert_allclose(promp.log_likelihood(y), ref, rtol=1e-8)
    ov = np.array([1e-3, 2e-3, 3e-3])
    cov2 = psi @ promp.sigma_w_ @ psi.T + np.kron(np.diag(ov), np.eye(t))
    ref2 = multivariate_normal(psi @ promp.mu_w_, cov2).logpdf(y.T.reshape(-1))
    np.testing.assert_allclose(promp.log_likelihood(y, obs_var=ov), ref2, rtol=1e-8)


def test_endpoint_sampler_matches_condition(promp):
    es = promp.endpoint_sampler(1e-6, 1e-6)
    a = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]])
    b = np.array([[0.2, 0.1, -0.1], [0.05, -0.05, 0.0]])
    mw = es.mean_weights(a, b)
    for i in range(2):
        ref = promp.condition([ViaPoint(0.0, a[i], 1e-6), ViaPoint(1.0, b[i], 1e-6)])
        np.testing.assert_allclose(mw[i], ref.mu_w_, atol=1e-9)
        np.testing.assert_allclose(es.sigma_post, ref.sigma_w_, atol=1e-12)
    trajs = es.sample([50, 80], a, b, rng=0)
    assert [t.shape for t in trajs] == [(50, 3), (80, 3)]
    for i, tr in enumerate(trajs):
        np.testing.assert_allclose(tr[0], a[i], atol=5e-3)
        np.testing.assert_allclose(tr[-1], b[i], atol=5e-3)
    again = es.sample([50, 80], a, b, rng=0)
    np.testing.assert_array_equal(trajs[0], again[0])
    assert isinstance(es, EndpointSampler)


def test_serialisation_roundtrip(promp):
    q = ProMP.from_arrays(promp.to_arrays())
    np.testing.assert_array_equal(q.mu_w_, promp.mu_w_)
    np.testing.assert_array_equal(q.sigma_w_, promp.sigma_w_)
    assert q.n_demos_ == promp.n_demos_ and q.n_basis == promp.n_basis


@pytest.mark.parametrize(
    "demos, match",
    [
        ([np.ones((30, 3))], "at least 2"),
        ([np.ones((30, 3)), np.ones((5, 3))], "at least 10 steps"),
        ([np.ones((30, 3)), np.ones((30, 2))], "3 DoFs"),
        ([np.ones((30, 3)), np.full((30, 3), np.nan)], "finite"),
        ([np.ones(30), np.ones(30)], "shape \\(T, D\\)"),
        (np.ones((30, 3)), "list"),
    ],
)
def test_fit_bad_input(demos, match):
    with pytest.raises(ValueError, match=match):
        ProMP(3, n_basis=10).fit(demos)


def test_other_bad_input(promp):
    with pytest.raises(ValueError, match="not fitted"):
        ProMP(2).mean_trajectory(10)
    with pytest.raises(ValueError, match="value must have shape"):
        promp.condition_position(0.5, [1.0, 2.0])
    with pytest.raises(ValueError, match="kind"):
        promp.condition([ViaPoint(0.5, np.zeros(3), 1e-4, kind="force")])
    with pytest.raises(ValueError, match="n_basis"):
        ProMP(3, n_basis=1)
    with pytest.raises(ValueError, match="3 DoFs"):
        promp.log_likelihood(np.zeros((20, 2)))


def test_condition_on_some_dofs_only(promp):
    # observe DoFs 0 and 2 of a velocity and DoF 1 of a position
    vias = [
        ViaPoint(0.4, np.array([0.8, -0.5]), np.array([1e-3, 2e-3]), "velocity", 1.5, (0, 2)),
        ViaPoint(0.9, np.array([0.2]), 1e-4, dofs=[1]),
    ]
    c = promp.condition(vias)
    rows, r = [], []
    for v in vias:
        phi, dphi = rbf_basis(np.array([v.z]), 10, derivative=True)
        row = phi[0] if v.kind == "position" else dphi[0] / v.duration
        for k, d in enumerate(v.dofs):
            e = np.zeros(30)
            e[d * 10 : (d + 1) * 10] = row
            rows.append(e)
            r.append(np.broadcast_to(np.asarray(v.cov, dtype=float), (len(v.dofs),))[k])
    h, y = np.array(rows), np.concatenate([v.value for v in vias])
    s = promp.sigma_w_
    syy = h @ s @ h.T + np.diag(r)
    mu_ref = promp.mu_w_ + s @ h.T @ np.linalg.solve(syy, y - h @ promp.mu_w_)
    sig_ref = s - s @ h.T @ np.linalg.solve(syy, h @ s)
    np.testing.assert_allclose(c.mu_w_, mu_ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(c.sigma_w_, sig_ref, rtol=1e-6, atol=1e-12)
    # the same as observing every DoF with a vast variance on the free ones
    big = promp.condition(
        [
            ViaPoint(
                0.4, np.array([0.8, 0.0, -0.5]), np.array([1e-3, 1e12, 2e-3]), "velocity", 1.5
            ),
            ViaPoint(0.9, np.array([0.0, 0.2, 0.0]), np.array([1e12, 1e-4, 1e12])),
        ]
    )
    np.testing.assert_allclose(c.mu_w_, big.mu_w_, rtol=1e-5, atol=1e-7)
    for bad in ([3], [0, 0], [], [0.5]):
        with pytest.raises(ValueError, match="via-point dofs must be distinct"):
            promp.condition(ViaPoint(0.5, np.zeros(max(len(bad), 1)), dofs=bad))
    with pytest.raises(ValueError, match="value must have shape \\(2,\\)"):
        promp.condition(ViaPoint(0.5, np.zeros(3), dofs=[0, 1]))


# ------------------------------------------------------------------ phases outside [0, 1]
@pytest.mark.parametrize("z", [1.5, -0.3, 100.0, 1.0 + 1e-12, -1e-12, np.nan, np.inf])
def test_phase_outside_the_movement_is_refused(promp, z):
    msg = r"phase z.*\[0, 1\]"
    with pytest.raises(ValueError, match=msg):
        ViaPoint(z, np.zeros(3))
    with pytest.raises(ValueError, match=msg):
        promp.condition_position(z, np.zeros(3))
    with pytest.raises(ValueError, match=msg):
        promp.block_basis_at(z)
    with pytest.raises(ValueError, match=msg):
        promp.basis(np.array([0.0, z, 1.0]))
    with pytest.raises(ValueError, match=msg):
        promp.block_basis(np.array([z]))


def test_far_phases_no_longer_alias_each_other(promp):
    # z = 100 used to condition like z = 3 (the normalised basis saturates); both are refused
    for z in (3.0, 100.0):
        with pytest.raises(ValueError, match=f"got {z!r}"):
            promp.condition_position(z, np.zeros(3))


def test_phase_must_be_one_real_number(promp):
    for z in ("0.5", True, None, [0.2, 0.4]):
        with pytest.raises(ValueError, match="phase z"):
            ViaPoint(z, np.zeros(3))
    with pytest.raises(ValueError, match="phase z"):
        promp.condition_position("0.5", np.zeros(3))


def test_phases_on_the_edges_are_accepted(promp):
    for z in (0, 0.0, 1, 1.0, np.float32(0.25), np.int64(1)):
        v = ViaPoint(z, np.zeros(3))
        assert isinstance(v.z, float) and v.z == float(z)
        promp.condition(v)
    promp.condition_position(1.0, np.zeros(3))
    assert promp.basis(promp.phase(7)).shape == (7, 10)


def test_condition_rechecks_a_changed_phase(promp):
    # a frozen ViaPoint changed behind its back is checked again where it is used
    v = ViaPoint(0.5, np.zeros(3))
    object.__setattr__(v, "z", 1.5)
    with pytest.raises(ValueError, match=r"phase z.*\[0, 1\]"):
        promp.condition(v)


def test_rbf_basis_stays_defined_on_all_reals():
    # the low-level basis (and its derivative) is a function of any finite real phase
    phi = rbf_basis(np.array([-0.5, 1.5]), 6)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0)
