"""Tests for service.core.fcm: reference values, properties, scikit-fuzzy cross-checks, validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from service.core import fcm
from service.core.fcm import (
    FuzzyCMeans,
    class_membership,
    fcm_centres,
    fcm_membership,
    fcm_objective,
    paper_initial_membership,
)


def blobs(seed: int = 0, n_per: int = 50, d: int = 5, c: int = 2, spread: float = 0.3):
    """``c`` well-separated Gaussian clusters, their labels and true means."""
    rng = np.random.default_rng(seed)
    means = 10.0 * np.eye(c, d)
    y = np.repeat(np.arange(c), n_per)
    X = means[y] + rng.normal(scale=spread, size=(c * n_per, d))
    return X, y, means


def global_rng_state():
    """The legacy global RNG's state, to check that nothing here touches it."""
    state = np.random.get_state(legacy=False)  # noqa: NPY002
    return state["bit_generator"], state["state"]["key"].copy(), state["state"]["pos"]


def same_rng_state(a, b):
    return a[0] == b[0] and np.array_equal(a[1], b[1]) and a[2] == b[2]


def direct_sq_distances(X, V):
    return ((X[:, None, :] - V[None, :, :]) ** 2).sum(axis=-1)


def test_public_names():
    assert sorted(fcm.__all__) == sorted(
        [
            "FuzzyCMeans",
            "class_membership",
            "fcm_centres",
            "fcm_membership",
            "fcm_objective",
            "paper_initial_membership",
        ]
    )


# ---------------------------------------------------------------------------------------------
# Reference values
# ---------------------------------------------------------------------------------------------


def test_membership_reference_value():
    # x = 0, v = (1, 2): d^2 = (1, 4); m = 2 -> mu_1 = 1 / (1 + 1/4) = 0.8 (Bezdek's eq 8).
    mu = fcm_membership([[0.0]], [[1.0], [2.0]], m=2.0)
    np.testing.assert_allclose(mu, [[0.8, 0.2]], rtol=1e-14)
    # m = 1.5 -> exponent 2: mu_1 = 1 / (1 + (1/4)^2) = 16/17.
    mu = fcm_membership([[0.0]], [[1.0], [2.0]], m=1.5)
    np.testing.assert_allclose(mu, [[16 / 17, 1 / 17]], rtol=1e-14)


def test_membership_matches_formula_written_out():
    rng = np.random.default_rng(3)
    X, V, m = rng.normal(size=(40, 6)), rng.normal(size=(4, 6)), 1.7
    d2 = direct_sq_distances(X, V)
    expected = 1.0 / ((d2[:, :, None] / d2[:, None, :]) ** (1 / (m - 1))).sum(axis=2)
    np.testing.assert_allclose(fcm_membership(X, V, m), expected, rtol=1e-10)


def test_centres_and_objective_reference():
    X = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 4.0]])
    U = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    # m = 2: weights (1, .25, 0) and (0, .25, 1).
    V = fcm_centres(X, U, m=2.0)
    np.testing.assert_allclose(V, [[0.4, 0.0], [0.4, 3.2]])
    d2 = direct_sq_distances(X, V)
    assert fcm_objective(X, V, U, m=2.0) == pytest.approx(float(np.sum(U**2 * d2)))
    # Sample weights multiply mu^m: doubling sample 1 moves centre 0 towards it.
    V_w = fcm_centres(X, U, m=2.0, sample_weight=[1.0, 2.0, 1.0])
    np.testing.assert_allclose(V_w[0], [2 * 0.5 / 1.5, 0.0])


def test_membership_float32_input_gives_float64_and_empty_input():
    mu = fcm_membership(np.ones((3, 2), np.float32), np.zeros((2, 2), np.float32), 2.0)
    assert mu.dtype == np.float64
    assert fcm_membership(np.empty((0, 2)), np.zeros((3, 2)), 2.0).shape == (0, 3)


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------

coords = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
fuzziness = st.floats(1.01, 10.0)


@st.composite
def samples_and_centres(draw):
    d = draw(st.integers(1, 6))
    n = draw(st.integers(1, 30))
    c = draw(st.integers(1, 6))
    X = draw(hnp.arrays(np.float64, (n, d), elements=coords))
    V = draw(hnp.arrays(np.float64, (c, d), elements=coords))
    if draw(st.booleans()):  # put some samples exactly on centres
        k = draw(st.integers(0, n - 1))
        X[k] = V[draw(st.integers(0, c - 1))]
    return X, V


@given(samples_and_centres(), fuzziness)
@settings(max_examples=300, deadline=None)
def test_memberships_are_a_fuzzy_partition(xv, m):
    X, V = xv
    mu = fcm_membership(X, V, m)
    assert mu.shape == (X.shape[0], V.shape[0])
    assert np.isfinite(mu).all()
    assert (mu >= 0).all() and (mu <= 1).all()
    np.testing.assert_allclose(mu.sum(axis=1), 1.0, rtol=0, atol=1e-12)


@given(samples_and_centres(), fuzziness)
@settings(max_examples=300, deadline=None)
def test_nearest_centre_gets_largest_membership(xv, m):
    X, V = xv
    mu = fcm_membership(X, V, m)
    d2 = direct_sq_distances(X, V)
    nearest = d2.argmin(axis=1)
    rows = np.arange(X.shape[0])
    # Tolerance only for near-ties, where summation order may swap the order by an ulp.
    assert (mu[rows, nearest] >= mu.max(axis=1) * (1 - 1e-9)).all()
    # Membership is a decreasing function of distance within each row.
    order = np.argsort(d2, axis=1, kind="stable")
    sorted_mu = np.take_along_axis(mu, order, axis=1)
    sorted_d2 = np.take_along_axis(d2, order, axis=1)
    clear = np.diff(sorted_d2, axis=1) > 1e-9 * sorted_d2[:, 1:]
    assert (np.diff(sorted_mu, axis=1)[clear] <= 0).all()


@given(hnp.arrays(np.float64, (3, 4), elements=st.floats(0.0, 1.0)), fuzziness)
@settings(max_examples=100, deadline=None)
def test_class_membership_sums_prototypes(raw, m):
    mu = (raw + 1e-3) / (raw + 1e-3).sum(axis=1, keepdims=True)
    out = class_membership(mu, [1, 0, 1, 1], 3)
    np.testing.assert_allclose(out[:, 0], mu[:, 1])
    np.testing.assert_allclose(out[:, 1], mu[:, [0, 2, 3]].sum(axis=1))
    np.testing.assert_array_equal(out[:, 2], 0.0)
    np.testing.assert_allclose(out.sum(axis=1), 1.0)


def test_sample_on_centre_gets_membership_one():
    V = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, 0.5], [100.0, 100.0, 100.0]])
    X = np.vstack([V, [[0.0, 0.0, 0.0]]])
    for m in (1.01, 1.6, 2.0, 10.0):
        with np.errstate(divide="raise", invalid="raise", over="raise"):
            mu = fcm_membership(X, V, m)
        np.testing.assert_array_equal(mu[:3], np.eye(3))
        assert np.isfinite(mu).all()


def test_sample_on_centre_with_large_offset_is_exact():
    # ||x||^2 - 2 x.v + ||v||^2 alone would leave a rounding residue here.
    rng = np.random.default_rng(0)
    X = 1e4 + rng.normal(size=(200, 80))
    V = X[[3, 150]].copy()
    mu = fcm_membership(X, V, 5.0)
    assert mu[3, 0] == 1.0 and mu[150, 1] == 1.0


def test_coincident_centres_share_membership():
    mu = fcm_membership([[1.0, 1.0]], [[1.0, 1.0], [1.0, 1.0], [0.0, 0.0]], 2.0)
    np.testing.assert_array_equal(mu, [[0.5, 0.5, 0.0]])


def test_membership_translation_invariant():
    rng = np.random.default_rng(1)
    X, V = rng.normal(size=(50, 3)), rng.normal(size=(3, 3))
    shift = np.array([1e3, -5e2, 7.0])
    shifted = fcm_membership(X + shift, V + shift, 1.6)
    np.testing.assert_allclose(shifted, fcm_membership(X, V, 1.6), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Paper initialisation (§5.1)
# ---------------------------------------------------------------------------------------------


def test_paper_initial_membership_two_clusters():
    y = np.array([0, 1, 1, 0, 1] * 20)
    u = paper_initial_membership(y, 2, np.random.default_rng(0))
    own = u[np.arange(y.size), y]
    assert ((own >= 0.8) & (own <= 1.0)).all()
    np.testing.assert_allclose(u.sum(axis=1), 1.0)
    np.testing.assert_allclose(u[np.arange(y.size), 1 - y], 1.0 - own)


def test_paper_initial_membership_many_clusters_splits_equally():
    y = np.array([0, 1, 2, 3, 2])
    u = paper_initial_membership(y, 4, 7)
    own = u[np.arange(5), y]
    assert ((own >= 0.8) & (own <= 1.0)).all()
    others = np.ones_like(u, dtype=bool)
    others[np.arange(5), y] = False
    np.testing.assert_allclose(u[others].reshape(5, 3), np.repeat(((1 - own) / 3)[:, None], 3, axis=1))
    np.testing.assert_allclose(u.sum(axis=1), 1.0)


def test_paper_initial_membership_seeded_and_global_rng_untouched():
    y = np.arange(10) % 2
    state = global_rng_state()
    a = paper_initial_membership(y, 2, 5)
    b = paper_initial_membership(y, 2, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert same_rng_state(state, global_rng_state())


# ---------------------------------------------------------------------------------------------
# Estimator
# ---------------------------------------------------------------------------------------------


def test_init_stores_hyper_parameters_only():
    model = FuzzyCMeans(3, m=2.0, tol=1e-4, max_iter=10, update="single", random_state=4)
    assert model.get_params() == {
        "n_clusters": 3,
        "m": 2.0,
        "tol": 1e-4,
        "max_iter": 10,
        "update": "single",
        "random_state": 4,
    }
    assert not hasattr(model, "cluster_centers_")
    # No validation in __init__ (scikit-learn contract); fit validates.
    bad = FuzzyCMeans(m=0.5)
    with pytest.raises(ValueError, match="m \\(fuzziness\\) must be"):
        bad.fit(np.zeros((4, 2)))
    assert model.set_params(m=3.0) is model and model.m == 3.0
    with pytest.raises(ValueError, match="invalid parameter 'q'"):
        model.set_params(q=1)


@pytest.mark.parametrize("init", ["labels", "dirichlet"])
def test_recovers_well_separated_clusters(init):
    X, y, means = blobs(c=3)
    model = FuzzyCMeans(3, random_state=0)
    assert model.fit(X, y if init == "labels" else None) is model
    # Match clusters to true means (the Dirichlet init has no notion of which is which).
    match = direct_sq_distances(means, model.cluster_centers_).argmin(axis=1)
    assert sorted(match) == [0, 1, 2]
    if init == "labels":
        np.testing.assert_array_equal(match, [0, 1, 2])
    np.testing.assert_allclose(model.cluster_centers_[match], means, atol=0.15)
    mu_true = model.membership_[np.arange(y.size), match[y]]
    assert (mu_true > 0.9).all()
    np.testing.assert_array_equal(model.predict(X), match[y])
    np.testing.assert_allclose(model.predict_membership(X), model.membership_)
    assert model.n_features_in_ == X.shape[1]
    assert 1 < model.n_iter_ < 300


def test_fit_result_is_a_fixed_point_and_objective_matches():
    X, y, _ = blobs(seed=2, spread=2.0)
    model = FuzzyCMeans(2, m=1.6, tol=1e-12, random_state=0).fit(X, y)
    V = model.cluster_centers_
    np.testing.assert_allclose(fcm_centres(X, fcm_membership(X, V, 1.6), 1.6), V, atol=1e-10)
    assert model.objective_ == pytest.approx(fcm_objective(X, V, model.membership_, 1.6), rel=1e-12)
    # Eq 6 decreases from the initial partition to the converged one.
    u0 = paper_initial_membership(y, 2, 0)
    assert model.objective_ < fcm_objective(X, fcm_centres(X, u0, 1.6), u0, 1.6)


def test_single_update_is_eq7_applied_once():
    X, y, _ = blobs(seed=4, spread=3.0)
    w = np.where(y == 0, 3.0, 1.0)
    model = FuzzyCMeans(2, update="single", random_state=11).fit(X, y, sample_weight=w)
    u0 = paper_initial_membership(y, 2, np.random.default_rng(11))
    V = fcm_centres(X, u0, 1.6, sample_weight=w)
    np.testing.assert_allclose(model.cluster_centers_, V, rtol=1e-13)
    np.testing.assert_allclose(model.membership_, fcm_membership(X, V, 1.6), rtol=1e-12)
    assert model.n_iter_ == 1


def test_initial_membership_argument_takes_precedence():
    X, y, _ = blobs(seed=5)
    u0 = np.full((X.shape[0], 2), 0.5)
    u0[:, 0] = np.where(y == 0, 0.7, 0.3)
    u0[:, 1] = 1 - u0[:, 0]
    model = FuzzyCMeans(update="single").fit(X, 1 - y, initial_membership=u0)
    np.testing.assert_allclose(model.cluster_centers_, fcm_centres(X, u0, 1.6))


def test_sample_weight_balances_classes():
    rng = np.random.default_rng(8)
    X = np.vstack([rng.normal(0.0, 1.0, (90, 2)), rng.normal(3.0, 1.0, (10, 2))])
    y = np.repeat([0, 1], [90, 10])
    w = np.where(y == 0, 1 / 90, 1 / 10)
    plain = FuzzyCMeans(update="single", random_state=0).fit(X, y)
    weighted = FuzzyCMeans(update="single", random_state=0).fit(X, y, sample_weight=w)
    u0 = paper_initial_membership(y, 2, np.random.default_rng(0))
    np.testing.assert_allclose(weighted.cluster_centers_, fcm_centres(X, u0, 1.6, w))
    # The 90 majority samples (mu <= 0.2) drag the unweighted minority centre towards them.
    minority_mean = X[y == 1].mean(axis=0)
    assert np.linalg.norm(weighted.cluster_centers_[1] - minority_mean) < 0.5 * np.linalg.norm(
        plain.cluster_centers_[1] - minority_mean
    )
    # Scaling all weights changes nothing (eq 7 is a weighted mean, eq 8 is per sample).
    scaled = FuzzyCMeans(random_state=0).fit(X, y, sample_weight=w * 900)
    unit = FuzzyCMeans(random_state=0).fit(X, y, sample_weight=w)
    np.testing.assert_allclose(scaled.cluster_centers_, unit.cluster_centers_, atol=1e-9)


@pytest.mark.parametrize("use_y", [True, False])
def test_seeded_fit_is_reproducible_and_leaves_global_rng_alone(use_y):
    X, y, _ = blobs(seed=6, spread=4.0)
    target = y if use_y else None
    state = global_rng_state()
    a = FuzzyCMeans(update="single", random_state=42).fit(X, target)
    b = FuzzyCMeans(update="single", random_state=42).fit(X, target)
    c = FuzzyCMeans(update="single", random_state=43).fit(X, target)
    assert same_rng_state(state, global_rng_state())
    np.testing.assert_array_equal(a.cluster_centers_, b.cluster_centers_)
    np.testing.assert_array_equal(a.membership_, b.membership_)
    assert not np.array_equal(a.cluster_centers_, c.cluster_centers_)


def test_non_convergence_warns():
    X, y, _ = blobs(seed=7, spread=5.0)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        model = FuzzyCMeans(max_iter=2, tol=0.0, random_state=0).fit(X, y)
    assert model.n_iter_ == 2


def test_unfitted_predict_raises():
    with pytest.raises(ValueError, match="not fitted"):
        FuzzyCMeans().predict(np.zeros((1, 2)))


# ---------------------------------------------------------------------------------------------
# scikit-fuzzy cross-checks
# ---------------------------------------------------------------------------------------------


def test_against_skfuzzy_cmeans_and_predict():
    skfuzzy = pytest.importorskip("skfuzzy")
    X, y, _ = blobs(seed=9, n_per=40, d=4, spread=3.0)
    m = 1.6
    u0 = paper_initial_membership(y, 2, np.random.default_rng(0))
    # scikit-fuzzy takes data as (features, samples) and memberships as (clusters, samples), stops
    # on ||u - u_old||, and seeds the global RNG when it draws its own init: pass ours instead.
    cntr, u, *_ = skfuzzy.cluster.cmeans(X.T, 2, m, error=1e-12, maxiter=1000, init=u0.T.copy())
    model = FuzzyCMeans(2, m=m, tol=1e-12, max_iter=1000).fit(X, initial_membership=u0)
    np.testing.assert_allclose(model.cluster_centers_, cntr, atol=1e-8)
    np.testing.assert_allclose(model.membership_, u.T, atol=1e-8)

    X_new = np.random.default_rng(1).normal(scale=5.0, size=(30, 4))
    u_pred, *_ = skfuzzy.cluster.cmeans_predict(
        X_new.T, model.cluster_centers_, m, error=1e-12, maxiter=10, init=np.full((2, 30), 0.5)
    )
    np.testing.assert_allclose(model.predict_membership(X_new), u_pred.T, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------

X4 = np.arange(8.0).reshape(4, 2)
V2 = np.array([[0.0, 0.0], [1.0, 1.0]])


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: fcm_membership(np.arange(4.0), V2, 2.0), "2-D array .*got shape \\(4,\\).*reshape"),
        (lambda: fcm_membership(np.zeros((2, 2, 2)), V2, 2.0), "2-D array"),
        (lambda: fcm_membership([["a", "b"]], V2, 2.0), "convertible to float64"),
        (lambda: fcm_membership(X4 + 1j, V2, 2.0), "must be real"),
        (lambda: fcm_membership([[np.nan, 0.0]], V2, 2.0), "X contains NaN"),
        (lambda: fcm_membership([[np.inf, 0.0]], V2, 2.0), "X contains infinity"),
        (lambda: fcm_membership(X4, [[0.0, np.nan]], 2.0), "centres contains NaN"),
        (lambda: fcm_membership(X4, np.zeros((2, 3)), 2.0), "centres have 3 features but X has 2"),
        (lambda: fcm_membership(X4, V2, 1.0), "m \\(fuzziness\\) must be a finite number > 1"),
        (lambda: fcm_membership(X4, V2, "two"), "m \\(fuzziness\\) must be a real number"),
        (lambda: fcm_centres(X4, np.ones((3, 2)), 2.0), "membership must have shape \\(4, n_clusters\\)"),
        (lambda: fcm_centres(X4, np.full((4, 2), 1.5), 2.0), "membership values must lie in \\[0, 1\\]"),
        (lambda: fcm_centres(X4, np.c_[np.ones(4), np.zeros(4)], 2.0), "cluster\\(s\\) \\[1\\] have zero"),
        (lambda: fcm_centres(X4, np.full((4, 2), 0.5), 2.0, [1, 1, -1, 1]), "non-negative"),
        (lambda: fcm_centres(X4, np.full((4, 2), 0.5), 2.0, [1, 1]), "sample_weight must have shape"),
        (lambda: fcm_centres(X4, np.full((4, 2), 0.5), 2.0, np.zeros(4)), "at least one positive"),
        (lambda: fcm_objective(X4, V2, np.full((4, 3), 1 / 3), 2.0), "membership must have shape \\(4, 2\\)"),
        (lambda: paper_initial_membership([0, 1, 2], 2, 0), "y values must lie in 0..1"),
        (lambda: paper_initial_membership([0.5, 1], 2, 0), "y must hold integers"),
        (lambda: paper_initial_membership([[0, 1]], 2, 0), "y must be 1-D"),
        (lambda: paper_initial_membership([0, 1], 0, 0), "n_clusters must be an integer >= 1"),
        (lambda: class_membership(np.full((2, 3), 1 / 3), [0, 1], 2), "cluster_classes must have shape"),
        (lambda: class_membership(np.full((2, 2), 0.5), [0, 2], 2), "cluster_classes values must lie"),
    ],
)
def test_functions_reject_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize(
    ("params", "fit_args", "match"),
    [
        ({"n_clusters": 5}, {}, "n_samples=4 must be >= n_clusters=5"),
        ({"n_clusters": 0}, {}, "n_clusters must be an integer >= 1"),
        ({"n_clusters": 2.0}, {}, "n_clusters must be an integer"),
        ({"m": 1.0}, {}, "m \\(fuzziness\\) must be a finite number > 1"),
        ({"tol": -1.0}, {}, "tol must be"),
        ({"max_iter": 0}, {}, "max_iter must be an integer >= 1"),
        ({"update": "twice"}, {}, "update must be 'converge' or 'single'"),
        ({}, {"y": [0, 1, 0]}, "y must have shape \\(4,\\)"),
        ({}, {"y": [0, 1, 2, 0]}, "y values must lie in 0..1"),
        ({}, {"initial_membership": np.full((4, 3), 1 / 3)}, "initial_membership must have shape \\(4, 2\\)"),
        ({}, {"initial_membership": np.full((4, 2), 0.4)}, "rows must sum to 1"),
        ({}, {"initial_membership": np.full((4, 2), np.nan)}, "initial_membership contains NaN"),
        ({}, {"sample_weight": [1.0, np.inf, 1.0, 1.0]}, "sample_weight contains infinity"),
    ],
)
def test_fit_rejects_bad_input(params, fit_args, match):
    with pytest.raises(ValueError, match=match):
        FuzzyCMeans(**params).fit(X4, **fit_args)


def test_fit_rejects_non_finite_x_and_predict_checks_features():
    with pytest.raises(ValueError, match="X contains NaN"):
        FuzzyCMeans().fit(np.where(X4 > 6, np.nan, X4))
    model = FuzzyCMeans(random_state=0).fit(X4)
    with pytest.raises(ValueError, match="X has 3 features, but FuzzyCMeans was fitted with 2 features"):
        model.predict_membership(np.zeros((1, 3)))
