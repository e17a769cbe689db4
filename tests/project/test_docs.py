"""The documentation cannot rot: README.md and docs/*.md are checked against the code and the repo.

* Every ```python block runs (``python no-run`` blocks are skipped, and must stay few). Each block
  runs in a fresh working directory whose ``data/`` is a private copy of the session's ``tiny``
  build (:func:`conftest.tiny_build`), so an example written for the data dir ``make run`` leaves
  (``Catalog("data")``, ``latest_set("paper")``) runs as a user would paste it. The one
  substitution: the string literal ``"paper"`` is read as ``"tiny"`` (:data:`SUBSTITUTIONS`).
* Every relative link names an existing file, and every ``#anchor`` a heading of that page
  (GitHub's anchor rule).
* Every repository path quoted in backticks (``rplan/...``, ``bench/...``, ...) exists.
* The README stays the user's page: short, the two commands first, no diary in headings.
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path

import pytest

from conftest import REPO, copy_data

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
#: What a doc example names, and what the test runs instead (the tiny build stands in for `make run`'s).
SUBSTITUTIONS = {'"paper"': '"tiny"'}
NO_RUN = "no-run"
MAX_NO_RUN = 3
README_MAX_LINES = 200
FENCE = re.compile(r"^(`{3,}|~{3,})(.*)$")


@dataclass(frozen=True)
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    info: str
    source: str

    @property
    def lang(self) -> str:
        return self.info.split()[0] if self.info.split() else ""

    @property
    def name(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line}"


def split_page(page: Path) -> tuple[list[Block], list[tuple[int, str]]]:
    """The fenced blocks of ``page``, and its other lines (number, text): prose, headings, tables."""
    blocks, prose = [], []
    fence, start, info, body = None, 0, "", []
    for n, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
        m = FENCE.match(line)
        if fence is None:
            if m:
                fence, start, info, body = m.group(1), n, m.group(2).strip(), []
            else:
                prose.append((n, line))
        elif line.strip() == fence:
            blocks.append(Block(page, start, info, "\n".join(body) + "\n"))
            fence = None
        else:
            body.append(line)
    assert fence is None, f"{page.relative_to(REPO)}:{start}: unclosed code fence"
    return blocks, prose


def python_blocks() -> list[Block]:
    return [b for p in PAGES for b in split_page(p)[0] if b.lang == "python"]


def headings(page: Path) -> list[str]:
    return [re.sub(r"^#+\s*", "", t).strip() for _, t in split_page(page)[1] if re.match(r"^#{1,6}\s", t)]


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, markup and punctuation dropped, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links keep their text
    text = unicodedata.normalize("NFC", text.replace("`", "")).strip().lower()
    text = "".join(c for c in text if c.isalnum() or c in " -_")
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for h in headings(page):
        a = anchor(h)
        k = seen.get(a, 0)
        out.add(a if k == 0 else f"{a}-{k}")
        seen[a] = k + 1
    return out


def prose_without_code(text: str) -> str:
    return re.sub(r"`[^`]*`", "", text)


# --- the examples run ------------------------------------------------------------------------
BLOCKS = python_blocks()


def test_there_are_examples_and_few_are_exempt():
    assert len(BLOCKS) >= 5, [b.name for b in BLOCKS]
    skipped = [b.name for b in BLOCKS if NO_RUN in b.info.split()[1:]]
    assert len(skipped) <= MAX_NO_RUN, skipped


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: b.name)
def test_python_example_runs(block: Block, tiny_build, tmp_path, monkeypatch):
    if NO_RUN in block.info.split()[1:]:
        pytest.skip("marked no-run")
    copy_data(tiny_build.data, tmp_path / "data")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RPLAN_DATA_DIR", raising=False)
    src = block.source
    for old, new in SUBSTITUTIONS.items():
        src = src.replace(old, new)
    # pad so that a traceback's line numbers are the page's
    code = compile("\n" * block.line + src, str(block.page), "exec")
    exec(code, {"__name__": "__doc_example__"})


# --- links, anchors and paths ----------------------------------------------------------------
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
REPO_PATH = re.compile(r"`((?:rplan|pipeline|dashboards|bench|tests|docs)/[\w./-]*)`")
PATH_SUFFIXES = (".py", ".md", ".json", ".toml", ".png", ".j2", ".txt", "/")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_links_point_to_existing_files_and_anchors(page: Path):
    bad = []
    for n, line in split_page(page)[1]:
        for target in LINK.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, mailto:, ...
                continue
            path, _, frag = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                bad.append(f"{page.name}:{n}: {target}: no such file")
            elif frag and dest.suffix == ".md" and frag not in anchors(dest):
                bad.append(f"{page.name}:{n}: {target}: no heading with anchor #{frag} in {dest.name}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_quoted_repository_paths_exist(page: Path):
    missing = []
    for n, line in split_page(page)[1]:
        for p in REPO_PATH.findall(line):
            if p.endswith(PATH_SUFFIXES) and not (REPO / p).exists():
                missing.append(f"{page.name}:{n}: {p}")
    assert not missing, "\n".join(missing)


# --- the README is the user's page -----------------------------------------------------------
def test_readme_is_short_and_starts_with_the_two_commands():
    lines = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) < README_MAX_LINES, len(lines)
    assert lines[0].startswith("# rplan"), lines[0]
    first = split_page(REPO / "README.md")[0][0]
    assert first.lang == "sh" and first.line <= 4, first
    assert "make run" in first.source and "make test" in first.source


def test_readme_links_every_docs_page():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    index = (REPO / "docs" / "README.md").read_text(encoding="utf-8")
    for page in PAGES[1:]:
        if page.name == "README.md":
            assert "docs/README.md" in text
            continue
        assert f"docs/{page.name}" in text, f"README.md does not link docs/{page.name}"
        assert f"({page.name}" in index, f"docs/README.md does not list {page.name}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_diary_in_headings_or_prose(page: Path):
    bad = [h for h in headings(page) if re.search(r"\bissues?\b|\b[0-9a-f]{7,40}\b", h, re.I)]
    for n, line in split_page(page)[1]:
        words = prose_without_code(line)
        if re.search(r"\bissue\s*#?\d+|\bcommit\s+[0-9a-f]{7,40}\b|\(issue:", words, re.I):
            bad.append(f"{page.name}:{n}: {line.strip()}")
    assert not bad, "\n".join(bad)


#: ``<!-- quote bench/FILE.md "HEADING" -->`` before a table: the table is the first one under that heading
#: of the script's output file, verbatim (so a figure copied into the docs cannot drift from what printed it).
QUOTE = re.compile(r'<!-- quote (\S+) "([^"]+)" -->')


def _first_table(lines: list[str], start: int) -> list[str]:
    i = start
    while i < len(lines) and not lines[i].startswith("|"):
        i += 1
    out = []
    while i < len(lines) and lines[i].startswith("|"):
        out.append(lines[i].rstrip())
        i += 1
    return out


def _quotes():
    for page in PAGES:
        lines = page.read_text(encoding="utf-8").splitlines()
        for n, line in enumerate(lines):
            m = QUOTE.search(line)
            if m:
                yield pytest.param(page, lines, n, m.group(1), m.group(2), id=f"{page.name}:{n + 1}")


@pytest.mark.parametrize("page, lines, n, source, heading", list(_quotes()))
def test_quoted_tables_are_the_scripts_output(page, lines, n, source, heading):
    src = (REPO / source).read_text(encoding="utf-8").splitlines()
    at = [i for i, s in enumerate(src) if s.lstrip("#").strip() == heading]
    assert at, f"{page.name}:{n + 1}: {source} has no heading {heading!r}"
    want = _first_table(src, at[0] + 1)
    assert want, f"{source}: no table under {heading!r}"
    assert _first_table(lines, n + 1) == want, f"{page.name}:{n + 1}: the table differs from {source} ({heading})"


def test_the_results_page_quotes_its_scripts():
    assert len(list(_quotes())) >= 3
