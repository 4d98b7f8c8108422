"""The documentation: every relative link and image of README.md and docs/
exists, the README stays a page, and a sweep's report is published into docs/
by the project's command (results pages are written by the project, not by
hand)."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from test_sweep import needs_engines, sweep_cmd, write_sweep

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#+\s+(.*)$", re.M)


def pages() -> list[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))


def anchor(heading: str) -> str:
    """The anchor a forge gives a heading (GitHub's rule: lower case, spaces to
    '-', every character but letters, digits, '-' and '_' dropped)."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def links(page: Path):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # code is not linked
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    for target in LINK.findall(text):
        if "://" in target or target.startswith("mailto:"):
            continue
        yield target


def test_every_relative_link_and_image_exists():
    broken = []
    for page in pages():
        for target in links(page):
            path, _, frag = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target} (no such file)")
            elif frag and dest.suffix == ".md":
                anchors = {anchor(h) for h in HEADING.findall(dest.read_text())}
                if frag not in anchors:
                    broken.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken, "\n".join(broken)


def test_the_link_check_finds_a_broken_link(tmp_path):
    # the check itself can fail: a missing image and a missing heading are found
    page = tmp_path / "p.md"
    page.write_text("# Top\n![x](figures/none.png) [y](#nowhere) [z](#top)\n")
    targets = list(links(page))
    assert targets == ["figures/none.png", "#nowhere", "#top"]
    assert not (tmp_path / "figures/none.png").exists()
    assert {anchor(h) for h in HEADING.findall(page.read_text())} == {"top"}


def test_anchor_follows_the_forge_rule():
    assert anchor("3D beds (`box.dimensions = 3`)") == "3d-beds-boxdimensions--3"
    assert anchor("Sweep files, replicas, continuations, execution") == \
        "sweep-files-replicas-continuations-execution"


def test_every_image_lives_in_docs_figures():
    for page in pages():
        for target in links(page):
            if target.lower().endswith((".png", ".svg", ".jpg")):
                dest = (page.parent / target).resolve()
                assert (ROOT / "docs" / "figures") in dest.parents, (page, target)


def test_the_readme_is_a_page():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 260, len(lines)  # issue 20: 'at most about 250 lines'
    head = "\n".join(lines[:40])
    assert "make sweep" in head and "make test" in head and "![" in head


@needs_engines
def test_a_report_is_published_with_its_figures(tmp_path):
    sweep_file = write_sweep(tmp_path, engines=("edmd",))
    out = tmp_path / "out"
    subprocess.run(sweep_cmd(sweep_file, out), check=True, capture_output=True)
    docs = tmp_path / "docs"
    docs.mkdir()
    proc = subprocess.run([sys.executable, "-m", "pycoupling", "report", str(out),
                           "--publish", str(docs)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    page = docs / "results" / "tiny.md"
    text = page.read_text()
    assert f"pycoupling report {out} --publish {docs}" in text
    images = [t for t in links(page) if t.endswith(".png")]
    assert images, "the tiny sweep's report has figures"
    for target in images:
        assert target.startswith("../figures/tiny/"), target
        assert (page.parent / target).resolve().is_file(), target


def test_publish_refuses_a_missing_docs_folder(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pycoupling", "report", str(tmp_path),
                           "--publish", str(tmp_path / "none")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--publish" in proc.stderr
