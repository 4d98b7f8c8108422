"""A sweep's report published into the project's documentation.

The results pages of docs/ are written by the project, never by hand: this
copies a sweep folder's report.md to DOCS/results/NAME.md, with a header that
says which command wrote it, when, and from which code (the git commits that
the runs' summaries record), and its figures to DOCS/figures/NAME/, the one
folder of the documentation's images, with the links rewritten to them.
NAME is the sweep's name (its plan's).
"""
from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

from ..errors import PathError
from ..results import read_summary, write_atomic
from ..sweepplan import read_plan

IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)")


def _commits(out: Path, folders) -> list[str]:
    """The distinct 'COMMIT' or 'COMMIT (tree differed)' of the sweep's finished runs."""
    seen = []
    for folder in folders:
        prov = (read_summary(out / "runs" / folder) or {}).get("provenance") or {}
        commit = prov.get("git_commit")
        if commit is None:
            continue
        label = commit[:10] + (" (tree differed)" if prov.get("git_dirty") else "")
        if label not in seen:
            seen.append(label)
    return seen


def publish_report(out: str | Path, docs: str | Path) -> Path:
    """Copy OUT/report.md (written first by pycoupling.report.write_report) to
    DOCS/results/NAME.md and the images it links to DOCS/figures/NAME/;
    returns the page's path.  A report that links an image it lacks is refused
    (PathError) before anything is written."""
    out, docs = Path(out), Path(docs)
    report = out / "report.md"
    if not report.is_file():
        raise PathError(f"{str(out)!r} has no report.md: run `pycoupling report {out}` first")
    if not docs.is_dir():
        raise PathError(f"--publish {docs}: no such folder")
    plan = read_plan(out)
    name = plan.name
    text = report.read_text()
    images = [m.group(2) for m in IMAGE.finditer(text) if "://" not in m.group(2)]
    missing = [i for i in images if not (out / i).is_file()]
    if missing:
        raise PathError(f"{report} links images it lacks: {', '.join(missing)}")
    fig_dir = docs / "figures" / name
    fig_dir.mkdir(parents=True, exist_ok=True)
    for image in images:
        shutil.copyfile(out / image, fig_dir / Path(image).name)

    def relink(m: re.Match) -> str:
        if "://" in m.group(2):
            return m.group(0)
        return f"![{m.group(1)}](../figures/{name}/{Path(m.group(2)).name})"

    commits = _commits(out, plan.runs["folder"])
    header = [f"<!-- Written by `pycoupling report {out} --publish {docs}` on "
              f"{time.strftime('%Y-%m-%d')}: edit the sweep or the report code, not this page. -->",
              "",
              f"> The report of the sweep `{name}`, published from its folder `{out}` on "
              f"{time.strftime('%Y-%m-%d')} by `pycoupling report {out} --publish {docs}`. "
              f"Its runs were made by the code at commit "
              f"{', '.join(commits) if commits else 'unknown (an installed copy)'}. "
              "The sweep's own command is under 'Commands'; its cost under 'Runs'.", ""]
    page = docs / "results" / f"{name}.md"
    page.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(page, "\n".join(header) + IMAGE.sub(relink, text))
    return page
