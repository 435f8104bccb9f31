"""README.md is the front page (issue 27): it starts with the two set-up commands, which exist in the Makefile,
stays under 200 lines, and its example runs; the manual is the site under docs/ (tests/docs), and every file the
README links to exists."""

import re
import subprocess
import sys

from conftest import ROOT

README = ROOT / "README.md"


def test_readme_starts_with_the_setup_block():
    text = README.read_text()
    m = re.match(r"# [^\n]+\n\n```sh\n(.*?)\n```", text, re.S)
    assert m, "README.md must start with its title and the ```sh block of make demo / make test"
    commands = [ln.split("#")[0].strip() for ln in m.group(1).splitlines() if ln.split("#")[0].strip()]
    assert commands == ["make demo", "make test"]
    makefile = (ROOT / "Makefile").read_text()
    for target in ("demo", "test", "docs"):
        assert re.search(rf"^{target}:", makefile, re.M), f"Makefile has no target {target}"


def test_sections_are_unique_and_files_it_names_exist():
    text = README.read_text()
    heads = re.findall(r"^## (.+)$", text, re.M)
    assert len(heads) == len(set(heads))
    links = re.findall(r"\]\(((?:examples|notebooks|docs)/[^)#]+)(?:#[^)]*)?\)", text)
    assert any(link.startswith("docs/") for link in links)
    for link in links:
        assert (ROOT / link).exists(), link
    for nb in re.findall(r"`(\w+\.ipynb)`", text):
        assert list((ROOT / "notebooks").rglob(nb)), nb


def test_front_page_is_short_and_links_every_part_of_the_manual():
    text = README.read_text()
    assert len(text.splitlines()) < 200
    for page in ("getting-started/install.md", "getting-started/first-actuator.md", "getting-started/first-robot.md",
                 "tutorials/index.md", "guide/runtime.md", "thesis-results.md", "studies.md", "c-api/index.md",
                 "api/index.md", "architecture.md", "changelog.md"):
        assert f"](docs/{page})" in text, page
    # why each dependency is there: kept on the install page, which the README links
    install = (ROOT / "docs" / "getting-started" / "install.md").read_text()
    assert "Why each dependency is there: numpy (arrays)" in install


def test_the_front_page_example_runs(tmp_path):
    block = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[0]
    assert 8 <= len(block.strip().splitlines()) <= 12  # the 10-line example
    proc = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={**__import__("os").environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.strip()) < 1e-9  # "exact tracking: about 1e-13 rad"
