"""Data of a comparison: stitched training and test sets, their cache, test sets.

A generated set is cached under a file name holding a hash of everything it
depends on (:func:`cache_path`), so a later run with the same settings loads
it instead of stitching it again.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
from dataclasses import asdict, dataclass
from pathlib import Path


def regimes_of(text: str) -> list[str]:
    """The boundary regimes of ``--regime``: ``both`` is ``rest`` and ``blend``."""
    return ["rest", "blend"] if text == "both" else [text]


def library_id(spec: str) -> str:
    """What identifies a library spec for the cache: the name, or the files' stamps."""
    path = Path(spec)
    if path.is_file():
        st = path.stat()
        return f"{path.resolve()}:{st.st_size}:{st.st_mtime_ns}"
    if path.is_dir():
        stamps = sorted(
            f"{p.relative_to(path)}:{p.stat().st_size}:{p.stat().st_mtime_ns}"
            for p in path.rglob("*")
            if p.is_file()
        )
        return f"{path.resolve()}:" + hashlib.sha256("\n".join(stamps).encode()).hexdigest()
    return spec


def library_name(spec: str) -> str:
    """A file-name-safe short name of a library spec or folder (its stem)."""
    path = Path(spec)
    name = path.stem if path.suffix == ".npz" else path.name
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "library"


def generator_code_id() -> str:
    """Hash of the sources that make a stitched data set (a code change is a cache miss)."""
    import probseg

    root = Path(probseg.__file__).parent
    # every module of the core (the segmenters and the command line make no data)
    files = sorted(
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if p.relative_to(root).parts[0] not in ("segmenters", "cli.py", "__main__.py")
    )
    h = hashlib.sha256()
    for name in files:
        path = root / name
        if path.is_file():
            h.update(name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def cache_path(cache_dir: Path, lib_spec: str, n: int, seed: int, config) -> Path:
    """File of a generated data set in the cache, named by a hash of its settings.

    The key holds the library (a built-in name, or a file's or folder's path,
    size and modification time), ``n``, the stitch ``seed``, the regime, the
    noise, every other generator setting, the probseg version and a hash of
    the generator's source files.
    """
    import probseg

    key = {
        "code": generator_code_id(),
        "library": library_id(lib_spec),
        "n": int(n),
        "seed": int(seed),
        "regime": config.regime,
        "noise": float(config.noise),
        "config": asdict(config),
        "probseg": probseg.__version__,
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return cache_dir / f"{library_name(lib_spec)}-{config.regime}-n{n}-s{seed}-{digest}.npz"


def generated_set(lib_loader, lib_spec, n, seed, config, cache_dir, progress, workers=1):
    """Load a stitched data set from the cache, or generate (and cache) it.

    Returns the data set and whether it came from the cache; ``cache_dir``
    None neither reads nor writes the cache.
    """
    from probseg.data import SegmentationDataset
    from probseg.stitch import stitch

    path = None if cache_dir is None else cache_path(cache_dir, lib_spec, n, seed, config)
    if path is not None and path.is_file():
        try:
            ds = SegmentationDataset.load(path)
            if len(ds) == n:
                return ds, True
        except ValueError as exc:
            print(f"cache file {path} unreadable ({exc}); generating again", file=sys.stderr)
    ds = stitch(lib_loader(), n, seed=seed, config=config, progress=progress, workers=workers)
    ds.meta["library_spec"] = str(lib_spec)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        ds.save(path)
    return ds, False


@dataclass
class TestSet:
    """Test trajectories with their truth; ``dt`` one value, one per trajectory, or None."""

    name: str
    X: list
    boundaries: list
    labels: list
    dt: float | list | None
    names: list | None = None  # one name per trajectory (a recording's), for the report
    channels: list | None = None  # the column names, for the report

    @property
    def has_dt(self) -> bool:
        return self.dt is not None

    @classmethod
    def from_dataset(cls, name: str, ds, view: str = "cartesian") -> TestSet:
        v = view if view in ds.view_names else ds.default_view
        return cls(name, ds.trajectories(v), ds.boundaries, ds.labels, ds.dt)

    def dt_of(self, i: int):
        return self.dt[i] if isinstance(self.dt, list) else self.dt
