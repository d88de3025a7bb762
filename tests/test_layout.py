"""docs/layout.md (the layout table the README links to) names real folders, and every
package folder of the installed code is in it."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "layout.md"


def layout_folders() -> list[str]:
    """The folders of the table's first column (``| `path/` | ... |``)."""
    return re.findall(r"^\| `([^`]+/)` \|", PAGE.read_text(), flags=re.M)


def test_every_folder_of_the_table_exists():
    folders = layout_folders()
    assert len(folders) >= 10
    missing = [f for f in folders if not (ROOT / f).is_dir()]
    assert missing == [], f"docs/layout.md names folders that do not exist: {missing}"


def test_every_package_folder_is_in_the_table():
    """Each sub-package of pystanfldcrf/ down to an experiment (pystanfldcrf/X/ and
    pystanfldcrf/experiments/X/) has a row; deeper folders (report/, studies/) are named in
    their parent's row."""
    listed = set(layout_folders())
    packages = [p.parent for p in ROOT.glob("pystanfldcrf/*/__init__.py")]
    packages += [p.parent for p in ROOT.glob("pystanfldcrf/experiments/*/__init__.py")]
    unlisted = sorted(f"{p.relative_to(ROOT).as_posix()}/" for p in packages
                      if f"{p.relative_to(ROOT).as_posix()}/" not in listed)
    assert unlisted == [], f"add to docs/layout.md: {unlisted}"
    text = PAGE.read_text()
    for sub in ROOT.glob("pystanfldcrf/experiments/*/*/__init__.py"):
        assert f"`{sub.parent.name}/`" in text, f"docs/layout.md does not name {sub.parent}"
