"""Every picture README.md and docs/ show exists, is made by viz/docs_images.py, and every picture in docs/img/ is
shown somewhere (a stale or orphaned picture fails here, not in a reader's eyes)."""

import re

from conftest import ROOT, viz_script

PICTURE = re.compile(r"\]\(([^)\s]+\.png)\)")  # ![alt](path.png) and [text](path.png)


def referenced() -> dict:
    """{picture path (resolved): [the documents that show it]}."""
    out = {}
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for link in PICTURE.findall(doc.read_text(encoding="utf-8")):
            if "://" in link:
                continue
            out.setdefault((doc.parent / link).resolve(), []).append(doc.name)
    return out


def test_every_referenced_picture_exists_and_comes_from_the_script():
    made = set(viz_script("docs_images").IMAGES)
    refs = referenced()
    assert refs, "no pictures referenced at all: the pattern is wrong"
    missing = [f"{p.relative_to(ROOT)} (in {', '.join(d)})" for p, d in refs.items() if not p.is_file()]
    assert not missing, f"referenced but missing: {missing}"
    img = (ROOT / "docs" / "img").resolve()
    outside = [str(p.relative_to(ROOT)) for p in refs if p.parent != img]
    assert not outside, f"pictures outside docs/img (the script writes there only): {outside}"
    unmade = sorted(p.name for p in refs if p.name not in made)
    assert not unmade, f"not made by viz/docs_images.py (add them to IMAGES): {unmade}"


def test_every_picture_in_docs_img_is_referenced():
    shown = {p.name for p in referenced()}
    orphans = sorted(p.name for p in (ROOT / "docs" / "img").iterdir() if p.name not in shown)
    assert not orphans, f"in docs/img but shown nowhere in README.md or docs/*.md: {orphans}"
    made = set(viz_script("docs_images").IMAGES)
    assert made == shown, f"the script makes pictures nobody shows: {sorted(made - shown)}"
