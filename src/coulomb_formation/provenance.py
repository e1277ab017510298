"""Where a result came from: the package version, the git commit and the date it was made.

Every result and report file records them (result.nc and zarr attributes, summary.json,
tuning.json, the reproduction report): `record` for JSON, `attributes` for NetCDF/zarr (no
None there), `line` for text. The commit is read from the checkout the package is imported
from (``src/coulomb_formation`` in a git working tree or worktree), by reading ``.git`` files
(no ``git`` process); it is None for an installed package or when it cannot be read.
"""

from __future__ import annotations

import datetime
import functools
from pathlib import Path


def version() -> str:
    """The package version (``coulomb_formation.__version__``)."""
    from coulomb_formation import __version__

    return __version__


@functools.cache
def git_commit() -> str | None:
    """The full commit hash checked out in the git working tree that holds this package, or
    None (not a checkout, or its files cannot be read). Cached for the process."""
    root = Path(__file__).resolve().parents[2]  # src layout: ROOT/src/coulomb_formation
    if not (root / "src" / "coulomb_formation").is_dir():
        return None
    try:
        return _read_head(root / ".git")
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def _read_head(dot_git: Path) -> str | None:
    """HEAD's commit from a ``.git`` folder, or a ``.git`` file (``gitdir: ...``, worktrees)."""
    if dot_git.is_file():
        text = dot_git.read_text().strip()
        if not text.startswith("gitdir:"):
            return None
        git_dir = (dot_git.parent / text.removeprefix("gitdir:").strip()).resolve()
    elif dot_git.is_dir():
        git_dir = dot_git
    else:
        return None
    common = git_dir
    if (git_dir / "commondir").is_file():
        common = (git_dir / (git_dir / "commondir").read_text().strip()).resolve()
    head = (git_dir / "HEAD").read_text().strip()
    if not head.startswith("ref:"):
        return _hash(head)
    ref = head.removeprefix("ref:").strip()
    for folder in (git_dir, common):
        if (folder / ref).is_file():
            return _hash((folder / ref).read_text().strip())
    packed = common / "packed-refs"
    if packed.is_file():
        for row in packed.read_text().splitlines():
            parts = row.split()
            if len(parts) == 2 and parts[1] == ref:
                return _hash(parts[0])
    return None


def _hash(text: str) -> str | None:
    return text if len(text) == 40 and all(c in "0123456789abcdef" for c in text) else None


def now_utc() -> str:
    """The current time, UTC, ISO 8601 to the second: ``2026-05-04T13:02:11Z``."""
    now = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    return now.isoformat().replace("+00:00", "Z")


def record() -> dict[str, str | None]:
    """For JSON files: {"version", "commit" (None when unknown), "created_utc"}."""
    return {"version": version(), "commit": git_commit(), "created_utc": now_utc()}


def attributes() -> dict[str, str]:
    """For NetCDF and zarr attributes: coulomb_formation_version, coulomb_formation_commit
    (only when known) and created_utc."""
    out = {"coulomb_formation_version": version(), "created_utc": now_utc()}
    commit = git_commit()
    if commit:
        out["coulomb_formation_commit"] = commit
    return out


def from_attributes(attrs) -> dict[str, str | None]:
    """`record` of a file made earlier, from its `attributes` (None where absent)."""
    return {
        "version": attrs.get("coulomb_formation_version"),
        "commit": attrs.get("coulomb_formation_commit"),
        "created_utc": attrs.get("created_utc"),
    }


def line(rec: dict[str, str | None] | None = None) -> str:
    """One line for a report: ``coulomb-formation 0.1.0, commit 776c266ab0de, 2026-...Z``."""
    rec = rec if rec is not None else record()
    commit = rec.get("commit")
    parts = [f"coulomb-formation {rec.get('version')}"]
    parts.append(f"commit {commit[:12]}" if commit else "commit unknown")
    if rec.get("created_utc"):
        parts.append(str(rec["created_utc"]))
    return ", ".join(parts)
