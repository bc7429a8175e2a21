"""The ``Segmenter`` interface shared by every segmenter of probseg.

A segmenter finds the interior boundaries of trajectories::

    seg = get_segmenter("zvc").fit(X_train, boundaries_train, dt=0.01)
    pred = seg.predict(X_test)          # list of sorted int arrays, 0 < b < T

Output format (checked by the contract tests for every registered segmenter):
``predict`` returns one ``int64`` array per input trajectory holding sorted,
unique interior indices ``0 < b < T``; index ``b`` is the first sample of a new
segment. ``predict_proba`` (when ``has_proba``) returns one ``(T,)`` float
array per trajectory with the probability that a segment starts at each
sample. ``predict_labels`` (when ``has_labels``) returns one list of
``len(boundaries) + 1`` primitive names per trajectory.

Subclasses implement ``_fit``, ``_predict`` and optionally ``_predict_proba``,
``_predict_labels``; the public methods check the input once (list of
``(T, D)`` arrays or a :class:`~probseg.data.SegmentationDataset`, finite
values, DoF count, minimum length, ``dt``) and hand clean float64 arrays to
the private ones. Settings are plain keyword arguments of ``__init__`` stored
unchanged; learned state ends in ``_``.

Saved models are ``.npz`` files without pickle: the settings and JSON-able
learned attributes as JSON, arrays as arrays; subclasses with other state
(e.g. network weights) extend :meth:`Segmenter._get_state` /
:meth:`Segmenter._set_state`.
"""

from __future__ import annotations

import abc
import importlib
import importlib.metadata
import importlib.util
import inspect
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from .._io import load_npz, save_npz
from .._validation import as_boundaries, as_trajectory, as_trajectory_list, seconds_to_samples
from ..gaps import NanPolicy
from ..signal import peaks_to_boundaries, resample, select_spaced

_RAISE = NanPolicy()

__all__ = [
    "Segmenter",
    "NotFittedError",
    "peaks_to_boundaries",
    "register",
    "get_segmenter",
    "segmenter_class",
    "resolve_segmenter",
    "segmenter_families",
    "available_segmenters",
    "resample",
    "select_spaced",
]

FORMAT = "probseg.Segmenter"
SCHEMA_VERSION = 1


class NotFittedError(ValueError):
    """A segmenter was used before ``fit``."""


# --------------------------------------------------------------- registry
#: entry-point group through which installed packages add segmenters
#: (``[project.entry-points."probseg.segmenters"]`` in their ``pyproject.toml``;
#: the classic detectors of ``baselines`` are registered this way)
ENTRY_POINT_GROUP = "probseg.segmenters"
#: entry-point group of segmenter *families*: ``NAME = "module:function"``
#: makes ``NAME:Member`` a segmenter spec (for example ``aeon:HMMSegmenter``);
#: ``function(member)`` returns ``(Segmenter subclass, fixed settings)``
FAMILY_GROUP = "probseg.segmenter_families"

# name -> "module:Class"; classes are imported on first use so that heavy
# optional dependencies (torch, pyro, claspy) load only when needed. probseg's
# own segmenters are listed here; other packages register through the entry
# points above or with :func:`register`.
_REGISTRY: dict[str, str] = {
    "neural": "probseg.segmenters.neural:NeuralSegmenter",
    "em_hsmm": "probseg.segmenters.em_hsmm:EMHSMMSegmenter",
    "em_stationary": "probseg.segmenters.em_hsmm.stationary:StationaryHSMMSegmenter",
    "em_changepoint": "probseg.segmenters.em_hsmm.changepoint:ChangepointHSMMSegmenter",
    "neural_pretrained": "probseg.segmenters.neural.pretrained:ZeroShotSegmenter",
    "neural_calibrated": "probseg.segmenters.neural.pretrained:CalibratedSegmenter",
    "neural_finetuned": "probseg.segmenters.neural.pretrained.finetune:FineTunedSegmenter",
    "neural_selftrained": "probseg.segmenters.neural.pretrained.finetune:SelfTrainedSegmenter",
    "closed_loop": "probseg.segmenters.closed_loop:ClosedLoopSegmenter",
}

#: class paths written into model files by earlier versions -> where the class lives now
MOVED: dict[str, str] = {
    "baselines.em_hsmm:EMHSMMSegmenter": "probseg.segmenters.em_hsmm:EMHSMMSegmenter",
    "baselines.em_hsmm.segmenter:EMHSMMSegmenter": "probseg.segmenters.em_hsmm:EMHSMMSegmenter",
}

_entry_points_read = False


def _registry() -> dict[str, str]:
    """The registry, with the installed entry points read once (an explicit
    :func:`register` or a built-in name wins over an entry point of the same name)."""
    global _entry_points_read
    if not _entry_points_read:
        _entry_points_read = True
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            _REGISTRY.setdefault(ep.name, ep.value)
    return _REGISTRY


def register(name: str):
    """Class decorator registering a segmenter under ``name``."""

    def deco(cls):
        _REGISTRY[name] = f"{cls.__module__}:{cls.__qualname__}"
        return cls

    return deco


def available_segmenters() -> list[str]:
    """Names of the registered segmenters whose modules can be imported."""
    out = []
    reg = _registry()
    for name in sorted(reg):
        module = reg[name].split(":")[0]
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):  # a missing parent package
            found = False
        if found:
            out.append(name)
    return out


def _family(spec: str):
    """``(function, member)`` when ``spec`` is ``FAMILY:Member`` of an installed family."""
    prefix, colon, member = spec.partition(":")
    if not colon or not prefix or "." in prefix:
        return None
    for ep in importlib.metadata.entry_points(group=FAMILY_GROUP):
        if ep.name == prefix:
            if not member:
                raise KeyError(f"segmenter {spec!r}: name a member of the {prefix!r} family")
            try:
                return ep.load(), member
            except ImportError as exc:
                raise KeyError(
                    f"segmenter {spec!r}: cannot load family {prefix!r} ({exc})"
                ) from None
    return None


def _in_family(cls_path: str) -> bool:
    """A class path inside the module of an installed family."""
    module = cls_path.partition(":")[0]
    for ep in importlib.metadata.entry_points(group=FAMILY_GROUP):
        if module.startswith(ep.value.partition(":")[0]):
            return True
    return False


def segmenter_families() -> list[str]:
    """Names of the installed segmenter families (``NAME:Member`` specs)."""
    return sorted({ep.name for ep in importlib.metadata.entry_points(group=FAMILY_GROUP)})


def resolve_segmenter(spec: str) -> tuple[type[Segmenter], dict]:
    """The class of a spec and the settings the spec itself fixes.

    A spec is a registered name, a ``module:Class`` path, or
    ``FAMILY:Member`` of an installed family (:data:`FAMILY_GROUP`), whose
    member is one class with a fixed setting (``aeon:HMMSegmenter`` is
    ``AeonSegmenter(estimator="HMMSegmenter")``).
    """
    fam = _family(spec) if spec not in _registry() else None
    if fam is not None:
        func, member = fam
        cls, fixed = func(member)
        if not (isinstance(cls, type) and issubclass(cls, Segmenter)):
            raise KeyError(f"segmenter {spec!r}: the family gave {cls!r}, not a Segmenter")
        return cls, dict(fixed)
    return segmenter_class(spec), {}


def segmenter_class(spec: str) -> type[Segmenter]:
    """Resolve a registered name, a ``module:Class`` path or a ``FAMILY:Member``
    spec to a Segmenter class (for a family member, see :func:`resolve_segmenter`
    for the settings the spec fixes)."""
    reg = _registry()
    if spec not in reg:
        fam = _family(spec)
        if fam is not None:
            return resolve_segmenter(spec)[0]
    path = reg.get(spec, spec)
    path = MOVED.get(path, path)
    if ":" not in path:
        raise KeyError(
            f"unknown segmenter {spec!r}; registered: {', '.join(sorted(reg))} "
            "(or give module:Class)"
        )
    module, _, qual = path.partition(":")
    try:
        obj: Any = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise KeyError(f"segmenter {spec!r}: cannot import module {module!r} ({exc})") from None
    for part in qual.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise KeyError(f"segmenter {spec!r}: module {module!r} has no {qual!r}")
    if not (isinstance(obj, type) and issubclass(obj, Segmenter)):
        raise KeyError(f"segmenter {spec!r}: {path} is not a Segmenter subclass")
    return obj


def get_segmenter(spec: str, **params) -> Segmenter:
    """Instantiate a segmenter from a registered name, ``module:Class`` or
    ``FAMILY:Member`` (``params`` override what the spec fixes)."""
    cls, fixed = resolve_segmenter(spec)
    return cls(**{**fixed, **params})


# ------------------------------------------------------------ helpers
def checked_boundaries(X, boundaries, need="boundaries must hold one array per trajectory"):
    """One validated boundary array per trajectory of ``X`` (``need`` opens the error)."""
    n = 0 if boundaries is None else len(boundaries)
    if boundaries is None or n != len(X):
        raise ValueError(f"{need}: {len(X)} trajectories, {n} boundary arrays")
    return [
        as_boundaries(b, len(x), f"boundaries[{i}]")
        for i, (x, b) in enumerate(zip(X, boundaries, strict=True))
    ]


def _raise_if_data_set(path) -> None:
    """Name the file's real kind when a data set is given where a model is expected."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            fmt = str(npz["format"]) if "format" in npz.files else None
    except Exception:  # unreadable: the caller's error stands
        return
    if fmt is not None:
        raise ValueError(f"{path}: is a {fmt!r} file (data), not a saved segmenter ({FORMAT!r})")


# ------------------------------------------------------------ the interface
class Segmenter(abc.ABC):
    """Finds segment boundaries in trajectories (see the module docstring).

    Class attributes declare capabilities:

    * ``supervised``: ``fit`` needs ground-truth ``boundaries``;
    * ``has_proba``: ``predict_proba`` is available;
    * ``has_labels``: ``predict_labels`` is available (after a fit with labels
      for supervised segmenters that learn them);
    * ``min_length``: the shortest trajectory (in samples) it accepts.
    """

    supervised: ClassVar[bool] = False
    has_proba: ClassVar[bool] = False
    has_labels: ClassVar[bool] = False
    min_length: ClassVar[int] = 3
    #: view of a SegmentationDataset a segmenter reads, unless told otherwise
    default_view: ClassVar[str] = "cartesian"
    #: how many leading columns are positions; the rest are other signals (a
    #: force) that stitching carries but rests, speeds and rotations ignore.
    #: None: every column is a position
    position_columns: ClassVar[int | None] = None
    #: fits and predicts on trajectories of any channel counts, each its own
    #: (``n_dofs_`` is then the first training trajectory's, not enforced);
    #: False (the default): every trajectory has the fitted DoF count
    any_dofs: ClassVar[bool] = False
    #: the missing-samples policy (:meth:`set_nan_policy`; refuse by default)
    nan_policy: NanPolicy = _RAISE

    # ------------------------------------------------------- parameters
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        ]

    def get_params(self) -> dict:
        """Constructor settings, as given."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params) -> Segmenter:
        """Change settings; a refit is needed afterwards."""
        names = set(self._param_names())
        for k, v in params.items():
            if k not in names:
                raise ValueError(f"{type(self).__name__} has no setting {k!r}; has {sorted(names)}")
            setattr(self, k, v)
        return self

    @classmethod
    def _get_test_params(cls) -> dict:
        """Tiny settings for the contract tests (override to make them fast)."""
        return {}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    # ------------------------------------------------------------ input
    @property
    def is_fitted(self) -> bool:
        """True after a successful ``fit``."""
        return getattr(self, "n_dofs_", None) is not None

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted yet; call fit(X, ...) first"
            )

    def _dataset_view(self, ds, dt, view=None) -> tuple[str, float | None]:
        """The view of a data set this segmenter reads, and the dt to use with it."""
        v = view or getattr(self, "view", None)
        if v is None:
            v = self.default_view if self.default_view in ds.view_names else ds.default_view
        if v not in ds.view_names:
            raise ValueError(f"the data set has no view {v!r}; it has {ds.view_names}")
        if dt is not None and ds.dt is not None and not np.isclose(dt, ds.dt):
            raise ValueError(f"dt={dt} contradicts the data set's dt={ds.dt}")
        return v, (ds.dt if dt is None else dt)

    def _unpack(self, X, dt, boundaries=None, labels=None, view=None):
        """Accept a SegmentationDataset or a list of arrays; return plain lists."""
        from ..data import SegmentationDataset

        if isinstance(X, SegmentationDataset):
            v, dt = self._dataset_view(X, dt, view)
            if boundaries is None:
                boundaries = X.boundaries
            if labels is None:
                labels = X.labels
            X = X.trajectories(v)
        if dt is not None and not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds or None; got {dt}")
        return X, (None if dt is None else float(dt)), boundaries, labels

    def set_nan_policy(self, nan: str = "raise", max_gap=None, max_gap_s=None) -> Segmenter:
        """How missing samples in the input are handled (:mod:`probseg.gaps`).

        ``"raise"`` (the default) refuses NaN/inf; ``"interpolate"`` fills gaps
        up to ``max_gap`` samples or ``max_gap_s`` seconds in every trajectory
        given to fit and predict, and refuses longer ones. Saved with the model.
        """
        self.nan_policy = NanPolicy(nan, max_gap, max_gap_s)
        return self

    def _check_X(self, X, n_dofs=None, dt=None) -> list[np.ndarray]:
        policy = getattr(self, "nan_policy", _RAISE)
        if policy.mode != "raise" and isinstance(X, Sequence | np.ndarray):
            X = [policy.apply(x, dt=dt, name=f"X[{i}]") for i, x in enumerate(X)]
        if not self.any_dofs:
            return as_trajectory_list(X, "X", n_dofs=n_dofs, min_steps=self.min_length)
        # any channel counts: the list's checks on its head, every trajectory on its own
        as_trajectory_list(X[:1] if isinstance(X, Sequence | np.ndarray) else X, "X")
        return [as_trajectory(x, f"X[{i}]", min_steps=self.min_length) for i, x in enumerate(X)]

    # --------------------------------------------------------------- fit
    def fit(self, X, boundaries=None, labels=None, dt=None) -> Segmenter:
        """Fit on trajectories.

        Parameters
        ----------
        X : list of ndarray, each of shape (T_i, D), or SegmentationDataset
            Training trajectories (a data set supplies ``dt``, boundaries and
            labels itself).
        boundaries : list of ndarray of int, optional
            Interior boundaries of each trajectory; required when
            ``supervised``.
        labels : list of list of str, optional
            One primitive name per segment.
        dt : float, optional
            Sampling period in seconds (None: settings must be in samples).

        Returns
        -------
        self
        """
        X, boundaries, labels, dt = self._fit_inputs(X, boundaries, labels, dt)
        self._fit(X, boundaries, labels, dt)
        self._fitted_on(X, dt)
        return self

    def _fit_inputs(self, X, boundaries, labels, dt):
        """The checks of :meth:`fit`: validated ``(X, boundaries, labels, dt)``.

        For subclasses that train through another entry point than ``_fit``.
        """
        X, dt, boundaries, labels = self._unpack(X, dt, boundaries, labels)
        X = self._check_X(X, dt=dt)
        if boundaries is not None:
            boundaries = checked_boundaries(X, boundaries)
        elif self.supervised:
            raise ValueError(f"{type(self).__name__} is supervised: fit needs boundaries")
        if labels is not None:
            if boundaries is None:
                raise ValueError("labels need boundaries (one label per segment)")
            if len(labels) != len(X):
                raise ValueError(f"labels must hold one list per trajectory; got {len(labels)}")
            for i, (lab, b) in enumerate(zip(labels, boundaries, strict=True)):
                if len(lab) != len(b) + 1:
                    raise ValueError(
                        f"labels[{i}] must hold len(boundaries[{i}]) + 1 = {len(b) + 1} "
                        f"names; got {len(lab)}"
                    )
            labels = [[str(s) for s in lab] for lab in labels]
        return X, boundaries, labels, dt

    def _fitted_on(self, X, dt) -> None:
        """Record the DoF count and the rate of the training data (end of a fit)."""
        self.n_dofs_ = int(X[0].shape[1])
        self.dt_ = dt

    @abc.abstractmethod
    def _fit(self, X: list[np.ndarray], boundaries, labels, dt: float | None) -> None:
        """Learn from validated float64 trajectories."""

    # ----------------------------------------------------------- predict
    #: the rate :meth:`fit_recordings` fits at when it fits on the recordings
    #: themselves (recordings with a ``dt`` only; :meth:`fit` always takes the
    #: data as given): ``"movement"``, the scale of the movement
    #: (:func:`probseg.signal.movement_dt` of the training recordings, rounded
    #: down to a whole multiple ``k >= 2`` of their period, else their own);
    #: ``"data"``, the recordings' own rate; a number, that period in seconds
    #: (when coarser than the data's). A segmenter with a setting of the same
    #: name (the classic detectors: ``--param fit_rate=data``) overrides it.
    fit_rate: ClassVar[str | float] = "movement"

    def fit_recordings(
        self, recordings, indices=None, dt=None, n_stitched=None, unlabelled: bool = False
    ) -> Segmenter:
        """Fit on labelled recordings (a cross-validation fold's training side).

        The default fits on the recordings themselves (their data, boundaries
        and labels) at the rate of ``fit_rate`` (the movement's by default:
        the fitted ``dt_`` is then coarser than the recordings' and
        :meth:`predict` resamples input to it), or, for a class with
        ``trains_on_stitched = True``, on
        ``n_stitched`` (default 200) StitchMP tasks stitched from a library of
        their labelled segments (:func:`probseg.simreal.stitch_like` with the
        recordings' label sequences and durations; the class attribute
        ``position_columns`` says which columns are positions). Segmenters that build
        their training data otherwise override it (the neural detector has
        its own options).

        Parameters
        ----------
        recordings : RecordingSet
            At one rate (:func:`probseg.recordings.resample_recordings`).
        indices : sequence of int, optional
            Which recordings to use (default all).
        dt : float, optional
            Sampling period to assume when the recordings have none.
        n_stitched : int, optional
            Tasks to stitch (``trains_on_stitched`` classes only).
        unlabelled : bool
            Fit without the recordings' boundaries and labels (nor their
            median segment for the fit rate): the unsupervised protocol, in
            which a detector that tunes itself on labels keeps its default
            settings. Classes that learn from labels only (``supervised``,
            ``trains_on_stitched``) refuse it.
        """
        idx = range(len(recordings)) if indices is None else [int(i) for i in indices]
        recs = [recordings.recordings[i] for i in idx]
        if not recs:
            raise ValueError("fit_recordings needs at least one training recording")
        dt_use = recordings.dt if recordings.dt is not None else dt
        if unlabelled and (self.supervised or getattr(self, "trains_on_stitched", False)):
            raise ValueError(
                f"{type(self).__name__} learns from labelled segments; it cannot be fitted "
                "with unlabelled=True"
            )
        if getattr(self, "trains_on_stitched", False):
            from ..simreal import stitch_like

            gen = stitch_like(
                recordings,
                list(idx),
                n_tasks=int(n_stitched or 200),
                options="stats",
                dt=dt_use,
                position_columns=self.position_columns,
            )
            return self.fit(gen.X, gen.boundaries, gen.labels, dt=dt_use)
        target = self._fit_rate_dt(recordings, list(idx), use_boundaries=not unlabelled)
        if target is not None:
            from ..recording_set import Recording, RecordingSet, resample_recordings

            src = [Recording(r.name, r.data, r.segments, recordings.dt_of(r)) for r in recs]
            recs = resample_recordings(RecordingSet(src, target)).recordings
            dt_use = target
        if unlabelled:
            return self.fit([r.data for r in recs], dt=dt_use)
        return self.fit(
            [r.data for r in recs],
            [r.boundaries for r in recs],
            [r.labels for r in recs],
            dt=dt_use,
        )

    def _fit_rate_dt(self, recordings, idx, use_boundaries: bool = True) -> float | None:
        """The period :meth:`fit_recordings` resamples recordings ``idx`` to, or None."""
        rate = getattr(self, "fit_rate", "movement")
        number = not isinstance(rate, bool | str) and isinstance(rate, int | float)
        if rate not in ("movement", "data") and not (number and np.isfinite(rate) and rate > 0):
            raise ValueError(
                f"fit_rate must be 'movement', 'data' or a period in seconds > 0; got {rate!r}"
            )
        dt = recordings.dt
        if dt is None or rate == "data":
            return None
        if number:
            return float(rate) if rate > dt * (1 + 1e-9) else None
        from ..recording_set import resample_recordings
        from ..signal import movement_dt

        recs = resample_recordings(recordings, idx).recordings  # all at dt
        bounds = [r.boundaries for r in recs] if use_boundaries else None
        est = movement_dt([r.data for r in recs], dt, bounds)
        k = int(np.floor(est / dt + 1e-9))
        return k * dt if k >= 2 else None

    def _prepare(self, X, dt):
        self._check_fitted()
        X, dt, _, _ = self._unpack(X, dt)
        dt = self.dt_ if dt is None else dt
        X = self._check_X(X, n_dofs=self.n_dofs_, dt=dt)
        if self.dt_ is None and dt is not None:
            # fitted without a rate: nothing to compare with; use samples
            return X, None, None
        if self.dt_ is not None and dt is not None and not np.isclose(dt, self.dt_, rtol=1e-6):
            # resample to the rate the model was fitted at, map indices back
            scale = dt / self.dt_
            Xr = [resample(x, dt, self.dt_) for x in X]
            for i, x in enumerate(Xr):
                if len(x) < self.min_length:
                    raise ValueError(
                        f"X[{i}] has {len(x)} samples after resampling to the fitted "
                        f"dt={self.dt_}; at least {self.min_length} are needed"
                    )
            return Xr, self.dt_, (scale, [len(x) for x in X])
        return X, self.dt_, None

    @staticmethod
    def _map_back(bounds, mapping):
        if mapping is None:
            return bounds
        scale, lengths = mapping
        out = []
        for b, t in zip(bounds, lengths, strict=True):
            m = np.unique(np.rint(np.asarray(b) / scale).astype(np.int64))
            out.append(m[(m > 0) & (m < t)])
        return out

    def predict(self, X, dt=None) -> list[np.ndarray]:
        """Interior boundaries of each trajectory.

        Parameters
        ----------
        X : list of ndarray, each of shape (T_i, D), or SegmentationDataset
        dt : float, optional
            Sampling period of ``X``; input at another rate than the fitted
            one is resampled to it and the boundaries mapped back.

        Returns
        -------
        list of ndarray of int64
            Sorted, unique interior indices ``0 < b < T_i``.
        """
        Xc, dt_used, mapping = self._prepare(X, dt)
        out = self._predict(Xc, dt_used)
        out = [self._clean(b, len(x)) for b, x in zip(out, Xc, strict=True)]
        return self._map_back(out, mapping)

    @staticmethod
    def _clean(b, t: int) -> np.ndarray:
        b = np.unique(np.asarray(b, dtype=np.int64).reshape(-1))
        return b[(b > 0) & (b < t)]

    @abc.abstractmethod
    def _predict(self, X: list[np.ndarray], dt: float | None) -> list[np.ndarray]:
        """Boundaries of validated float64 trajectories."""

    def predict_proba(self, X, dt=None) -> list[np.ndarray]:
        """Per-step boundary probability, one ``(T_i,)`` array per trajectory."""
        if not self.has_proba:
            raise NotImplementedError(f"{type(self).__name__} has no predict_proba")
        Xc, dt_used, mapping = self._prepare(X, dt)
        probs = self._predict_proba(Xc, dt_used)
        if mapping is not None:
            scale, lengths = mapping
            # sample j of the input lies at index j * scale of the resampled trajectory
            probs = [
                np.interp(np.arange(t) * scale, np.arange(len(p)), p)
                for p, t in zip(probs, lengths, strict=True)
            ]
        return [np.asarray(p, dtype=np.float64) for p in probs]

    def _predict_proba(self, X, dt):
        raise NotImplementedError

    def predict_labels(self, X, dt=None) -> list[list[str]]:
        """One primitive name per predicted segment (``len(predict(X)[i]) + 1``)."""
        if not self.has_labels:
            raise NotImplementedError(f"{type(self).__name__} has no predict_labels")
        Xc, dt_used, mapping = self._prepare(X, dt)
        labels = [[str(s) for s in lab] for lab in self._predict_labels(Xc, dt_used)]
        if mapping is None:
            return labels
        # Mapping the boundaries back can merge two of them (or push one onto 0):
        # drop the labels of the segments that vanish, as predict() drops the boundaries.
        bounds = [
            self._clean(b, len(x)) for b, x in zip(self._predict(Xc, dt_used), Xc, strict=True)
        ]
        scale, lengths = mapping
        out = []
        for b, lab, t in zip(bounds, labels, lengths, strict=True):
            if len(lab) != len(b) + 1:
                out.append(lab)  # inconsistent segmenter output: left for the caller to see
                continue
            edges = np.clip(np.rint(np.asarray(b) / scale).astype(np.int64), 0, t)
            edges = np.concatenate([[0], edges, [t]])
            out.append([s for s, lo, hi in zip(lab, edges[:-1], edges[1:], strict=True) if hi > lo])
        return out

    def _predict_labels(self, X, dt):
        raise NotImplementedError

    def fit_predict(self, X, boundaries=None, labels=None, dt=None) -> list[np.ndarray]:
        """``fit(X, ...)`` then ``predict(X)``."""
        return self.fit(X, boundaries, labels, dt).predict(X, dt)

    # ------------------------------------------------------------ helpers
    def _samples(self, seconds: float | None, samples: int | None, dt, name: str) -> int:
        """A setting given in seconds (with dt) or in samples (without)."""
        if samples is not None:
            return int(samples)
        if seconds is None:
            raise ValueError(f"{name}: give it in seconds or in samples")
        return max(1, seconds_to_samples(seconds, dt, name))

    # -------------------------------------------------------- persistence
    def _get_state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """Learned state as (JSON-able dict, arrays). Override for other state."""
        js: dict = {}
        arrays: dict[str, np.ndarray] = {}
        for k, v in vars(self).items():
            if not k.endswith("_") or k.startswith("_"):
                continue
            if isinstance(v, np.ndarray):
                arrays[k] = v
            elif isinstance(v, np.generic):
                js[k] = v.item()
            else:
                js[k] = v
        return js, arrays

    def _set_state(self, js: dict, arrays: dict[str, np.ndarray]) -> None:
        for k, v in js.items():
            setattr(self, k, v)
        for k, v in arrays.items():
            setattr(self, k, v)

    def save(self, path) -> None:
        """Save settings and learned state to ``path`` (.npz, atomic, no pickle)."""
        self._check_fitted()
        js, arrays = self._get_state()
        meta = {
            "format": FORMAT,
            "schema_version": SCHEMA_VERSION,
            "class": f"{type(self).__module__}:{type(self).__qualname__}",
            "params": self.get_params(),
            "state": js,
        }
        policy = getattr(self, "nan_policy", _RAISE)
        if policy != _RAISE:
            meta["nan_policy"] = policy.to_json()
        try:
            save_npz(path, arrays, meta)
        except TypeError as exc:
            raise ValueError(
                f"{type(self).__name__}: state is not JSON-serialisable ({exc}); "
                "override _get_state"
            ) from None

    @classmethod
    def load(cls, path) -> Segmenter:
        """Load a saved segmenter.

        ``Segmenter.load`` accepts files of registered segmenters; a class's
        own ``load`` (``MySegmenter.load``) accepts files of that class. No
        module named inside a file is imported unless it is registered. Files
        that name a class at a path of an earlier probseg layout (:data:`MOVED`)
        load as the class at its current path.

        Raises
        ------
        FileNotFoundError
            ``path`` does not exist.
        ValueError
            The file is not a saved segmenter (corrupt, foreign, a data set,
            another schema version or an unregistered class).
        """
        try:
            arrays, meta = load_npz(path, FORMAT, SCHEMA_VERSION)
        except ValueError:
            _raise_if_data_set(path)
            raise
        try:
            cls_path = meta["class"]
            params = meta["params"]
            js = meta["state"]
        except KeyError as exc:
            raise ValueError(f"{path}: saved segmenter lacks {exc}") from None
        cls_path = MOVED.get(cls_path, cls_path)
        if cls is Segmenter:
            if cls_path not in _registry().values() and not _in_family(cls_path):
                raise ValueError(
                    f"{path}: holds a {cls_path} which is not a registered segmenter; load it "
                    "with that class's own load()"
                )
            target = segmenter_class(cls_path)
        else:
            own = f"{cls.__module__}:{cls.__qualname__}"
            if cls_path != own:
                raise ValueError(f"{path}: holds a {cls_path}, not a {own}")
            target = cls
        obj = target(**params)
        obj._set_state(js, arrays)
        if "nan_policy" in meta:
            obj.nan_policy = NanPolicy.from_json(meta["nan_policy"])
        return obj
