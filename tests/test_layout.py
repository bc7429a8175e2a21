"""The layout rules, read from the source with ``ast`` (function-level imports included).

* the core of probseg (everything but ``probseg.segmenters`` and the command
  modules ``probseg.cli``, ``probseg.cli_*``, ``probseg.__main__``) never imports
  the segmenters, ``baselines``,
  ``benchmarks`` or ``paper_figures``;
* ``probseg`` never imports ``baselines``, ``benchmarks`` or ``paper_figures``;
  ``baselines`` never imports ``benchmarks`` or ``paper_figures``;
* the metrics modules need numpy, scipy and the standard library only (also
  through the probseg modules they import);
* no circle between modules;
* no module imports another module's underscore-prefixed names;
* no source module is longer than 800 lines.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("probseg", "baselines", "benchmarks", "paper_figures")
MAX_LINES = 800
METRICS = ("probseg.metrics", "probseg.label_metrics")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


SOURCES = _sources()


def _is_package(name: str) -> bool:
    return SOURCES[name].name == "__init__.py"


def _resolve(module: str, node: ast.ImportFrom) -> str:
    """Absolute module of a ``from ... import`` in ``module``."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    if not _is_package(module):
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str) -> list[tuple[str, str | None, int]]:
    """``(imported module, imported name or None, line)`` for every import in ``module``."""
    tree = ast.parse(SOURCES[module].read_text(), filename=str(SOURCES[module]))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((a.name, None, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, node)
            if target == "__future__":
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                if sub in SOURCES:  # `from pkg import submodule`
                    out.append((sub, None, node.lineno))
                else:
                    out.append((target, a.name, node.lineno))
    return out


def _project_target(name: str) -> str | None:
    """The project module an imported name refers to (longest known prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in SOURCES:
            return cand
    return None


def _graph() -> dict[str, set[str]]:
    g: dict[str, set[str]] = {m: set() for m in SOURCES}
    for m in SOURCES:
        for target, _name, _line in _imports(m):
            t = _project_target(target)
            if t is not None and t != m:
                g[m].add(t)
    return g


def _is_core(module: str) -> bool:
    return module.startswith("probseg") and not (
        module.startswith(("probseg.segmenters", "probseg.cli_"))
        or module in ("probseg.cli", "probseg.__main__")
    )


def test_the_project_sources_are_found():
    assert "probseg.stitch" in SOURCES and "baselines.zvc" in SOURCES
    assert "probseg.segmenters.em_hsmm" in SOURCES and "benchmarks.compare" in SOURCES


def test_the_import_reader_sees_function_level_and_relative_imports(tmp_path):
    # the reader itself, on the modules it must understand
    found = {t for t, _n, _l in _imports("probseg.segmenters.base")}
    assert "probseg.simreal" in found  # imported inside fit_recordings
    assert "probseg.signal" in found  # relative, at module level


@pytest.mark.parametrize("module", sorted(m for m in SOURCES if _is_core(m)))
def test_core_never_imports_segmenters_baselines_benchmarks_or_figures(module):
    bad = []
    for target, _name, line in _imports(module):
        top = target.split(".")[0]
        if top in ("baselines", "benchmarks", "paper_figures") or target.startswith(
            "probseg.segmenters"
        ):
            bad.append(f"{SOURCES[module].relative_to(ROOT)}:{line} imports {target}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module", sorted(SOURCES))
def test_packages_depend_one_way(module):
    forbidden = {
        "probseg": ("baselines", "benchmarks", "paper_figures"),
        "baselines": ("benchmarks", "paper_figures"),
    }.get(module.split(".")[0], ())
    bad = [
        f"{SOURCES[module].relative_to(ROOT)}:{line} imports {target}"
        for target, _name, line in _imports(module)
        if target.split(".")[0] in forbidden
    ]
    assert not bad, "\n".join(bad)


def test_metrics_need_numpy_scipy_and_the_standard_library_only():
    allowed = {"numpy", "scipy", *sys.stdlib_module_names}
    g = _graph()
    for root in METRICS:
        if root not in SOURCES:
            continue
        seen, todo = set(), [root]
        while todo:
            m = todo.pop()
            if m in seen:
                continue
            seen.add(m)
            for target, _name, line in _imports(m):
                if _project_target(target) is not None:
                    continue
                top = target.split(".")[0]
                assert top in allowed, (
                    f"{root} reaches {target} through {SOURCES[m].relative_to(ROOT)}:{line}"
                )
            todo.extend(g[m])


def test_no_import_circle():
    g = _graph()
    # Tarjan's strongly connected components, iteratively
    index, low, on_stack, stack, comps = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        work = [(v, iter(sorted(g[v])))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        while work:
            node, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(g[w]))))
                    break
                if w in on_stack:
                    low[node] = min(low[node], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    assert not comps, "import circles: " + "; ".join(" <-> ".join(c) for c in comps)


def test_the_circle_finder_finds_a_circle(monkeypatch):
    # a two-module circle planted in the graph is reported
    g = _graph()
    a, b = "probseg.signal", "probseg.stitch"
    g[a] = g[a] | {b}
    monkeypatch.setattr(sys.modules[__name__], "_graph", lambda: g)
    with pytest.raises(AssertionError, match="import circles"):
        test_no_import_circle()


@pytest.mark.parametrize("module", sorted(SOURCES))
def test_no_module_imports_another_modules_private_names(module):
    bad = [
        f"{SOURCES[module].relative_to(ROOT)}:{line} imports {name} from {target}"
        for target, name, line in _imports(module)
        if name is not None and name.startswith("_") and not name.startswith("__")
    ]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module", sorted(SOURCES))
def test_no_module_is_longer_than_800_lines(module):
    n = len(SOURCES[module].read_text().splitlines())
    assert n <= MAX_LINES, f"{SOURCES[module].relative_to(ROOT)} has {n} lines"
