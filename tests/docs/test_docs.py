"""The documentation site (issue 27): `make docs` builds docs/ with warnings as errors, and what its pages name
exists. These checks were the README's while it was the manual (tests/test_readme.py keeps the front page's)."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
import yaml

from conftest import ROOT

DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))
TUTORIALS = sorted((ROOT / "notebooks" / "tutorials").glob("*.ipynb"))
# a repository path in a code span: examples/my_models.py, runtime/c/estimator.h, tests/sanitize/ (no patterns)
REPO_PATH = re.compile(r"`((?:examples|notebooks|tests|bench|runtime|symbolic|generated)/[\w./-]*)`")


def _build(config: Path, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "--site-dir",
                           str(site)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"})


def _nav_pages(nav) -> list[str]:
    out = []
    for item in nav:
        value = next(iter(item.values())) if isinstance(item, dict) else item
        out += _nav_pages(value) if isinstance(value, list) else [value]
    return out


def test_site_builds_with_warnings_as_errors(tmp_path):
    proc = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-4000:]
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    for page in _nav_pages(config["nav"]):
        html = tmp_path / "site" / ("index.html" if page == "index.md" else page.replace("index.md", "").removesuffix(
            ".md") + "/index.html")
        assert html.is_file(), page
    # the API reference is rendered from the docstrings, not empty headings
    spatial = (tmp_path / "site" / "api" / "spatial" / "index.html").read_text()
    assert 'id="symbolic.spatial.robots.find_robot"' in spatial and "example_robot_data.load(name)" in spatial
    runtime = (tmp_path / "site" / "api" / "runtime" / "index.html").read_text()
    assert 'id="runtime.simulate.simulate"' in runtime and 'id="runtime.controllers.FeedbackLinearization"' in runtime


@pytest.mark.slow
def test_strict_build_fails_on_a_broken_link_anchor_or_reference(tmp_path):
    """Negative control: the same site with a link to no page, an anchor no page has, a cross-reference to no
    name, and (second build) an API entry for a module that does not exist, fails, naming each."""
    import shutil

    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs)
    text = (ROOT / "mkdocs.yml").read_text()
    config = tmp_path / "mkdocs.yml"
    config.write_text(text.replace("docs_dir: docs", f"docs_dir: {docs}").replace("paths: [.]", f"paths: [{ROOT}]"))
    with open(docs / "guide" / "cli.md", "a") as f:
        f.write("\nSee [nowhere](no-such-page.md), [an anchor](runtime.md#no-such-anchor) and "
                "[`simulate`][runtime.simulate.no_such_name].\n")
    proc = _build(config, tmp_path / "site")
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    for needle in ("no-such-page.md", "#no-such-anchor", "runtime.simulate.no_such_name", "Aborted with 3 warnings"):
        assert needle in out, (needle, out[-3000:])
    shutil.copy(DOCS / "guide" / "cli.md", docs / "guide" / "cli.md")
    with open(docs / "api" / "collision.md", "a") as f:
        f.write("\n::: runtime.no_such_module\n")
    proc = _build(config, tmp_path / "site")
    assert proc.returncode != 0 and "runtime.no_such_module could not be found" in proc.stderr, proc.stderr[-3000:]


def test_every_page_has_one_title_and_titles_are_unique():
    titles = {}
    for page in PAGES:
        lines = page.read_text().splitlines()
        assert lines and lines[0].startswith("# "), f"{page.relative_to(ROOT)} must start with its '# ' title"
        fences = 0
        for ln in lines[1:]:
            fences += ln.startswith("```")
            assert fences % 2 == 1 or not ln.startswith("# "), f"{page.relative_to(ROOT)}: a second '# ' title {ln!r}"
        titles.setdefault(lines[0], []).append(page.name)
    assert not {t: p for t, p in titles.items() if len(p) > 1}


def test_repository_files_the_pages_name_exist():
    missing = [(page.relative_to(DOCS).as_posix(), path) for page in PAGES
               for path in REPO_PATH.findall(page.read_text()) if not (ROOT / path).exists()]
    assert not missing, missing
    named = {path for page in PAGES for path in REPO_PATH.findall(page.read_text())}
    assert "examples/my_models.py" in named and "examples/realtime_loop.c" in named  # the regex finds them


def test_notebooks_the_pages_name_exist():
    names = {nb for page in PAGES for nb in re.findall(r"`(?:notebooks/(?:tutorials/)?)?(\w+\.ipynb)`",
                                                        page.read_text())}
    have = {p.name for p in (ROOT / "notebooks").rglob("*.ipynb")}
    assert names and names <= have, names - have
    assert {p.name for p in TUTORIALS} <= names  # every tutorial is described on a page


def _documented() -> set[str]:
    """Every `::: module` of the API pages, and module.member for the members it lists (or all of a module
    without a list)."""
    out = set()
    for page in (DOCS / "api").glob("*.md"):
        text = page.read_text()
        for m in re.finditer(r"^::: ([\w.]+)\n((?:    .*\n|\n)*)", text, re.M):
            mod, opts = m.group(1), m.group(2)
            out.add(mod)
            members = re.search(r"members: \[([^\]]*)\]", opts, re.S)
            if members:
                out.update(f"{mod}.{name.strip()}" for name in members.group(1).split(",") if name.strip())
            else:
                out.add(f"{mod}.*")
    return out


def _imports(path: Path) -> list[tuple[str, str | None]]:
    nb = nbformat.read(path, as_version=4)
    found = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        source = "\n".join(ln for ln in cell.source.splitlines() if not ln.lstrip().startswith(("%", "!")))
        for node in ast.walk(ast.parse(source)):  # IPython magics (%matplotlib inline) left out
            if isinstance(node, ast.ImportFrom) and node.module:
                found += [(node.module, a.name) for a in node.names]
            elif isinstance(node, ast.Import):
                found += [(a.name, None) for a in node.names]
    return found


def _is_documented(mod: str, name: str | None, documented: set[str]) -> bool:
    if name is None:
        return mod in documented
    if f"{mod}.{name}" in documented or f"{mod}.*" in documented or f"{mod}.{name}" in {
            d.rsplit(".", 1)[0] for d in documented}:
        return True
    # a package re-exports what its submodules define: runtime.simulate is documented as runtime.simulate.simulate
    return any(d.startswith(f"{mod}.") and d.endswith(f".{name}") for d in documented)


@pytest.mark.parametrize("path", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorials_import_only_what_the_api_reference_documents(path):
    documented = _documented()
    project = ("symbolic", "runtime", "generated")
    used = [(m, n) for m, n in _imports(path) if m.split(".")[0] in project]
    assert used, f"{path.name} imports nothing of the project"
    undocumented = [(m, n) for m, n in used if not _is_documented(m, n, documented)]
    assert not undocumented, f"{path.name} imports {undocumented}, which the API reference (docs/api) does not document"


def test_the_documented_check_refuses_internal_modules():
    documented = _documented()
    assert _is_documented("runtime", "simulate", documented)
    assert _is_documented("symbolic.spatial.robots", "find_robot", documented)
    assert not _is_documented("symbolic.derive.lie", "lie_derivative", documented)
    assert not _is_documented("runtime.scenarios", "SCENARIOS", documented)
