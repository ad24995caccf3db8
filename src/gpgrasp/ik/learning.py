"""The probabilistic hand inverse kinematics (paper Sec. 4.1, 6.3): a Gaussian mixture over G.

A hand's sampled self-collision-free configurations (``Hand.sample``) are encoded as
G = (Theta, L, N) (eq. 18, :mod:`gpgrasp.ik.virtual_frame`) over the joints of the contact fingers,
and a Gaussian mixture with full covariances (eqs. 19-20) is fitted by EM (scikit-learn's
``GaussianMixture``). The number of components m is chosen by the Bayesian information criterion
over a range of m (Fig. 6 b/d), optionally refined by k-fold cross-validation of the regression
error among the best few by BIC (the paper's footnote 4).

:class:`IKModel` holds the mixture in the data's own units (radians, metres, dot products) with
what the online query needs precomputed: the marginal over q = (L, N) (eq. 22), the Mahalanobis
test (eq. 21) and Gaussian mixture regression of the joints (eq. 23). It is saved as a versioned
``.npz`` of plain arrays; the built-in hands' models ship in ``gpgrasp/ik/models``.

Fitting is done on standardized data (each dimension of G scaled to unit variance), so that
scikit-learn's ``reg_covar`` means the same for joints in radians and lengths in metres; the
mixture is mapped back to the data's units exactly (an affine map of Gaussians). The BIC values
recorded are those of the standardized data (they differ from the raw data's by a constant, so
the choice of m is the same).
"""

from __future__ import annotations

import os
import shlex
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .._io import load_versioned_npz, save_versioned_npz
from .._validation import check_finite_array, check_int, check_positive
from .virtual_frame import encode, query_dim

__all__ = [
    "FEASIBLE_F",
    "IK_KIND",
    "IK_SCHEMA",
    "MODELS_DIR",
    "IKModel",
    "MixtureRegression",
    "TrainRecipe",
    "builtin_model_path",
    "contact_joint_indices",
    "fit_mixture",
    "joint_mae",
    "select_components",
    "train_ik",
    "training_data",
]

IK_KIND = "ik_model"
IK_SCHEMA = 1
MODELS_DIR = Path(__file__).with_name("models")
FEASIBLE_F = 2.0  # eq. (21)-(22): a query is feasible if some component has f_i < 2
_LOG_2PI = float(np.log(2.0 * np.pi))
_CHUNK = 32768


def contact_joint_indices(hand, fingers) -> np.ndarray:
    """Indices (into the hand's actuated vector) of the joints that move ``fingers``, sorted."""
    idx = sorted({int(i) for f in fingers for i in hand.finger_joint_indices(f)})
    return np.array(idx, dtype=int)


def _check_fingers(hand, fingers) -> tuple[str, ...]:
    if fingers is None:
        fingers = hand.contact_fingers
    if isinstance(fingers, str):
        fingers = [s.strip() for s in fingers.split(",") if s.strip()]
    fingers = tuple(fingers)
    for f in fingers:
        if f not in hand.fingers:
            raise ValueError(f"{hand.name} has no finger {f!r}; its fingers are {list(hand.fingers)}")
    if len(set(fingers)) != len(fingers):
        raise ValueError(f"fingers must be distinct, got {list(fingers)}")
    if len(fingers) < 3:
        raise ValueError(
            f"the virtual frame needs at least 3 fingers (eqs. 15-17), got {len(fingers)}: {list(fingers)}"
        )
    return fingers


def training_data(hand, samples, fingers=None) -> np.ndarray:
    """G = (Theta, L, N) (eq. 18) of ``samples`` (a ``HandSamples`` of ``hand``) for ``fingers``.

    Theta holds the joints of the contact fingers (:func:`contact_joint_indices`), L and N their
    fingertips and pad normals. Shape (n, h + k + k(k-1)/2).
    """
    fingers = _check_fingers(hand, fingers)
    if samples.hand != hand.name or tuple(samples.joint_names) != tuple(hand.joint_names):
        raise ValueError(f"samples of hand {samples.hand!r} do not fit hand {hand.name!r}")
    cols = [samples.fingers.index(f) for f in fingers]
    idx = contact_joint_indices(hand, fingers)
    return encode(samples.joints[:, idx], samples.tips[:, cols], samples.normals[:, cols])


# ----------------------------------------------------------------------------- regression
class MixtureRegression:
    """Gaussian mixture regression of outputs y on inputs x (eqs. 21-23), vectorized.

    The mixture is over (y, x): ``means`` (m, D), ``covariances`` (m, D, D), the first ``n_out``
    dimensions are y. For inputs x (B, D - n_out) it gives the conditional expectation
    E[y | x] = sum_i h_i(x) (mu_y,i + S_yx,i S_xx,i^-1 (x - mu_x,i)) with h_i the posterior of
    component i given x (eq. 23), f_i(x) = (x - mu_x,i)^T S_xx,i^-1 (x - mu_x,i) / 2 (eq. 21) and
    the log marginal density of x.
    """

    def __init__(self, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray, n_out: int):
        w = np.asarray(weights, dtype=np.float64)
        mu = np.asarray(means, dtype=np.float64)
        S = np.asarray(covariances, dtype=np.float64)
        m, D = mu.shape
        if w.shape != (m,) or S.shape != (m, D, D) or not 0 < n_out < D:
            raise ValueError(
                f"inconsistent mixture: weights {w.shape}, means {mu.shape}, covariances {S.shape}, "
                f"{n_out} outputs"
            )
        for name, a in (("weights", w), ("means", mu), ("covariances", S)):
            if not np.isfinite(a).all():
                raise ValueError(f"mixture {name} must be finite")
        if (w < 0).any() or not np.isclose(w.sum(), 1.0, atol=1e-6):
            raise ValueError(f"mixture weights must be >= 0 and sum to 1, got sum {w.sum():.6g}")
        h = n_out
        S_xx, S_yx = S[:, h:, h:], S[:, :h, h:]
        try:
            C = np.linalg.cholesky(S_xx)
        except np.linalg.LinAlgError:
            raise ValueError("a mixture component's input covariance is not positive definite") from None
        Cinv = np.linalg.solve(C, np.broadcast_to(np.eye(D - h), S_xx.shape))  # z = Cinv (x - mu_x)
        P = np.einsum("mji,mjk->mik", Cinv, Cinv)  # S_xx^-1
        self.n_out, self.n_in, self.n_components = h, D - h, m
        self._mu_y, self._mu_x, self._Cinv = mu[:, :h], mu[:, h:], Cinv
        self._A = np.einsum("mij,mjk->mik", S_yx, P)  # S_yx S_xx^-1
        log_det_half = np.log(np.diagonal(C, axis1=1, axis2=2)).sum(axis=1)
        self._log_norm = np.log(np.maximum(w, 1e-300)) - log_det_half - 0.5 * (D - h) * _LOG_2PI
        # the conditional covariance of y given x, S_yy - S_yx S_xx^-1 S_xy, for sampling
        S_c = S[:, :h, :h] - np.einsum("mij,mkj->mik", self._A, S_yx)
        S_c = 0.5 * (S_c + np.swapaxes(S_c, 1, 2))
        ev, V = np.linalg.eigh(S_c)
        self._cond_sqrt = V * np.sqrt(np.maximum(ev, 0.0))[:, None, :]  # (m, h, h): L L^T = S_c

    def _as_x(self, x) -> np.ndarray:
        a = np.asarray(x, dtype=np.float64)
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2 or a.shape[1] != self.n_in:
            raise ValueError(f"inputs must be ({self.n_in},) or (B, {self.n_in}), got {np.shape(x)}")
        return check_finite_array("inputs", a)

    def mahalanobis(self, x) -> np.ndarray:
        """f_i(x) of eq. (21) for every component, (B, m): half the squared Mahalanobis distance."""
        x = self._as_x(x)
        out = np.empty((x.shape[0], self.n_components))
        for s in range(0, x.shape[0], _CHUNK):
            d = x[s : s + _CHUNK, None, :] - self._mu_x[None]
            z = np.einsum("mij,bmj->bmi", self._Cinv, d)
            out[s : s + _CHUNK] = 0.5 * np.einsum("bmi,bmi->bm", z, z)
        return out

    def condition(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(E[y | x] (B, n_out), min_i f_i(x) (B,), log p(x) (B,))`` (eqs. 21-23)."""
        x = self._as_x(x)
        B = x.shape[0]
        y, f_min, logp = np.empty((B, self.n_out)), np.empty(B), np.empty(B)
        for s in range(0, B, _CHUNK):
            sl = slice(s, min(s + _CHUNK, B))
            d = x[sl, None, :] - self._mu_x[None]  # (b, m, n_in)
            z = np.einsum("mij,bmj->bmi", self._Cinv, d)
            f = 0.5 * np.einsum("bmi,bmi->bm", z, z)  # eq. (21)
            logn = self._log_norm - f  # log pi_i N(x | mu_x,i, S_xx,i)
            top = logn.max(axis=1, keepdims=True)
            e = np.exp(logn - top)
            tot = e.sum(axis=1, keepdims=True)
            resp = e / tot  # h_i of eq. (23)
            cond = self._mu_y[None] + np.einsum("mhp,bmp->bmh", self._A, d)
            y[sl] = np.einsum("bm,bmh->bh", resp, cond)  # eq. (23)
            f_min[sl] = f.min(axis=1)
            logp[sl] = (top + np.log(tot))[:, 0]
        return y, f_min, logp

    def sample(self, x, n: int, rng) -> np.ndarray:
        """``n`` draws (n, n_out) of y from the conditional mixture p(y | x) of one input ``x``.

        p(y | x) = sum_i h_i(x) N(y | mu_y,i + S_yx,i S_xx,i^-1 (x - mu_x,i), S_y|x,i): the
        distribution whose mean eq. (23) gives. A component is drawn by its posterior h_i, then
        y from its conditional Gaussian. ``rng`` is a ``numpy.random.Generator``.
        """
        x = self._as_x(x)
        if x.shape[0] != 1:
            raise ValueError(f"sample takes one input, got {x.shape[0]}")
        n = check_int("n", n, minimum=0)
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {rng!r}")
        d = x[0][None, :] - self._mu_x  # (m, n_in)
        z = np.einsum("mij,mj->mi", self._Cinv, d)
        logn = self._log_norm - 0.5 * np.einsum("mi,mi->m", z, z)
        resp = np.exp(logn - logn.max())
        resp /= resp.sum()
        comp = rng.choice(self.n_components, size=n, p=resp)
        mean = self._mu_y[comp] + np.einsum("nhp,np->nh", self._A[comp], d[comp])
        return mean + np.einsum("nij,nj->ni", self._cond_sqrt[comp], rng.standard_normal((n, self.n_out)))


# ----------------------------------------------------------------------------- the model
@dataclass(frozen=True, eq=False)
class IKModel:
    """A Gaussian mixture over G = (Theta, L, N) of one hand and finger set, with its queries.

    ``weights`` (m,), ``means`` (m, D) and ``covariances`` (m, D, D) are in the data's units;
    the first ``h = len(joint_index)`` dimensions are the joints ``joint_index`` of the hand's
    actuated vector (names ``joint_names``), then L (k) and N (k(k-1)/2) of ``fingers``.
    ``meta`` holds the provenance (command, seed, data sizes, BIC curve, held-out errors).
    """

    hand: str
    fingers: tuple[str, ...]
    joint_names: tuple[str, ...]
    joint_index: np.ndarray
    joint_limits: np.ndarray
    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        m, D = self.means.shape
        h, k = len(self.joint_index), len(self.fingers)
        if (
            self.weights.shape != (m,)
            or self.covariances.shape != (m, D, D)
            or D != h + query_dim(k)
            or self.joint_limits.shape != (h, 2)
            or len(self.joint_names) != h
        ):
            raise ValueError(
                f"inconsistent IK model: {m} components of dimension {D}, {h} joints, {k} fingers "
                f"(expected dimension {h + query_dim(k)})"
            )
        # the query's marginal (eq. 22) and the regression (eq. 23), precomputed
        object.__setattr__(self, "_gmr", MixtureRegression(self.weights, self.means, self.covariances, h))

    # -- sizes --------------------------------------------------------------------------
    @property
    def n_components(self) -> int:
        return int(self.weights.shape[0])

    @property
    def k(self) -> int:
        """Number of contacts (fingers)."""
        return len(self.fingers)

    @property
    def q_dim(self) -> int:
        return query_dim(self.k)

    # -- queries ------------------------------------------------------------------------
    def _as_q(self, q) -> np.ndarray:
        a = np.asarray(q, dtype=np.float64)
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2 or a.shape[1] != self.q_dim:
            raise ValueError(
                f"q must be ({self.q_dim},) or (B, {self.q_dim}) for {self.k} contacts, got {np.shape(q)}"
            )
        return a

    def mahalanobis(self, q) -> np.ndarray:
        """f_i(q) of eq. (21) for every component, (B, m)."""
        return self._gmr.mahalanobis(self._as_q(q))

    def query(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joints, smallest f_i and log density of the queries ``q`` (B, |q|).

        Returns ``joints`` (B, h) by Gaussian mixture regression, the expectation of
        p(Theta | L, N) (eq. 23); ``f_min`` (B,) the smallest f_i of eq. (21) (feasible below
        2, :data:`FEASIBLE_F`); ``log_density`` (B,) the log of the mixture's marginal density of
        q (eq. 19 over (L, N)). The joints are not clipped into the limits.
        """
        return self._gmr.condition(self._as_q(q))

    def predict(self, q) -> np.ndarray:
        """Joints (B, h) by Gaussian mixture regression (eq. 23)."""
        return self.query(q)[0]

    def sample_joints(self, q, n: int, rng) -> np.ndarray:
        """``n`` joint vectors (n, h) drawn from p(Theta | L, N) at one query ``q`` (|q|,), the
        conditional mixture whose expectation is eq. (23) (see :meth:`MixtureRegression.sample`);
        not clipped into the limits."""
        return self._gmr.sample(self._as_q(q), n, rng)

    def feasible(self, q) -> np.ndarray:
        """(B,) True where some component has f_i < 2 (eqs. 21-22)."""
        return self.query(q)[1] < FEASIBLE_F

    @property
    def grasp_like(self):
        """The grasp-like test the training data passed (a ``GraspLike``), None if uniform."""
        s = self.meta.get("sampling") or {}
        if s.get("kind") != "grasp-like":
            return None
        from ..hands.grasp_like import GraspLike

        return GraspLike.from_dict(s["test"])

    # -- hand ---------------------------------------------------------------------------
    def check_hand(self, hand) -> None:
        """Raise unless this model was trained for ``hand`` (same name, joints and fingers)."""
        if hand.name != self.hand:
            raise ValueError(f"the IK model is for hand {self.hand!r}, not {hand.name!r}")
        names = tuple(hand.joint_names[i] for i in self.joint_index if i < hand.dof)
        if len(names) != len(self.joint_index) or names != self.joint_names:
            raise ValueError(
                f"the IK model's joints {list(self.joint_names)} do not match hand {hand.name!r}'s "
                f"joints {list(hand.joint_names)}"
            )
        missing = [f for f in self.fingers if f not in hand.fingers]
        if missing:
            raise ValueError(f"the IK model's fingers {missing} are not fingers of hand {hand.name!r}")
        if not np.allclose(hand.joint_limits[self.joint_index], self.joint_limits, atol=1e-9):
            raise ValueError(
                f"the IK model was trained with other joint limits than hand {hand.name!r} has now; "
                "retrain it with gpgrasp train-ik"
            )

    # -- files --------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write a versioned ``.npz`` (kind ``ik_model``; plain arrays, atomically)."""
        meta = dict(self.meta)
        meta.update(hand=self.hand, fingers=list(self.fingers), joint_names=list(self.joint_names))
        arrays = {
            "weights": self.weights,
            "means": self.means,
            "covariances": self.covariances,
            "joint_index": self.joint_index,
            "joint_limits": self.joint_limits,
        }
        for key, val in self.meta.get("_arrays", {}).items():
            arrays[key] = np.asarray(val)
        meta.pop("_arrays", None)
        save_versioned_npz(path, IK_KIND, IK_SCHEMA, arrays, meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> IKModel:
        """Read a model written by :meth:`save`; a clear ``ValueError`` if it is not one."""
        arrays, meta = load_versioned_npz(path, IK_KIND, IK_SCHEMA)
        need = ("weights", "means", "covariances", "joint_index", "joint_limits")
        missing = [k for k in need if k not in arrays]
        if missing or not {"hand", "fingers", "joint_names"} <= set(meta):
            raise ValueError(f"{path} is not a complete IK model (missing {missing or 'hand/fingers'})")
        extra = {k: v for k, v in arrays.items() if k not in need}
        if extra:
            meta["_arrays"] = extra
        try:
            return cls(
                hand=str(meta.pop("hand")),
                fingers=tuple(meta.pop("fingers")),
                joint_names=tuple(meta.pop("joint_names")),
                joint_index=np.asarray(arrays["joint_index"], dtype=int),
                joint_limits=np.asarray(arrays["joint_limits"], dtype=np.float64),
                weights=np.asarray(arrays["weights"], dtype=np.float64),
                means=np.asarray(arrays["means"], dtype=np.float64),
                covariances=np.asarray(arrays["covariances"], dtype=np.float64),
                meta=meta,
            )
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def for_hand(cls, hand, fingers=None) -> IKModel:
        """The built-in model shipped for ``hand`` (a ``Hand``) and ``fingers`` (default: its
        contact fingers)."""
        fingers = _check_fingers(hand, fingers)
        path = builtin_model_path(hand.name, fingers)
        if path is None or not path.is_file():
            raise ValueError(
                f"no built-in IK model for hand {hand.name!r} with fingers {list(fingers)}: train one with "
                f"'gpgrasp train-ik --hand {hand.name} --out IK.npz' and pass it (--ik IK.npz)"
            )
        model = cls.load(path)
        if model.fingers != fingers:
            raise ValueError(
                f"built-in IK model {path} is for fingers {list(model.fingers)}, not {list(fingers)}"
            )
        model.check_hand(hand)
        return model

    def summary(self) -> dict:
        """A JSON-ready description (no arrays)."""
        keep = (
            "command",
            "seed",
            "samples",
            "sampling",
            "n_train",
            "n_test",
            "components",
            "mae_rad",
            "seconds",
        )
        return {
            "hand": self.hand,
            "fingers": list(self.fingers),
            "joints": list(self.joint_names),
            "n_components": self.n_components,
            **{k: self.meta[k] for k in keep if k in self.meta},
        }


def builtin_model_path(hand_name: str, fingers) -> Path | None:
    """Where the shipped model of a built-in hand and finger set lives (None if none is planned)."""
    from ..hands.hand import BUILTIN_HANDS
    from ..hands.hand import MODELS_DIR as HAND_MODELS
    from ..hands.spec import load_spec

    if hand_name not in BUILTIN_HANDS:
        return None
    default = tuple(load_spec(HAND_MODELS / f"{hand_name}.toml").contact_fingers)
    if tuple(fingers) == default:
        return MODELS_DIR / f"{hand_name}.npz"
    return MODELS_DIR / f"{hand_name}-{'-'.join(fingers)}.npz"


# ----------------------------------------------------------------------------- fitting
def _standardize(G: np.ndarray):
    mean = G.mean(axis=0)
    scale = G.std(axis=0)
    scale[scale < 1e-12] = 1.0
    return (G - mean) / scale, mean, scale


def fit_mixture(
    Z: np.ndarray,
    m: int,
    seed: int,
    *,
    reg_covar: float = 1e-6,
    tol: float = 1e-3,
    max_iter: int = 300,
    init=None,
    progress=None,
):
    """EM fit of an m-component full-covariance mixture to ``Z`` (n, D) with scikit-learn.

    ``init`` optionally holds ``(weights, means, covariances)`` to start from (the warm start of a
    fit on more data). ``progress(iterations_done)`` is called every 10 iterations. Returns the
    fitted ``GaussianMixture``. Single-threaded BLAS: on a shared 2-core machine the multithreaded
    small matrix products of scikit-learn's EM run several times slower.
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture
    from threadpoolctl import threadpool_limits

    kw = {"covariance_type": "full", "reg_covar": reg_covar, "tol": tol, "random_state": seed}
    if init is not None:
        w, mu, S = init
        prec = np.linalg.inv(S + reg_covar * np.eye(S.shape[1]))
        kw.update(weights_init=w / w.sum(), means_init=mu, precisions_init=prec)
    step = 10 if progress is not None else max_iter
    gm = GaussianMixture(m, max_iter=step, warm_start=True, **kw)
    done = 0
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        while True:
            gm.max_iter = min(step, max_iter - done)
            gm.fit(Z)
            done += gm.n_iter_
            if progress is not None:
                progress(done)
            if gm.converged_ or done >= max_iter:
                break
    gm.n_iter_total_ = done
    return gm


def select_components(
    Z: np.ndarray, grid, seed: int, *, reg_covar: float = 1e-6, progress: bool = False, desc: str = "BIC"
) -> tuple[dict[int, float], dict[int, object]]:
    """Fit a mixture of every m in ``grid`` to ``Z``; ``({m: BIC}, {m: fitted mixture})``.

    The BIC is scikit-learn's, -2 log L + p log n with p the free parameters (Fig. 6 b/d).
    """
    from tqdm import tqdm

    bic, fits = {}, {}
    bar = tqdm(list(grid), desc=desc, unit="fit", disable=not progress)
    for m in bar:
        bar.set_postfix(m=m)
        gm = fit_mixture(Z, int(m), seed, reg_covar=reg_covar)
        fits[int(m)] = gm
        bic[int(m)] = float(gm.bic(Z))
    bar.close()
    return bic, fits


def _to_units(gm, mean: np.ndarray, scale: np.ndarray):
    """The standardized mixture mapped back to the data's units (exact affine map)."""
    w = gm.weights_.copy()
    mu = gm.means_ * scale + mean
    S = gm.covariances_ * scale[None, :, None] * scale[None, None, :]
    return w, mu, S


def joint_mae(model: IKModel, G: np.ndarray, parts: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Mean absolute joint error (h,) of GMR (clipped into the limits) on G, and its spread.

    The spread is the standard deviation of the MAE over ``parts`` disjoint parts of G.
    """
    h = len(model.joint_index)
    pred = np.clip(model.predict(G[:, h:]), model.joint_limits[:, 0], model.joint_limits[:, 1])
    err = np.abs(pred - G[:, :h])
    per = np.array([e.mean(axis=0) for e in np.array_split(err, parts)]) if len(err) >= parts else err
    return err.mean(axis=0), per.std(axis=0)


DEFAULT_M_GRID = (5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60)


@dataclass(frozen=True)
class TrainRecipe:
    """How an IK model is trained (paper Sec. 6.3); recorded in the model as ``meta["recipe"]``.

    ``samples`` self-collision-free configurations are drawn with ``hand.sample`` from
    ``numpy.random.default_rng(seed)``; the first ``train_fraction`` of them train, the rest test
    (the paper: 10^6 samples, 4 x 10^5 train, 6 x 10^5 test). ``components``: m, or ``"auto"``,
    the smallest BIC over ``m_grid`` fitted on the first ``bic_samples`` training configurations
    (then, with ``cv_folds`` >= 2, the ``cv_candidates`` best by BIC compared by ``cv_folds``-fold
    cross-validation of the joint error on those samples). ``fit_samples``: training
    configurations of the final EM fit (default all; it starts from the BIC fit of the chosen m
    when there is one). ``reg_covar``: scikit-learn's covariance regularization (on the
    standardized data). ``fingers``: the fingers the model places (default: the hand's contact
    fingers). ``grasp_like``: draw grasp-like configurations only
    (:class:`~gpgrasp.hands.grasp_like.GraspLike`: the contact fingers' pads face each other, the
    fingertips span an object's size), the guided sampling the paper's Sec. 6.3 suggests; the held-out
    test set comes from the same distribution.
    """

    samples: int = 1_000_000
    train_fraction: float = 0.4
    components: int | str = "auto"
    m_grid: tuple = DEFAULT_M_GRID
    bic_samples: int = 20_000
    fit_samples: int | None = None
    cv_folds: int = 0
    cv_candidates: int = 3
    reg_covar: float = 1e-6
    seed: int = 0
    fingers: tuple | None = None
    grasp_like: object | None = None


@dataclass(frozen=True)
class _Plan:
    """A recipe checked against its hand, with the sizes it implies."""

    fingers: tuple
    samples: int
    n_train: int
    components: int | str
    grid: list
    bic_samples: int
    fit_n: int
    cv_folds: int
    grasp_like: object | None


def _check_recipe(hand, r: TrainRecipe) -> _Plan:
    """Every field of ``r`` checked (a ValueError naming it), the split and the grid settled."""
    fingers = _check_fingers(hand, r.fingers)
    samples = check_int("samples", r.samples, minimum=20)
    check_positive("train_fraction", r.train_fraction)
    if not r.train_fraction < 1:
        raise ValueError(f"train_fraction must be < 1, got {r.train_fraction}")
    n_train = round(samples * r.train_fraction)
    if n_train < 10 or samples - n_train < 10:
        raise ValueError(f"{samples} samples split {r.train_fraction:g} leave too few to train or test")
    components = r.components if r.components == "auto" else check_int("components", r.components, minimum=1)
    grid = sorted({check_int("m_grid entry", m, minimum=1) for m in r.m_grid})
    bic_samples = min(check_int("bic_samples", r.bic_samples, minimum=10), n_train)
    fit_n = (
        n_train
        if r.fit_samples is None
        else min(check_int("fit_samples", r.fit_samples, minimum=10), n_train)
    )
    cv_folds = check_int("cv_folds", r.cv_folds, minimum=0)
    if cv_folds == 1:
        raise ValueError("cv_folds must be 0 (off) or >= 2")
    check_positive("reg_covar", r.reg_covar)
    grid = [m for m in grid if m * 2 <= bic_samples] or [min(grid)]
    grasp_like = r.grasp_like
    if grasp_like is not None:
        from ..hands.grasp_like import GraspLike

        if not isinstance(grasp_like, GraspLike):
            raise ValueError(f"grasp_like must be a GraspLike, got {grasp_like!r}")
        if grasp_like.fingers is None:  # the other fields stay as given
            grasp_like = replace(grasp_like, fingers=tuple(fingers))
    return _Plan(fingers, samples, n_train, components, grid, bic_samples, fit_n, cv_folds, grasp_like)


def _draw_samples(hand, r: TrainRecipe, plan: _Plan, data, progress: bool):
    """The recipe's samples (drawn, or ``data`` checked against the recipe) and their sampling record."""
    if data is None:
        data = hand.sample(
            plan.samples, np.random.default_rng(r.seed), progress=progress, grasp_like=plan.grasp_like
        )
    elif len(data) != plan.samples:
        raise ValueError(f"data holds {len(data)} samples, not {plan.samples}")
    elif plan.grasp_like is not None and data.meta.get("grasp_like") != plan.grasp_like.to_dict():
        raise ValueError(
            f"data were not drawn with the grasp-like test {plan.grasp_like.to_dict()} "
            f"(their meta: {data.meta.get('grasp_like')})"
        )
    sampling = {"kind": "uniform", "self_collision_free": True}
    if data.meta.get("grasp_like") is not None:
        sampling = {
            "kind": "grasp-like",
            "self_collision_free": True,
            "test": data.meta["grasp_like"],
            "passed_fraction": data.meta.get("grasp_like_fraction"),
        }
    return data, sampling


def _choose_components(Z_bic, G_bic, make, r: TrainRecipe, plan: _Plan, progress: bool, name: str):
    """m by BIC over the grid (Fig. 6 b/d), then optionally by cross-validation among the best;
    returns ``(m, bic, bic_fits, cv, bic_seconds, cv_seconds)``."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    bic_fits: dict[int, object] = {}
    bic: dict[int, float] = {}
    chosen = plan.components
    if plan.components == "auto":
        bic, bic_fits = select_components(
            Z_bic, plan.grid, r.seed, reg_covar=r.reg_covar, progress=progress, desc=f"BIC {name}"
        )
        ranked = sorted(bic, key=bic.get)
        chosen = ranked[0]
    t_bic = time.perf_counter() - t0
    t0 = time.perf_counter()
    cv = {}
    if plan.components == "auto" and plan.cv_folds >= 2:
        n = len(Z_bic)
        cands = ranked[: max(1, r.cv_candidates)]
        folds = np.array_split(np.arange(n), plan.cv_folds)
        bar = tqdm(total=len(cands) * plan.cv_folds, desc="cross-validation", disable=not progress)
        for m in cands:
            errs = []
            for f in folds:
                keep = np.setdiff1d(np.arange(n), f)
                gm = fit_mixture(Z_bic[keep], m, r.seed, reg_covar=r.reg_covar)
                errs.append(joint_mae(make(gm), G_bic[f], parts=1)[0].mean())
                bar.update(1)
            cv[m] = float(np.mean(errs))
        bar.close()
        chosen = min(cv, key=cv.get)
    return chosen, bic, bic_fits, cv, t_bic, time.perf_counter() - t0


def _final_fit(Z_all, chosen: int, bic_fits: dict, r: TrainRecipe, plan: _Plan, progress: bool):
    """The EM fit of m = ``chosen`` on the training set, from the BIC fit where there is one."""
    from tqdm import tqdm

    init = None
    if chosen in bic_fits and plan.fit_n > plan.bic_samples:
        g0 = bic_fits[chosen]
        init = (g0.weights_, g0.means_, g0.covariances_)
    if chosen in bic_fits and plan.fit_n <= plan.bic_samples:
        gm = bic_fits[chosen]
        gm.n_iter_total_ = getattr(gm, "n_iter_total_", gm.n_iter_)
        return gm
    bar = tqdm(desc=f"EM m={chosen} on {plan.fit_n}", unit="iter", disable=not progress)

    def tick(done):
        bar.update(done - bar.n)

    gm = fit_mixture(Z_all[: plan.fit_n], chosen, r.seed, reg_covar=r.reg_covar, init=init, progress=tick)
    bar.close()
    return gm


def train_ik(
    hand,
    recipe: TrainRecipe | None = None,
    *,
    progress: bool = True,
    command: str | None = None,
    data=None,
) -> IKModel:
    """Train the hand IK mixture of ``hand`` by ``recipe`` (:class:`TrainRecipe`; paper Sec. 6.3).

    ``command`` (the command line that made the model) is recorded in its metadata; ``data``
    (:class:`~gpgrasp.hands.samples.HandSamples`) are used instead of drawing samples (the
    recipe's ``samples`` and ``seed`` are then recorded as given, for provenance; a
    ``grasp_like`` test recorded in their meta is taken over).
    """
    from .. import __version__

    r = recipe or TrainRecipe()
    t_start = time.perf_counter()
    plan = _check_recipe(hand, r)
    t0 = time.perf_counter()
    data, sampling = _draw_samples(hand, r, plan, data, progress)
    t_sample = time.perf_counter() - t0
    G = training_data(hand, data, plan.fingers)
    G_train, G_test = G[: plan.n_train], G[plan.n_train :]
    Z_all, mean, scale = _standardize(G_train)
    idx = contact_joint_indices(hand, plan.fingers)
    names = tuple(hand.joint_names[i] for i in idx)
    limits = hand.joint_limits[idx].copy()

    def make(gm, meta=None) -> IKModel:
        w, mu, S = _to_units(gm, mean, scale)
        return IKModel(hand.name, plan.fingers, names, idx, limits, w, mu, S, meta or {})

    b = plan.bic_samples
    chosen, bic, bic_fits, cv, t_bic, t_cv = _choose_components(
        Z_all[:b], G_train[:b], make, r, plan, progress, hand.name
    )
    t0 = time.perf_counter()
    gm = _final_fit(Z_all, chosen, bic_fits, r, plan, progress)
    t_fit = time.perf_counter() - t0
    model = make(gm)
    mae, mae_spread = joint_mae(model, G_test)
    recipe_rec = {
        "samples": plan.samples,
        "train_fraction": r.train_fraction,
        "components": plan.components,
        "m_grid": list(plan.grid),
        "bic_samples": plan.bic_samples,
        "fit_samples": r.fit_samples,
        "cv_folds": plan.cv_folds,
        "cv_candidates": r.cv_candidates,
        "reg_covar": r.reg_covar,
        "seed": r.seed,
        "fingers": list(plan.fingers),
        "grasp_like": None if plan.grasp_like is None else plan.grasp_like.to_dict(),
    }
    meta = {
        "gpgrasp_version": __version__,
        "command": command,
        "recipe": recipe_rec,
        "seed": r.seed,
        "samples": plan.samples,
        "n_train": plan.n_train,
        "n_test": plan.samples - plan.n_train,
        "split": f"first {plan.n_train} train, last {plan.samples - plan.n_train} test",
        "fit_samples": plan.fit_n,
        "components": chosen,
        "bic": {str(m): v for m, v in bic.items()},
        "bic_samples": plan.bic_samples if bic else 0,
        "cv_mae_rad": {str(m): v for m, v in cv.items()},
        "mae_rad": dict(zip(names, mae.tolist(), strict=True)),
        "mae_spread_rad": dict(zip(names, mae_spread.tolist(), strict=True)),
        "mae_mean_rad": float(mae.mean()),
        "em_iterations": int(getattr(gm, "n_iter_total_", gm.n_iter_)),
        "em_converged": bool(gm.converged_),
        "standardization": {"mean": mean.tolist(), "scale": scale.tolist()},
        "rejected_fraction": data.rejected_fraction,
        "sampling": sampling,
        "seconds": {
            "total": time.perf_counter() - t_start,
            "sampling": t_sample,
            "bic": t_bic,
            "cross_validation": t_cv,
            "final_fit": t_fit,
        },
    }
    return IKModel(
        hand.name, plan.fingers, names, idx, limits, model.weights, model.means, model.covariances, meta
    )


def command_line(argv) -> str:
    """The ``gpgrasp`` command line of ``argv`` (shell-quoted), as recorded in a model."""
    return "gpgrasp " + " ".join(shlex.quote(str(a)) for a in argv)
