"""README.md is the user's manual: it starts with the two set-up commands, which exist in the Makefile,
and its `##` topics are unique (other sections are edited independently)."""

import re

from conftest import ROOT


def test_readme_starts_with_the_setup_block():
    text = (ROOT / "README.md").read_text()
    m = re.match(r"# [^\n]+\n\n```sh\n(.*?)\n```", text, re.S)
    assert m, "README.md must start with its title and the ```sh block of make demo / make test"
    commands = [ln.split("#")[0].strip() for ln in m.group(1).splitlines() if ln.split("#")[0].strip()]
    assert commands == ["make demo", "make test"]
    makefile = (ROOT / "Makefile").read_text()
    for target in ("demo", "test"):
        assert re.search(rf"^{target}:", makefile, re.M), f"Makefile has no target {target}"


def test_sections_are_unique_and_files_it_names_exist():
    text = (ROOT / "README.md").read_text()
    heads = re.findall(r"^## (.+)$", text, re.M)
    assert len(heads) == len(set(heads))
    for link in re.findall(r"\]\(((?:examples|notebooks)/[^)]+)\)", text):
        assert (ROOT / link).is_file(), link
    for nb in re.findall(r"`(\w+\.ipynb)`", text):
        assert (ROOT / "notebooks" / nb).is_file(), nb
