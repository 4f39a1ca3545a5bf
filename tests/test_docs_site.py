"""The documentation site: every public name is documented, the nav matches docs/, it builds.

Public names of a module: its `__all__` when it has one; otherwise what its source binds at
top level without a leading underscore, counting imports only when re-exported by the
redundant alias `from ._x import Name as Name` (the typing convention every `__init__.py`
here follows).  A name is documented when an API page has a mkdocstrings directive
`::: module.name` for it, or for another public path of the same object (the shapes
re-exported by `opifex.geometry` are documented under `opifex.geometry.shapes`).

The site build itself needs mkdocs and mkdocstrings (`pip install ".[docs]"`) and is skipped
without them; CI installs only `.[test]`.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import json
import pathlib
import pkgutil
import re
import subprocess
import sys
import types

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
API = DOCS / "api"
PACKAGES = ("opifex", "fitting")
DIRECTIVE = re.compile(r"^:::\s*([\w.]+)\s*$", re.M)
# the tags the mkdocs theme, Markdown and mkdocstrings produce
HTML_TAGS = set(
    "a abbr b blockquote body br button code dd details div dl dt em footer form h1 h2 h3 h4 "
    "h5 h6 head header hr html i img input kbd label li link main meta nav noscript ol p path "
    "pre script section small span strong style sub summary sup svg table tbody td th thead "
    "title tr ul".split()
)


def public_modules() -> list[str]:
    """Every importable module of the packages with no `_`-prefixed component."""
    out = []
    for top in PACKAGES:
        out.append(top)
        package = importlib.import_module(top)
        for info in pkgutil.walk_packages(package.__path__, top + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                out.append(info.name)
    return out


def names_from_source(source: str) -> list[str]:
    """Top-level public bindings of a module's source (see the module docstring)."""
    names = []
    for node in ast.parse(source).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.append(node.name)
        elif isinstance(node, ast.ImportFrom | ast.Import):
            names += [a.asname for a in node.names if a.asname is not None and a.asname == a.name]
        elif isinstance(node, ast.Assign):
            names += [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.append(node.target.id)
    return [n for n in names if not n.startswith("_")]


def public_names(modname: str) -> list[str]:
    """Public, non-module names of `modname` (submodules have pages of their own)."""
    module = importlib.import_module(modname)
    if hasattr(module, "__all__"):
        names = list(module.__all__)
    else:
        names = names_from_source(pathlib.Path(module.__file__).read_text(encoding="utf-8"))
    return [n for n in names if not isinstance(getattr(module, n), types.ModuleType)]


def directives() -> dict[str, str]:
    """Every `::: path` of the API pages, mapped to the page that holds it."""
    out = {}
    for page in sorted(API.glob("*.md")):
        for path in DIRECTIVE.findall(page.read_text(encoding="utf-8")):
            out[path] = page.name
    return out


def resolve(path: str):
    modname, _, name = path.rpartition(".")
    return getattr(importlib.import_module(modname), name)


def undocumented(public: dict[str, list[str]], documented: list[str]) -> list[str]:
    """`module.name` of each public name with no directive for it or for its object."""
    paths = set(documented)
    objects = {id(obj) for obj in map(resolve, documented) if _has_identity(obj)}
    missing = []
    for modname, names in public.items():
        module = importlib.import_module(modname)
        for name in names:
            obj = getattr(module, name)
            if f"{modname}.{name}" in paths:
                continue
            if _has_identity(obj) and id(obj) in objects:
                continue
            missing.append(f"{modname}.{name}")
    return missing


def _has_identity(obj) -> bool:
    # classes and functions have one definition site, so two public paths to the same object
    # are one documented object; equal numbers or strings in two modules are not
    return isinstance(obj, type) or callable(obj)


@pytest.fixture(scope="module")
def public() -> dict[str, list[str]]:
    return {m: public_names(m) for m in public_modules()}


def test_public_modules_found(public):
    # the walk must see the packages the brief names, or test (a) would pass vacuously
    for m in (
        "opifex.geometry",
        "opifex.geometry.shapes",
        "opifex.geometry.coordinates",
        "opifex.core",
        "opifex.neural.operators.graph",
        "fitting",
        "fitting.constraints",
        "fitting.losses",
        "fitting.energies",
    ):
        assert m in public, m
    assert "fit_shape" in public["fitting"] and "Circle" in public["opifex.geometry"]
    assert "constraints" not in public["fitting"]  # submodules are not names
    assert "rotation_matrix_2d" not in public["fitting.constraints"]  # plain import
    total = sum(len(v) for v in public.values())
    assert total > 200, total


def test_names_from_source_rule():
    src = (
        "from __future__ import annotations\n"
        "import numpy as np\n"
        "from ._a import A as A, hidden\n"
        "from ._b import B as Bee\n"
        "def f(): pass\n"
        "class K: pass\n"
        "_private = 1\n"
        "CONST = 2\n"
        "alias: int = 3\n"
    )
    assert names_from_source(src) == ["A", "f", "K", "CONST", "alias"]


def test_every_directive_resolves():
    found = directives()
    assert len(found) > 150
    for path, page in found.items():
        try:
            resolve(path)
        except (ImportError, AttributeError) as err:
            pytest.fail(f"docs/api/{page}: `::: {path}` does not resolve ({err})")


def test_every_public_name_is_documented(public):
    missing = undocumented(public, list(directives()))
    assert not missing, (
        "public names without an API entry (add `::: module.name` to a docs/api page): "
        + ", ".join(missing)
    )


def test_a_new_public_name_without_docs_is_caught(public):
    # a name added to fitting's exports with no directive must be reported, and only it
    fake = dict(public)
    fake["fitting"] = [*public["fitting"], "__version__"]
    assert undocumented(fake, list(directives())) == ["fitting.__version__"]
    # dropping one directive reports that name (and only it: nothing else documents it)
    kept = [p for p in directives() if p != "fitting.energies.lj_cluster"]
    assert undocumented(public, kept) == ["fitting.energies.lj_cluster"]
    # a re-export is covered by its object's directive: without the one directive for
    # Circle, both of its public paths are reported
    assert "opifex.geometry.Circle" not in undocumented(public, list(directives()))
    kept = [p for p in directives() if p != "opifex.geometry.shapes.Circle"]
    assert undocumented(public, kept) == [
        "opifex.geometry.Circle",
        "opifex.geometry.shapes.Circle",
    ]


def _nav_files(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [f for item in node for f in _nav_files(item)]
    if isinstance(node, dict):
        return [f for value in node.values() for f in _nav_files(value)]
    raise TypeError(f"unexpected nav entry {node!r}")


def test_nav_matches_docs():
    yaml = pytest.importorskip("yaml")  # installed with flax
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    nav = _nav_files(config["nav"])
    assert len(nav) == len(set(nav)), "a page is listed twice in the nav"
    pages = sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md"))
    assert sorted(nav) == pages, (
        f"in docs/ but not in the nav: {sorted(set(pages) - set(nav))}; "
        f"in the nav but missing: {sorted(set(nav) - set(pages))}"
    )
    top = [next(iter(item)) for item in config["nav"]]
    assert top == [
        "Home",
        "Getting started",
        "User guide",
        "Examples",
        "Choosing a solver",
        "Conventions",
        "Benchmarks",
        "API reference",
    ]


def test_benchmark_page_includes_the_runner_tables():
    page = (DOCS / "benchmarks.md").read_text(encoding="utf-8")
    assert '--8<-- "benchmarks/results/README.md:results"' in page
    readme = (ROOT / "benchmarks" / "results" / "README.md").read_text(encoding="utf-8")
    assert "--8<-- [start:results]" in readme and "--8<-- [end:results]" in readme
    assert (DOCS / "img" / "benchmark-speedups.svg").is_file()


def test_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    site = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    assert "WARNING" not in log, log[-4000:]
    # every directive rendered an entry with its own anchor
    html = "".join(p.read_text(encoding="utf-8") for p in (site / "api").rglob("*.html"))
    absent = [path for path in directives() if f'id="{path}"' not in html]
    assert not absent, absent
    # text such as an inner product <x, y> outside a code span is read as an HTML tag and
    # silently dropped from the page: no tag outside what the theme and Markdown emit
    stray = {
        (page.relative_to(site).as_posix(), tag)
        for page in site.rglob("*.html")
        for tag in re.findall(r"</?([A-Za-z][\w-]*)", page.read_text(encoding="utf-8"))
        if tag.lower() not in HTML_TAGS
    }
    assert not stray, sorted(stray)
    bench = (site / "benchmarks" / "index.html").read_text(encoding="utf-8")
    assert "Circle fit to noisy points" in bench and "benchmark-speedups.svg" in bench
    assert "--8<--" not in bench


@pytest.fixture(scope="module")
def runner():
    """benchmarks/run.py as a module (it imports benchmarks/_common.py by plain name)."""
    bench = str(ROOT / "benchmarks")
    had_common = "_common" in sys.modules
    sys.path.insert(0, bench)
    try:
        spec = importlib.util.spec_from_file_location(
            "bench_runner", ROOT / "benchmarks" / "run.py"
        )
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(bench)
        if not had_common:  # the runner keeps its own reference; free the plain name
            sys.modules.pop("_common", None)
    return module


def test_runner_escapes_pipes_inside_cells(runner):
    table = (
        "| N | time ms | max |param diff| |\n"
        "|---|---|---|\n"
        "| 10 | 1.5 | 4.4e-14 |\n"
        "\n"
        "| a | b |\n"
        "|---|---|\n"
        "| 1 | 2 |"
    )
    out = runner.escape_table_pipes(table).split("\n")
    assert out[0] == "| N | time ms | max \\|param diff\\| |"
    assert out[1:] == table.split("\n")[1:]  # rows that already fit are untouched
    assert runner._cells(out[0]) == runner._cells(out[1]) == 3


def test_summary_merges_every_result(runner, tmp_path, monkeypatch):
    # the merge itself, on a copy of the results (the committed summary.json is refreshed by
    # `python benchmarks/run.py --collect-only`, and may lag a benchmark run on its own)
    for p in runner.RESULTS_DIR.glob("*.json"):
        if p.name != "summary.json":
            (tmp_path / p.name).write_text(p.read_text(encoding="utf-8"), encoding="utf-8")
    (tmp_path / "summary.json").write_text('{"stale": true}', encoding="utf-8")
    monkeypatch.setattr(runner, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(runner, "SUMMARY", tmp_path / "summary.json")
    files = runner.collect_json("2026-01-01 00:00 UTC")
    stems = sorted(p.stem for p in tmp_path.glob("*.json") if p.name != "summary.json")
    assert [p.stem for p in files] == stems and len(stems) >= 10
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert summary["generated"] == "2026-01-01 00:00 UTC"
    assert sorted(summary["benchmarks"]) == stems  # the old summary is not merged into itself
    for stem in stems:
        on_disk = json.loads((tmp_path / f"{stem}.json").read_text(encoding="utf-8"))
        # NaN != NaN: compare the serialised forms
        assert json.dumps(summary["benchmarks"][stem], sort_keys=True) == json.dumps(
            on_disk, sort_keys=True
        ), stem


def test_every_example_is_listed_and_tested():
    # each script in examples/ (not the _helpers) has a row on the examples page and is run
    # by a test (its `_load("name")` call in tests/test_examples*.py)
    scripts = sorted(p.stem for p in (ROOT / "examples").glob("*.py") if not p.stem.startswith("_"))
    page = (DOCS / "examples.md").read_text(encoding="utf-8")
    tests = "".join(
        p.read_text(encoding="utf-8") for p in (ROOT / "tests").glob("test_examples*.py")
    )
    assert scripts, "no examples found"
    assert [s for s in scripts if f"`{s}.py`" not in page] == []
    assert [s for s in scripts if f'_load("{s}")' not in tests] == []
