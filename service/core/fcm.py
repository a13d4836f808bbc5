"""Fuzzy c-means (FCM) clustering, §3 and §5.1 of the paper, after Bezdek et al. (1984).

The paper's symbols are kept: ``X`` holds the samples ``x_k`` (eq 4), ``centres`` the cluster
centres ``v_i`` (eq 5), ``membership`` the degrees of membership ``mu_ik`` and ``m`` the
fuzziness.  Unlike the paper (and scikit-fuzzy), arrays are laid out as in scikit-learn:
``X`` is ``(n_samples, n_features)``, ``membership`` is ``(n_samples, n_clusters)`` and
``centres`` is ``(n_clusters, n_features)``.

Stages: `paper_initial_membership` (§5.1) -> `fcm_centres` (eq 7) <-> `fcm_membership`
(eq 8) until the centres stop moving; `fcm_objective` is eq 6.  `FuzzyCMeans` wraps them as
an estimator; `class_membership` adds up several prototypes per class.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §3.3 and §5.1, eqs 4-9: fuzzy c-means, its
       memberships (eq 8) and the classifier.
.. [2] J. C. Bezdek, R. Ehrlich and W. Full, "FCM: The fuzzy c-means clustering algorithm",
       Computers & Geosciences 10(2-3), pp. 191-203, 1984.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FuzzyCMeans",
    "class_membership",
    "fcm_centres",
    "fcm_membership",
    "fcm_objective",
    "paper_initial_membership",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
Update = Literal["converge", "single"]

# Squared distances come from ||x||^2 - 2 x.v + ||v||^2 (one BLAS call).  Where the result is
# below this fraction of ||x||^2 + ||v||^2, cancellation has eaten too many digits and the
# entry is recomputed from the differences, so a sample on a centre gets exactly 0.
_CANCELLATION = 1e-6
# Rows of an initial membership must sum to 1 within this.
_ROW_SUM_ATOL = 1e-6
# Paper §5.1: each training sample starts with a membership in [0.8, 1.0) to its own class.
_PAPER_OWN_LOW, _PAPER_OWN_HIGH = 0.8, 1.0


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _as_float_2d(a: ArrayLike, name: str, *, what: str = "(n_samples, n_features)") -> FloatArray:
    """``a`` as a finite 2-D float64 array with at least one column, or ValueError."""
    raw = np.asarray(a)
    if raw.dtype.kind == "c":
        raise ValueError(f"{name} must be real, got complex dtype {raw.dtype}")
    try:
        arr = raw.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be convertible to float64 ({exc})") from None
    if arr.ndim != 2:
        hint = ""
        if arr.ndim == 1:
            hint = " (use reshape(-1, 1) for one feature or reshape(1, -1) for one sample)"
        raise ValueError(f"{name} must be a 2-D array {what}, got shape {arr.shape}{hint}")
    if arr.shape[1] == 0:
        raise ValueError(f"{name} must have at least one column, got shape {arr.shape}")
    _check_finite(arr, name)
    return arr


def _check_finite(arr: FloatArray, name: str) -> None:
    # The sum is finite iff every entry is (barring overflow, which the full check sorts out).
    if np.isfinite(arr.sum()) or np.isfinite(arr).all():
        return
    kind = "NaN" if np.isnan(arr).any() else "infinity"
    raise ValueError(f"{name} contains {kind}; all values must be finite")


def _check_m(m: float) -> float:
    try:
        m_f = float(m)
    except (TypeError, ValueError):
        raise ValueError(f"m (fuzziness) must be a real number > 1, got {m!r}") from None
    if not (np.isfinite(m_f) and m_f > 1.0):
        raise ValueError(f"m (fuzziness) must be a finite number > 1, got {m!r}")
    return m_f


def _check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_centres(centres: ArrayLike, n_features: int) -> FloatArray:
    v = _as_float_2d(centres, "centres", what="(n_clusters, n_features)")
    if v.shape[1] != n_features:
        raise ValueError(
            f"centres have {v.shape[1]} features but X has {n_features}; "
            f"expected centres of shape (n_clusters, {n_features}), got {v.shape}"
        )
    if v.shape[0] == 0:
        raise ValueError("centres must hold at least one cluster, got shape (0, n_features)")
    return v


def _check_membership(
    membership: ArrayLike, n_samples: int, n_clusters: int | None, name: str, *, rows_sum_to_one: bool
) -> FloatArray:
    u = _as_float_2d(membership, name, what="(n_samples, n_clusters)")
    expected = f"({n_samples}, {n_clusters if n_clusters is not None else 'n_clusters'})"
    if u.shape[0] != n_samples or (n_clusters is not None and u.shape[1] != n_clusters):
        raise ValueError(f"{name} must have shape {expected}, got {u.shape}")
    if u.min(initial=0.0) < 0.0 or u.max(initial=0.0) > 1.0:
        raise ValueError(f"{name} values must lie in [0, 1], got range [{u.min()}, {u.max()}]")
    if rows_sum_to_one:
        worst = np.abs(u.sum(axis=1) - 1.0).max(initial=0.0)
        if worst > _ROW_SUM_ATOL:
            raise ValueError(f"{name} rows must sum to 1 (eq 9), worst row is off by {worst:.3g}")
    return u


def _check_labels(y: ArrayLike, n_samples: int, n_labels: int, name: str) -> IntArray:
    raw = np.asarray(y)
    if raw.ndim != 1 or raw.shape[0] != n_samples:
        raise ValueError(f"{name} must have shape ({n_samples},), got {raw.shape}")
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"{name} must hold integers, got dtype {raw.dtype}")
    if raw.dtype.kind == "f" and not (np.isfinite(raw).all() and (raw == np.round(raw)).all()):
        raise ValueError(f"{name} must hold integers, got non-integral values")
    labels = raw.astype(np.intp)
    if labels.size and (labels.min() < 0 or labels.max() >= n_labels):
        raise ValueError(
            f"{name} values must lie in 0..{n_labels - 1}, got range [{labels.min()}, {labels.max()}]"
        )
    return labels


def _check_sample_weight(sample_weight: ArrayLike | None, n_samples: int) -> FloatArray | None:
    if sample_weight is None:
        return None
    raw = np.asarray(sample_weight)
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"sample_weight must be real numbers, got dtype {raw.dtype}")
    w = raw.astype(np.float64)
    if w.shape != (n_samples,):
        raise ValueError(f"sample_weight must have shape ({n_samples},), got {w.shape}")
    _check_finite(w, "sample_weight")
    if (w < 0).any():
        raise ValueError("sample_weight must be non-negative")
    if not (w > 0).any():
        raise ValueError("sample_weight must have at least one positive entry")
    return w


# --------------------------------------------------------------------------------------------
# Kernels: no validation, and memberships / distances laid out (n_clusters, n_samples) so that
# reductions over clusters run along contiguous rows (about 1.5x faster for the c = 2 case).
# --------------------------------------------------------------------------------------------


def _row_sq_norms(a: FloatArray) -> FloatArray:
    return np.einsum("ij,ij->i", a, a)


def _sq_distances(X: FloatArray, V: FloatArray, xx: FloatArray) -> FloatArray:
    """``(c, n)`` squared Euclidean distances ``||x_k - v_i||^2``; ``xx`` is ``||x_k||^2``."""
    vv = _row_sq_norms(V)[:, None]
    d2 = V @ X.T
    d2 *= -2.0
    d2 += xx
    d2 += vv
    bound = xx + vv
    bound *= _CANCELLATION
    inexact = d2 <= bound
    if np.count_nonzero(inexact):
        for i in np.flatnonzero(inexact.any(axis=1)):
            cols = np.flatnonzero(inexact[i])
            d2[i, cols] = _row_sq_norms(X[cols] - V[i])
    return d2


def _membership_from_sq_distances(d2: FloatArray, m: float) -> FloatArray:
    """Eq 8 (Bezdek's form) from ``(c, n)`` squared distances, scaled by the smallest one.

    ``mu_ik = (d_min / d_ik)^p / sum_j (d_min / d_jk)^p`` with ``p = 1 / (m - 1)`` equals
    ``1 / sum_j (d_ik / d_jk)^p`` but never divides by zero or overflows: the nearest centre
    has ratio 1, so every sum is >= 1.  A zero distance gets ratio 1 and, for the same
    sample, the other (positive) distances get ratio 0.
    """
    d2_min = d2.min(axis=0)
    ratio = np.divide(d2_min, d2, out=np.ones_like(d2), where=d2 > 0.0)
    ratio **= 1.0 / (m - 1.0)
    ratio /= ratio.sum(axis=0)
    return ratio


def _weights(membership: FloatArray, m: float, sample_weight: FloatArray | None) -> FloatArray:
    """``w_k (mu_ik)^m`` for ``(c, n)`` memberships."""
    w = membership**m
    if sample_weight is not None:
        w *= sample_weight
    return w


def _centres_from_weights(X: FloatArray, w: FloatArray) -> FloatArray:
    """Eq 7 with ``(c, n)`` weights ``w = w_k (mu_ik)^m``."""
    total = w.sum(axis=1)
    if np.count_nonzero(total <= 0.0):
        raise ValueError(
            f"cluster(s) {np.flatnonzero(total <= 0.0).tolist()} have zero total weight "
            "sum_k w_k (mu_ik)^m, so eq 7 is undefined; give every cluster some membership "
            "(and positive sample weight)"
        )
    centres: FloatArray = w @ X
    centres /= total[:, None]
    return centres


def _to_samples_first(a: FloatArray) -> FloatArray:
    """``(c, n)`` -> C-contiguous ``(n, c)``, the public layout."""
    out: FloatArray = np.ascontiguousarray(a.T)
    return out


# --------------------------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------------------------


def fcm_membership(X: ArrayLike, centres: ArrayLike, m: float) -> FloatArray:
    """Degree of membership of each sample to each cluster, eq 8 in closed form.

    ``mu_ik = 1 / sum_j (||x_k - v_i||^2 / ||x_k - v_j||^2)^(1/(m-1))`` (Bezdek et al. 1984).

    Parameters
    ----------
    X : array_like, shape (n_samples, n_features)
        Samples ``x_k`` (eq 4); finite, converted to float64.  ``n_samples`` may be 0.
    centres : array_like, shape (n_clusters, n_features)
        Cluster centres ``v_i`` (eq 5).
    m : float
        Fuzziness, ``m > 1``.

    Returns
    -------
    membership : ndarray of float64, shape (n_samples, n_clusters)
        ``mu_ik`` in [0, 1]; every row sums to 1 (eq 9).  The nearest centre gets the largest.

    Notes
    -----
    The paper prints eq 8 with the ratio inverted, ``||x_k - v_j||^2 / ||x_k - v_i||^2``,
    which would give the *nearest* centre the *smallest* membership and contradicts §3.3
    and Fig. 3; this is a printing error and Bezdek's form is implemented.

    A sample exactly on a centre has membership 1 to it and 0 to the others (if several
    centres coincide with the sample, the 1 is shared equally between them); no NaN arises.
    Squared distances use ``||x||^2 - 2 x.v + ||v||^2`` (BLAS), with entries that lose more
    than about six digits to cancellation recomputed from the differences.
    """
    x = _as_float_2d(X, "X")
    v = _check_centres(centres, x.shape[1])
    m_f = _check_m(m)
    return _to_samples_first(_membership_from_sq_distances(_sq_distances(x, v, _row_sq_norms(x)), m_f))


def fcm_centres(
    X: ArrayLike, membership: ArrayLike, m: float, sample_weight: ArrayLike | None = None
) -> FloatArray:
    """Cluster centres from memberships, eq 7.

    ``v_i = sum_k w_k (mu_ik)^m x_k / sum_k w_k (mu_ik)^m`` with sample weights ``w_k``
    (all 1 in the paper).

    Parameters
    ----------
    X : array_like, shape (n_samples, n_features)
        Samples ``x_k``.
    membership : array_like, shape (n_samples, n_clusters)
        ``mu_ik`` in [0, 1] (rows need not sum to 1 here).
    m : float
        Fuzziness, ``m > 1``.
    sample_weight : array_like, shape (n_samples,), optional
        Non-negative weights multiplying ``(mu_ik)^m``, e.g. to balance imbalanced classes.

    Returns
    -------
    centres : ndarray of float64, shape (n_clusters, n_features)

    Raises
    ------
    ValueError
        On bad shapes or values, or if a cluster has zero total weight.
    """
    x = _as_float_2d(X, "X")
    u = _check_membership(membership, x.shape[0], None, "membership", rows_sum_to_one=False)
    m_f = _check_m(m)
    w = _check_sample_weight(sample_weight, x.shape[0])
    return _centres_from_weights(x, _weights(u.T, m_f, w))


def fcm_objective(X: ArrayLike, centres: ArrayLike, membership: ArrayLike, m: float) -> float:
    """FCM objective, eq 6: ``J_m = sum_k sum_i (mu_ik)^m ||x_k - v_i||^2``.

    Parameters
    ----------
    X : array_like, shape (n_samples, n_features)
    centres : array_like, shape (n_clusters, n_features)
    membership : array_like, shape (n_samples, n_clusters)
    m : float
        Fuzziness, ``m > 1``.

    Returns
    -------
    float
        ``J_m`` in squared feature units (unweighted, as in the paper).
    """
    x = _as_float_2d(X, "X")
    v = _check_centres(centres, x.shape[1])
    u = _check_membership(membership, x.shape[0], v.shape[0], "membership", rows_sum_to_one=False)
    m_f = _check_m(m)
    return float(np.sum(u.T**m_f * _sq_distances(x, v, _row_sq_norms(x))))


def paper_initial_membership(
    y: ArrayLike, n_clusters: int, rng: np.random.Generator | int | None
) -> FloatArray:
    """Initial memberships from class labels, §5.1.

    Each sample's membership to its own class's cluster is drawn uniformly from [0.8, 1.0);
    the remainder ``1 - own`` goes to the other cluster (``n_clusters == 2``, the paper's
    human / non-human case) or is split equally among the ``n_clusters - 1`` other clusters.

    Parameters
    ----------
    y : array_like of int, shape (n_samples,)
        Class of each sample, in ``0 .. n_clusters - 1``; cluster ``i`` is seeded by class ``i``.
    n_clusters : int
        Number of clusters ``c >= 1``.
    rng : numpy.random.Generator or int or None
        Source of randomness, passed through `numpy.random.default_rng` (the global RNG is
        never used).

    Returns
    -------
    membership : ndarray of float64, shape (n_samples, n_clusters)
        Rows sum to 1 (eq 9).
    """
    c = _check_int(n_clusters, "n_clusters", 1)
    raw = np.asarray(y)
    if raw.ndim != 1:
        raise ValueError(f"y must be 1-D (n_samples,), got shape {raw.shape}")
    labels = _check_labels(raw, raw.shape[0], c, "y")
    generator = np.random.default_rng(rng)
    own = np.asarray(generator.uniform(_PAPER_OWN_LOW, _PAPER_OWN_HIGH, size=labels.shape[0]), np.float64)
    if c == 1:
        return np.ones((labels.shape[0], 1))
    u = np.repeat(((1.0 - own) / (c - 1))[:, None], c, axis=1)
    u[np.arange(labels.shape[0]), labels] = own
    return u


def class_membership(membership: ArrayLike, cluster_classes: ArrayLike, n_classes: int) -> FloatArray:
    """Per-class membership: the sum of the memberships of each class's clusters.

    Parameters
    ----------
    membership : array_like, shape (n_samples, n_clusters)
        ``mu_ik`` from `fcm_membership` or `FuzzyCMeans.predict_membership`.
    cluster_classes : array_like of int, shape (n_clusters,)
        Class of each cluster, in ``0 .. n_classes - 1`` (several prototypes per class allowed).
    n_classes : int
        Number of classes; a class without clusters gets membership 0.

    Returns
    -------
    ndarray of float64, shape (n_samples, n_classes)
        Rows sum to 1 when those of ``membership`` do.
    """
    k = _check_int(n_classes, "n_classes", 1)
    u = _as_float_2d(membership, "membership", what="(n_samples, n_clusters)")
    labels = _check_labels(cluster_classes, u.shape[1], k, "cluster_classes")
    one_hot = np.zeros((u.shape[1], k))
    one_hot[np.arange(u.shape[1]), labels] = 1.0
    out: FloatArray = u @ one_hot
    return out


# --------------------------------------------------------------------------------------------
# Estimator
# --------------------------------------------------------------------------------------------


class FuzzyCMeans:
    """Fuzzy c-means clustering (§3.1) trained as in §5.1, with a scikit-learn interface.

    Parameters
    ----------
    n_clusters : int, default 2
        Number of clusters ``c`` (the paper uses two: human and non-human).
    m : float, default 1.6
        Fuzziness, ``m > 1`` (§5.1 picks 1.6 for the shape feature).
    tol : float, default 1e-6
        ``update="converge"`` stops once no centre coordinate moves by ``tol`` or more
        (absolute, in feature units).
    max_iter : int, default 300
        Maximum number of centre updates (eq 7 evaluations).
    update : {"converge", "single"}, default "converge"
        ``"converge"`` alternates eq 7 and eq 8 until the centres converge (the paper's
        algorithm); ``"single"`` applies eq 7 once to the initial memberships.
    random_state : int, numpy.random.Generator or None
        Seeds `numpy.random.default_rng` for the initial memberships; the global RNG is unused.

    Attributes
    ----------
    cluster_centers_ : ndarray, shape (n_clusters, n_features)
        Centres ``v_i``.
    membership_ : ndarray, shape (n_samples, n_clusters)
        Eq 8 memberships of the training samples to the final centres.
    n_iter_ : int
        Number of eq 7 evaluations (1 for ``update="single"``).
    objective_ : float
        Eq 6 at ``cluster_centers_`` and ``membership_`` (unweighted).
    n_features_in_ : int
        Number of features seen in `fit`.

    Notes
    -----
    With class-seeded initial memberships cluster ``i`` starts as class ``i``'s prototype,
    but ``"converge"`` is unsupervised after that: when the classes overlap, a cluster can
    drift away from its class.  ``"single"`` keeps the class-weighted means.
    """

    def __init__(
        self,
        n_clusters: int = 2,
        *,
        m: float = 1.6,
        tol: float = 1e-6,
        max_iter: int = 300,
        update: Update = "converge",
        random_state: int | np.random.Generator | None = None,
    ) -> None:
        self.n_clusters = n_clusters
        self.m = m
        self.tol = tol
        self.max_iter = max_iter
        self.update = update
        self.random_state = random_state

    _PARAMS = ("n_clusters", "m", "tol", "max_iter", "update", "random_state")

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Hyper-parameters as a dict (scikit-learn convention)."""
        return {name: getattr(self, name) for name in self._PARAMS}

    def set_params(self, **params: Any) -> FuzzyCMeans:
        """Set hyper-parameters by name; returns ``self``."""
        for name, value in params.items():
            if name not in self._PARAMS:
                raise ValueError(f"invalid parameter {name!r} for FuzzyCMeans; valid: {self._PARAMS}")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"FuzzyCMeans({args})"

    def _checked_params(self) -> tuple[int, float, float, int]:
        c = _check_int(self.n_clusters, "n_clusters", 1)
        m = _check_m(self.m)
        try:
            tol = float(self.tol)
        except (TypeError, ValueError):
            tol = float("nan")
        if not (np.isfinite(tol) and tol >= 0.0):
            raise ValueError(f"tol must be a finite number >= 0, got {self.tol!r}")
        max_iter = _check_int(self.max_iter, "max_iter", 1)
        if self.update not in ("converge", "single"):
            raise ValueError(f"update must be 'converge' or 'single', got {self.update!r}")
        return c, m, tol, max_iter

    def fit(
        self,
        X: ArrayLike,
        y: ArrayLike | None = None,
        *,
        sample_weight: ArrayLike | None = None,
        initial_membership: ArrayLike | None = None,
    ) -> FuzzyCMeans:
        """Learn the cluster centres.

        Parameters
        ----------
        X : array_like, shape (n_samples, n_features)
            Training samples, ``n_samples >= n_clusters``.
        y : array_like of int, shape (n_samples,), optional
            Classes in ``0 .. n_clusters - 1``; seeds the memberships as in §5.1
            (`paper_initial_membership`).  Ignored if ``initial_membership`` is given.
        sample_weight : array_like, shape (n_samples,), optional
            Non-negative weights multiplying ``(mu_ik)^m`` in eq 7 (e.g. to balance classes);
            eq 8 is per sample and does not change.
        initial_membership : array_like, shape (n_samples, n_clusters), optional
            Initial ``mu_ik``, rows summing to 1.  Without it or ``y``, memberships are drawn
            from a flat Dirichlet distribution.

        Returns
        -------
        self : FuzzyCMeans
        """
        c, m, tol, max_iter = self._checked_params()
        x = _as_float_2d(X, "X")
        n = x.shape[0]
        if n < c:
            raise ValueError(f"n_samples={n} must be >= n_clusters={c}")
        w = _check_sample_weight(sample_weight, n)
        if initial_membership is not None:
            u = _check_membership(initial_membership, n, c, "initial_membership", rows_sum_to_one=True)
        elif y is not None:
            u = paper_initial_membership(_check_labels(y, n, c, "y"), c, self.random_state)
        else:
            u = np.random.default_rng(self.random_state).dirichlet(np.ones(c), size=n)

        u = np.ascontiguousarray(u.T)  # (c, n) inside the loop
        xx = _row_sq_norms(x)
        v = _centres_from_weights(x, _weights(u, m, w))
        n_iter = 1
        if self.update == "converge":
            converged = False
            while n_iter < max_iter:
                u = _membership_from_sq_distances(_sq_distances(x, v, xx), m)
                v_new = _centres_from_weights(x, _weights(u, m, w))
                n_iter += 1
                shift = np.abs(v_new - v).max()
                v = v_new
                if shift < tol:
                    converged = True
                    break
            if not converged:
                warnings.warn(
                    f"FuzzyCMeans did not converge in max_iter={max_iter} centre updates (tol={tol})",
                    RuntimeWarning,
                    stacklevel=2,
                )

        d2 = _sq_distances(x, v, xx)
        u = _membership_from_sq_distances(d2, m)
        self.cluster_centers_ = v
        self.membership_ = _to_samples_first(u)
        self.n_iter_ = n_iter
        self.objective_ = float(np.sum(u**m * d2))
        self.n_features_in_ = x.shape[1]
        return self

    def _check_fitted(self) -> FloatArray:
        centres: FloatArray | None = getattr(self, "cluster_centers_", None)
        if centres is None:
            raise ValueError("this FuzzyCMeans instance is not fitted yet; call fit first")
        return centres

    def predict_membership(self, X: ArrayLike) -> FloatArray:
        """Eq 8 memberships of new samples to the fitted centres (closed form, §3.3).

        Parameters
        ----------
        X : array_like, shape (n_samples, n_features)

        Returns
        -------
        membership : ndarray of float64, shape (n_samples, n_clusters)
        """
        centres = self._check_fitted()
        x = _as_float_2d(X, "X")
        if x.shape[1] != centres.shape[1]:
            raise ValueError(
                f"X has {x.shape[1]} features, but FuzzyCMeans was fitted with {centres.shape[1]} features"
            )
        d2 = _sq_distances(x, centres, _row_sq_norms(x))
        return _to_samples_first(_membership_from_sq_distances(d2, _check_m(self.m)))

    def predict(self, X: ArrayLike) -> IntArray:
        """Index of the cluster with the largest membership (the nearest centre)."""
        labels: IntArray = np.argmax(self.predict_membership(X), axis=1)
        return labels
