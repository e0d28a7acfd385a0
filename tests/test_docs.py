"""The user documentation stays self-contained and true to the code: README.md and docs/*.md.

A clone has only what is in the repository, so the pages must not send readers
to files outside it, nor to issue numbers; every relative link must resolve;
the HTTP page must cover every route the app really serves; and the README
keeps the two set-up commands that CI reads (`.ci/run` takes the line two
after ``<!-- test-command -->``).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = [README, *sorted(DOCS.glob("*.md"))]
README_MAX_LINES = 200

FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
# [text](target) and ![alt](target); the target ends at whitespace (a title may follow) or the closing parenthesis
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_LINK = re.compile(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.M)
HTML_LINK = re.compile(r"<(?:a|img)\s[^>]*?(?:href|src)=\"([^\"]+)\"", re.I)
ISSUE_NUMBER = re.compile(r"\bissues?\s*#?\s*\d+|(?<![\w/&])#\d+\b", re.I)


def _rel(page: Path) -> str:
    return str(page.relative_to(ROOT))


def _prose(text: str) -> str:
    """The text without fenced code blocks and inline code (where a link or a path is an example, not a link)."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def _links(text: str) -> list[str]:
    prose = _prose(text)
    return LINK.findall(prose) + REFERENCE_LINK.findall(prose) + HTML_LINK.findall(prose)


def _is_external(target: str) -> bool:
    return bool(re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I)) or target.startswith("#")


def test_pages_exist():
    expected = {"README.md", "design.md", "cli.md", "sweeps.md", "http-api.md", "file-formats.md",
                "deployment.md", "benchmarks.md"}
    missing = sorted(name for name in expected if not (DOCS / name).is_file())
    assert not missing, f"docs/ lacks {missing}"


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_no_pointers_outside_the_repository(page: Path):
    lines = page.read_text(encoding="utf-8").splitlines()
    for needle in ("../shared", "DESIGN.md", "DESIGN section"):
        at = [i + 1 for i, line in enumerate(lines) if needle in line]
        assert not at, f"{_rel(page)} line(s) {at} mention {needle!r}, which a clone does not have"
    found = [(i + 1, m) for i, line in enumerate(lines) for m in ISSUE_NUMBER.findall(line)]
    assert not found, f"{_rel(page)} cites issue numbers (line, text) {found}: user documentation says what, not which ticket"


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped (not hyphens), spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().replace("`", "").lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    return {_slug(m) for m in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, re.M)}


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_relative_links_resolve(page: Path):
    broken = []
    for target in _links(page.read_text(encoding="utf-8")):
        if _is_external(target):
            if target.startswith("#") and target[1:] not in _anchors(page):
                broken.append(target)
            continue
        path, _, fragment = target.split("?", 1)[0].partition("#")
        dest = page.parent / path
        if not dest.exists():
            broken.append(target)
        elif fragment and dest.suffix == ".md" and fragment not in _anchors(dest):
            broken.append(target)
    assert not broken, f"{_rel(page)} links to files or headings that do not exist: {broken}"


def test_slugs_follow_github():
    assert _slug("9. Matching (`gamut/match/`, `api/`)") == "9-matching-gamutmatch-api"
    assert _slug("`POST /v1/match`") == "post-v1match"
    assert _slug("The service's settings") == "the-services-settings"


def test_link_check_sees_links():
    """The link pattern finds the links it must check (and skips those in code)."""
    text = "See [the CLI](docs/cli.md#exit), ![lobes](img/a.png \"t\"), `[x](not-a-link.md)`, [web](https://x.org).\n" \
           "```\n[y](in-a-fence.md)\n```\n[ref]: ./other.md\n"
    assert _links(text) == ["docs/cli.md#exit", "img/a.png", "https://x.org", "./other.md"]


def test_readme_links_every_docs_page():
    text = _prose(README.read_text(encoding="utf-8"))
    linked = {Path(t.split("#", 1)[0]).as_posix() for t in _links(text) if not _is_external(t)}
    pages = {f"docs/{p.name}" for p in sorted(DOCS.glob("*.md"))}
    missing = sorted(pages - linked)
    assert not missing, f"README.md's 'where to go next' does not link {missing}"


def test_docs_index_lists_every_page():
    index = DOCS / "README.md"
    linked = {t.split("#", 1)[0] for t in _links(index.read_text(encoding="utf-8")) if not _is_external(t)}
    pages = {p.name for p in DOCS.glob("*.md") if p.name != "README.md"}
    missing = sorted(pages - linked)
    assert not missing, f"docs/README.md does not list {missing}"


def test_http_page_covers_every_route():
    pytest.importorskip("fastapi")
    from api.app import create_app
    from api.settings import Settings

    paths = create_app(Settings(db_url="sqlite://"), store=None, rate=None).openapi()["paths"]
    assert "/v1/match" in paths  # the schema is the real one
    text = (DOCS / "http-api.md").read_text(encoding="utf-8")
    missing = sorted(p for p in paths if p not in text)
    assert not missing, f"docs/http-api.md does not mention {missing}"
    methods = sorted(f"{m.upper()} {p}" for p, ops in paths.items() for m in ops if f"{m.upper()} {p}" not in text)
    assert not methods, f"docs/http-api.md does not document {methods}"


@pytest.mark.parametrize("marker", ["<!-- main-command -->", "<!-- test-command -->"])
def test_readme_keeps_its_commands(marker: str):
    lines = README.read_text(encoding="utf-8").splitlines()
    assert lines.count(marker) == 1, f"README.md must hold {marker} exactly once"
    i = lines.index(marker)
    fence, command, close = lines[i + 1:i + 4]
    assert fence == "```", f"the line after {marker} must open a fence"
    assert command.strip() and not command.startswith("```"), f"no command after {marker}"
    assert close == "```", f"the command after {marker} must be one line, then the fence closes"
    if marker == "<!-- test-command -->":
        assert "pytest" in command  # what .ci/run runs
    else:
        assert "gamut quickstart" in command


def test_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n < README_MAX_LINES, f"README.md has {n} lines; keep it under {README_MAX_LINES}, the rest goes in docs/"
