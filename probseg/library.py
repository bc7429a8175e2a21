"""Primitive libraries: named ProMPs, their demonstrations and the transition graph.

A :class:`PrimitiveLibrary` is the input of the StitchMP generator
(:mod:`probseg.stitch`). Its transition graph is the first step of the paper's
Algorithm 1: primitive ``B`` may follow primitive ``A`` when the Euclidean
distance between ``A``'s mean end and ``B``'s mean start is under a threshold.

Libraries come from a built-in scene (``"sandwich"``), the LASA handwriting
recordings (``"lasa"``), a folder of demonstration files, a folder of labelled
recordings (see :mod:`probseg.recordings`), or a saved library file; see
:func:`load_library`.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ._io import load_npz, save_npz
from ._validation import as_trajectory
from .promp import ProMP
from .scenes import DemoSet

__all__ = ["PrimitiveLibrary", "load_library", "library_from_folder", "SCHEMA_VERSION"]

SCHEMA_VERSION = 1
FORMAT = "probseg.PrimitiveLibrary"
SPACES = ("joint", "cartesian")


class PrimitiveLibrary:
    """Named ProMPs fitted to demonstrations, with their transition graph.

    Parameters
    ----------
    demos : dict of str to list of ndarray, each of shape (T_i, D)
        Demonstrations of every primitive (at least two each).
    space : {"joint", "cartesian"}
        Space of the demonstrations.
    dof_names : list of str, length D
    dt : float or None
        Sampling period of the demonstrations in seconds (None: unknown).
    robot, frame : str, optional
        Kinematics spec and frame that map ``joint`` data to Cartesian space
        (see :func:`probseg.kinematics.load_kinematics`). A joint library
        without a robot (a person's joint angles) is stitched in its joint
        space alone; see :meth:`kinematics`.
    relative : bool
        Demonstrations are movements relative to their start (all start at
        the origin). The stitcher then translates each primitive to the
        previous end, and every transition is allowed.
    n_basis : int or dict of str to int
        Basis functions per DoF of every ProMP, or per primitive name (long
        periodic primitives need more than short point-to-point ones).
    threshold : float, optional
        Transition distance threshold in the units of the space. Default:
        ``threshold_factor`` times the pooled RMS scatter of demonstration
        start and end points around their means (so it adapts to radians or
        metres), at least ``1e-3``.
    threshold_factor : float
        Multiplier of the automatic threshold.
    promp_kwargs : dict, optional
        Further :class:`~probseg.promp.ProMP` settings (``ridge``, ``cov_reg``,
        ``width``).
    source : str
    settings : dict, optional
        Provenance recorded in data sets (JSON-serialisable).

    Attributes
    ----------
    names : list of str
        Primitive names, sorted.
    promps : dict of str to ProMP
    transitions : ndarray of bool, shape (K, K)
        ``transitions[a, b]``: primitive ``names[b]`` may follow ``names[a]``.
    start_mean, end_mean : ndarray, shape (K, D)
        Mean first and last sample of each primitive's demonstrations.
    distances : ndarray, shape (K, K)
        ``|end_mean[a] - start_mean[b]|``.

    Raises
    ------
    ValueError
        A primitive has no successor under the threshold (a random walk
        through the graph would get stuck), too few or bad demonstrations.
    """

    def __init__(
        self,
        demos: Mapping[str, Sequence[np.ndarray]],
        space: str,
        dof_names: Sequence[str],
        dt: float | None,
        robot: str | None = None,
        frame: str | None = None,
        relative: bool = False,
        n_basis: int | Mapping[str, int] = 20,
        threshold: float | None = None,
        threshold_factor: float = 4.0,
        promp_kwargs: dict | None = None,
        source: str = "",
        settings: dict | None = None,
    ) -> None:
        if space not in SPACES:
            raise ValueError(f"space must be one of {SPACES}; got {space!r}")
        if not isinstance(demos, Mapping) or len(demos) == 0:
            raise ValueError("demos must be a non-empty dict {primitive name: [demonstrations]}")
        if dt is not None and not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds or None; got {dt}")
        self.dof_names = [str(n) for n in dof_names]
        d = len(self.dof_names)
        if d == 0:
            raise ValueError("dof_names must name at least one DoF")
        self.space = space
        self.dt = None if dt is None else float(dt)
        self.robot = robot
        self.frame = frame
        self.relative = bool(relative)
        if isinstance(n_basis, Mapping):
            missing = sorted(set(map(str, demos)) - set(map(str, n_basis)))
            if missing:
                raise ValueError(f"n_basis is a dict but names no basis count for {missing}")
            self.n_basis = {str(k): int(v) for k, v in n_basis.items() if str(k) in demos}
            if any(v < 2 for v in self.n_basis.values()):
                raise ValueError(f"every n_basis must be >= 2; got {self.n_basis}")
        else:
            self.n_basis = int(n_basis)
        self.promp_kwargs = dict(promp_kwargs or {})
        self.source = source
        self.settings = dict(settings or {})
        self.names = sorted(str(k) for k in demos)
        self.demos: dict[str, list[np.ndarray]] = {}
        for name in self.names:
            items = list(demos[name])
            if len(items) < 2:
                raise ValueError(
                    f"primitive {name!r} needs at least 2 demonstrations; got {len(items)}"
                )
            self.demos[name] = [
                as_trajectory(x, f"demos[{name!r}][{i}]", n_dofs=d, min_steps=self.n_basis_of(name))
                for i, x in enumerate(items)
            ]
        self.promps = {
            name: ProMP(d, self.n_basis_of(name), **self.promp_kwargs).fit(self.demos[name])
            for name in self.names
        }
        self.start_mean = np.array([np.mean([x[0] for x in self.demos[n]], 0) for n in self.names])
        self.end_mean = np.array([np.mean([x[-1] for x in self.demos[n]], 0) for n in self.names])
        self.distances = np.linalg.norm(
            self.end_mean[:, None, :] - self.start_mean[None, :, :], axis=-1
        )
        self.threshold_factor = float(threshold_factor)
        if threshold is None:
            threshold = self._auto_threshold()
        elif not (np.isfinite(threshold) and threshold > 0):
            raise ValueError(f"threshold must be a positive number; got {threshold}")
        self.threshold = float(threshold)
        if self.relative:
            self.transitions = np.ones((len(self.names),) * 2, dtype=bool)
        else:
            self.transitions = self.distances < self.threshold
        stuck = [n for n, row in zip(self.names, self.transitions, strict=True) if not row.any()]
        if stuck:
            nearest = {n: float(self.distances[self.names.index(n)].min()) for n in stuck}
            raise ValueError(
                f"primitives {stuck} have no successor: no primitive starts within "
                f"threshold={self.threshold:.4g} of their mean end (nearest starts: "
                + ", ".join(f"{k}: {v:.4g}" for k, v in nearest.items())
                + "); raise the threshold or add demonstrations"
            )

    def n_basis_of(self, name: str) -> int:
        """Basis functions per DoF of primitive ``name``."""
        if isinstance(self.n_basis, dict):
            return self.n_basis[name]
        return self.n_basis

    def _auto_threshold(self) -> float:
        scatter = []
        for n in self.names:
            starts = np.array([x[0] for x in self.demos[n]])
            ends = np.array([x[-1] for x in self.demos[n]])
            scatter.append(np.sum((starts - starts.mean(0)) ** 2, axis=1))
            scatter.append(np.sum((ends - ends.mean(0)) ** 2, axis=1))
        rms = float(np.sqrt(np.mean(np.concatenate(scatter))))
        return max(self.threshold_factor * rms, 1e-3)

    # ------------------------------------------------------------ properties
    @property
    def n_primitives(self) -> int:
        """Number of primitives ``K``."""
        return len(self.names)

    @property
    def n_dofs(self) -> int:
        """Number of DoFs ``D``."""
        return len(self.dof_names)

    def index(self, name: str) -> int:
        """Index of a primitive name (``KeyError`` listing the names if unknown)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown primitive {name!r}; the library has {self.names}") from None

    def successors(self, name: str) -> list[str]:
        """Primitives that may follow ``name``."""
        row = self.transitions[self.index(name)]
        return [n for n, ok in zip(self.names, row, strict=True) if ok]

    def durations(self, name: str) -> np.ndarray:
        """Demonstration lengths of a primitive in steps, shape (n_demos,)."""
        return np.array([len(x) for x in self.demos[name]], dtype=np.int64)

    @property
    def has_cartesian(self) -> bool:
        """True when the library maps to real Cartesian space: Cartesian data, or joint
        data with a ``robot`` (a joint library without one has only its joint space)."""
        return self.space == "cartesian" or bool(self.robot)

    def kinematics(self, require_robot: bool = False):
        """The kinematics that maps this library's space to the space its tasks are read in.

        * Cartesian library: the identity.
        * Joint library with a ``robot``: that robot's forward kinematics
          (the Cartesian view of a stitched data set).
        * Joint library without a robot (joint angles of a person, signals
          that are no robot's joints): the identity on its ``D`` columns.
          There is no Cartesian space to map to, and no forward kinematics
          is made up: the tasks are read in the library's own space, and
          the ``"cartesian"`` view that :func:`probseg.stitch.stitch` writes
          beside the ``"joint"`` one holds the same numbers (its
          ``meta["robot"]`` is ``"identity"`` or ``"identity:D"``).
          :attr:`has_cartesian` tells the two kinds of joint library
          apart.

        Parameters
        ----------
        require_robot : bool
            The caller needs real Cartesian positions (an end effector's
            x y z): a joint library without a robot is then a ``ValueError``
            instead of the identity.
        """
        from .kinematics import IdentityKinematics, load_kinematics

        if self.space == "cartesian":
            return IdentityKinematics(self.n_dofs)
        if not self.robot:
            if require_robot:
                raise ValueError(
                    "this joint-space library records no robot; give one (robot=...) to map it "
                    "to Cartesian space"
                )
            return IdentityKinematics(self.n_dofs)
        spec = self.robot if not self.frame or "#" in self.robot else f"{self.robot}#{self.frame}"
        return load_kinematics(spec)

    def summary(self) -> dict:
        """Counts and settings, JSON-serialisable."""
        return {
            "n_primitives": self.n_primitives,
            "names": self.names,
            "space": self.space,
            "dof_names": self.dof_names,
            "dt": self.dt,
            "robot": self.robot,
            "frame": self.frame,
            "relative": self.relative,
            "threshold": self.threshold,
            "n_transitions": int(self.transitions.sum()),
            "demos_per_primitive": {n: len(self.demos[n]) for n in self.names},
            "source": self.source,
        }

    def __repr__(self) -> str:
        return (
            f"PrimitiveLibrary({self.n_primitives} primitives, space={self.space!r}, "
            f"D={self.n_dofs}, {int(self.transitions.sum())} transitions)"
        )

    # ----------------------------------------------------------- constructors
    @classmethod
    def from_demoset(cls, demoset: DemoSet, **kwargs) -> PrimitiveLibrary:
        """Build a library from a :class:`~probseg.scenes.DemoSet`."""
        kwargs.setdefault("settings", dict(demoset.settings))
        return cls(
            demoset.demos,
            space=demoset.space,
            dof_names=demoset.dof_names,
            dt=demoset.dt,
            robot=demoset.robot,
            frame=demoset.frame,
            relative=demoset.relative,
            source=demoset.source,
            **kwargs,
        )

    # --------------------------------------------------------- serialisation
    def save(self, path) -> None:
        """Save to ``path`` (.npz, written atomically, no pickle)."""
        arrays: dict[str, np.ndarray] = {}
        for i, name in enumerate(self.names):
            demos = self.demos[name]
            arrays[f"p{i}_demos"] = np.concatenate(demos, axis=0)
            arrays[f"p{i}_offsets"] = np.cumsum([0] + [len(x) for x in demos]).astype(np.int64)
            for key, val in self.promps[name].to_arrays().items():
                arrays[f"p{i}_promp_{key}"] = val
        meta = {
            "format": FORMAT,
            "schema_version": SCHEMA_VERSION,
            "names": self.names,
            "space": self.space,
            "dof_names": self.dof_names,
            "dt": self.dt,
            "robot": self.robot,
            "frame": self.frame,
            "relative": self.relative,
            "n_basis": self.n_basis,
            "threshold": self.threshold,
            "threshold_factor": self.threshold_factor,
            "promp_kwargs": self.promp_kwargs,
            "source": self.source,
            "settings": self.settings,
        }
        save_npz(path, arrays, meta)

    @classmethod
    def load(cls, path) -> PrimitiveLibrary:
        """Load a library saved by :meth:`save` (format and schema checked)."""
        arrays, meta = load_npz(path, FORMAT, SCHEMA_VERSION)
        try:
            demos = {}
            for i, name in enumerate(meta["names"]):
                data, off = arrays[f"p{i}_demos"], arrays[f"p{i}_offsets"]
                demos[name] = [data[a:b] for a, b in zip(off[:-1], off[1:], strict=True)]
            lib = cls(
                demos,
                space=meta["space"],
                dof_names=meta["dof_names"],
                dt=meta["dt"],
                robot=meta["robot"],
                frame=meta["frame"],
                relative=meta["relative"],
                n_basis=meta["n_basis"],
                threshold=meta["threshold"],
                threshold_factor=meta["threshold_factor"],
                promp_kwargs=meta["promp_kwargs"],
                source=meta["source"],
                settings=meta["settings"],
            )
            # The ProMPs are refitted deterministically from the stored demos;
            # restore the stored parameters anyway so that a library whose ProMPs
            # were edited after fitting (e.g. learned by EM) survives a round trip.
            for i, name in enumerate(lib.names):
                prefix = f"p{i}_promp_"
                lib.promps[name] = ProMP.from_arrays(
                    {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
                )
        except KeyError as exc:
            raise ValueError(f"{path}: library file is missing entry {exc}") from None
        return lib


# ---------------------------------------------------------------- sources
def _read_demo_file(path: Path) -> tuple[np.ndarray, list[str] | None]:
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as npz:
            keys = list(npz.keys())
            key = "data" if "data" in keys else keys[0] if len(keys) == 1 else None
            if key is None:
                raise ValueError(
                    f"{path}: an npz demonstration must hold one array (or one named 'data'); "
                    f"found {keys}"
                )
            return np.asarray(npz[key], dtype=np.float64), None
    if path.suffix == ".npy":
        return np.load(path, allow_pickle=False).astype(np.float64), None
    # CSV: an optional header row of DoF names.
    with open(path, encoding="utf-8") as fh:
        first = fh.readline()
    header = None
    skip = 0
    if re.search(r"[A-Za-z_]", first) and not re.fullmatch(r"[\s,0-9eE+\-.naNinf]*", first):
        header = [h.strip() for h in first.strip().split(",")]
        skip = 1
    data = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2)
    return data, header


def library_from_folder(
    path, space: str = "cartesian", dt: float | None = None, robot: str | None = None, **kwargs
) -> PrimitiveLibrary:
    """Build a library from a folder of demonstrations.

    Layout: one subfolder per primitive, holding one file per demonstration
    (``.csv`` with an optional header row of DoF names, ``.npy``, or ``.npz``
    with one array), each of shape ``(T, D)``. An optional ``meta.json`` in the
    folder gives ``space``, ``dt``, ``dof_names``, ``robot`` and ``frame`` (it
    then must not also hold labelled recordings, which are read by
    :func:`probseg.recordings.load_recordings`).
    """
    import json

    root = Path(path)
    if not root.is_dir():
        raise ValueError(f"{root}: not a folder of demonstrations (does not exist)")
    meta = {}
    if (root / "meta.json").exists():
        meta = json.loads((root / "meta.json").read_text())
    space = meta.get("space", space)
    dt = meta.get("dt", dt)
    robot = meta.get("robot", robot)
    demos: dict[str, list[np.ndarray]] = {}
    header: list[str] | None = None
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        files = sorted(
            f for f in sub.iterdir() if f.suffix in (".csv", ".npy", ".npz") and f.is_file()
        )
        if not files:
            warnings.warn(f"{sub}: no demonstration files, skipped", stacklevel=2)
            continue
        demos[sub.name] = []
        for f in files:
            data, head = _read_demo_file(f)
            demos[sub.name].append(as_trajectory(data, str(f)))
            header = header or head
    if not demos:
        raise ValueError(f"{root}: no primitive subfolders with demonstration files")
    d = next(iter(demos.values()))[0].shape[1]
    dof_names = meta.get("dof_names") or header or [f"dof{i}" for i in range(d)]
    return PrimitiveLibrary(
        demos,
        space=space,
        dof_names=dof_names,
        dt=dt,
        robot=robot,
        frame=meta.get("frame"),
        source=str(root),
        **kwargs,
    )


BUILTIN = ("sandwich", "lasa")


def load_library(spec, seed: int = 0, **kwargs) -> PrimitiveLibrary:
    """Resolve any library spec to a :class:`PrimitiveLibrary`.

    Parameters
    ----------
    spec : str, Path, PrimitiveLibrary or DemoSet
        A built-in name (``"sandwich"``, ``"lasa"``), a saved library file
        (``.npz``), a folder of labelled recordings (it has a ``meta.json`` and
        ``*.segments.json`` files; every recording's segments become
        demonstrations), or a folder of demonstrations (one subfolder per
        primitive).
    seed : int
        Seed of a built-in scene.
    **kwargs
        Passed to the source (e.g. ``n_demos``, ``space`` of a scene) and to
        :class:`PrimitiveLibrary` (``n_basis``, ``threshold``).
    """
    if isinstance(spec, PrimitiveLibrary):
        return spec
    if isinstance(spec, DemoSet):
        return PrimitiveLibrary.from_demoset(spec, **kwargs)
    lib_keys = {"n_basis", "threshold", "threshold_factor", "promp_kwargs"}
    lib_kw = {k: v for k, v in kwargs.items() if k in lib_keys}
    src_kw = {k: v for k, v in kwargs.items() if k not in lib_keys}
    name = str(spec)
    if name == "sandwich":
        from .scenes.sandwich import sandwich_demonstrations

        return PrimitiveLibrary.from_demoset(sandwich_demonstrations(seed=seed, **src_kw), **lib_kw)
    if name == "lasa":
        from .scenes.lasa import lasa_demonstrations

        return PrimitiveLibrary.from_demoset(lasa_demonstrations(**src_kw), **lib_kw)
    path = Path(name)
    if path.is_file():
        if src_kw:
            raise ValueError(f"options {sorted(src_kw)} do not apply to a saved library file")
        return PrimitiveLibrary.load(path)
    if path.is_dir():
        if any(path.glob("*.segments.json")):
            from .recordings import load_recordings

            return library_from_recordings(load_recordings(path), **src_kw, **lib_kw)
        return library_from_folder(path, **src_kw, **lib_kw)
    raise KeyError(
        f"unknown library {name!r}: not a built-in ({', '.join(BUILTIN)}), nor an existing "
        "library file or folder"
    )


def library_from_recordings(recordings, indices=None, min_demos: int = 2, **kwargs):
    """Build a library from the labelled segments of some recordings.

    Each label becomes a primitive and each of its segments a demonstration.
    Segments shorter than the basis needs (``n_basis`` steps) are skipped
    with a warning that names them; labels with fewer than ``min_demos``
    usable segments are dropped with a warning.

    Parameters
    ----------
    recordings : RecordingSet
        From :func:`probseg.recordings.load_recordings`.
    indices : sequence of int, optional
        Which recordings to use (default all): the training recordings of a
        cross-validation fold.
    """
    n_basis = int(kwargs.get("n_basis", 20))
    recs = recordings.recordings
    chosen = range(len(recs)) if indices is None else indices
    demos: dict[str, list[np.ndarray]] = {}
    for i in chosen:
        rec = recs[i]
        for start, end, label in rec.segments:
            if end - start < n_basis:
                warnings.warn(
                    f"recording {rec.name!r}: segment {label!r} [{start}, {end}) has "
                    f"{end - start} samples, fewer than n_basis={n_basis}; skipped",
                    stacklevel=2,
                )
                continue
            demos.setdefault(label, []).append(rec.data[start:end])
    for label in [k for k, v in demos.items() if len(v) < min_demos]:
        warnings.warn(
            f"label {label!r} has {len(demos[label])} usable segment(s), fewer than "
            f"{min_demos}; it is left out of the library",
            stacklevel=2,
        )
        del demos[label]
    if not demos:
        raise ValueError(
            "no label has enough usable segments to build a library from these recordings"
        )
    return PrimitiveLibrary(
        demos,
        space=recordings.space,
        dof_names=recordings.dof_names,
        dt=recordings.dt,
        robot=recordings.robot,
        **{"source": f"labelled recordings {getattr(recordings, 'path', '')}", **kwargs},
    )
