"""The segmenters of a comparison: ``--segmenters`` and ``--param``."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field

#: names of ``--segmenters`` that stand for several segmenters
GROUPS = {"ruptures": ("kernelcpd", "pelt")}


@dataclass
class Entry:
    """One segmenter of the comparison."""

    name: str  # as shown in the tables
    spec: str  # registered name or module:Class
    params: dict = field(default_factory=dict)

    @property
    def cls(self):
        from probseg.segmenters.base import segmenter_class

        return segmenter_class(self.spec)

    def make(self):
        from probseg.segmenters.base import get_segmenter

        return get_segmenter(self.spec, **self.params)


def default_segmenters() -> list[str]:
    """Registered segmenters that can be imported, are not ``slow`` and not ``composite``,
    and do not opt out of the default set (``in_default_set = False``)."""
    from probseg.segmenters.base import available_segmenters, segmenter_class

    out = []
    for name in available_segmenters():
        try:
            cls = segmenter_class(name)
        except KeyError as exc:
            warnings.warn(f"segmenter {name!r} left out of the default set: {exc}", stacklevel=2)
            continue
        if getattr(cls, "slow", False) or getattr(cls, "composite", False):
            continue
        if getattr(cls, "in_default_set", True):
            out.append(name)
    return out


def resolve_segmenters(text: str | None) -> list[str]:
    """Expand ``--segmenters`` into a list of specs (names or ``module:Class``)."""
    from probseg.segmenters.base import available_segmenters

    if text is None:
        text = "default"
    specs: list[str] = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if item == "default":
            specs += default_segmenters()
        elif item == "all":
            specs += available_segmenters()
        elif item in GROUPS:
            specs += list(GROUPS[item])
        else:
            specs.append(item)
    out = list(dict.fromkeys(specs))
    if not out:
        raise ValueError("--segmenters selects no segmenter")
    return out


def parse_params(items, specs: list[str]) -> dict[str, dict]:
    """``--param [SEGMENTER.]KEY=VALUE``: settings per segmenter (VALUE parsed as JSON)."""
    from probseg.segmenters.base import segmenter_class

    out: dict[str, dict] = {s: {} for s in specs}
    for item in items or []:
        lhs, eq, raw = item.partition("=")
        if not eq or not lhs:
            raise ValueError(f"--param {item!r}: expected [SEGMENTER.]KEY=VALUE")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        target, dot, key = lhs.rpartition(".")
        if not dot:
            targets = [s for s in specs if key in segmenter_class(s)._param_names()]
            if not targets:
                raise ValueError(f"--param {item!r}: no selected segmenter has a setting {key!r}")
        elif target not in out:
            raise ValueError(f"--param {item!r}: {target!r} is not among {specs}")
        else:
            targets = [target]
        for t in targets:
            names = segmenter_class(t)._param_names()
            if key not in names:
                raise ValueError(f"--param {item!r}: {t} has no setting {key!r}; it has {names}")
            out[t][key] = value
    return out
