"""uv.lock, the versions ``make`` installs, agrees with what pyproject.toml asks for.

The first test reads both files (no uv needed); the second asks uv itself (``uv lock --check``,
offline: from the lock and uv's cache), where a uv is at hand as ``make`` finds it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tomllib

import pytest
from conftest import REPO
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name
from packaging.version import Version

PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
LOCK = tomllib.loads((REPO / "uv.lock").read_text())


def _extra_of(marker: str | None) -> str | None:
    m = re.search(r"extra\s*==\s*['\"]([^'\"]+)['\"]", marker or "")
    return m.group(1) if m else None


def _asked() -> set[tuple]:
    """(group, name, specifier, extras) of every requirement in pyproject.toml; group None is the base."""
    project = PYPROJECT["project"]
    groups = {None: project["dependencies"], **project.get("optional-dependencies", {})}
    out = set()
    for group, reqs in groups.items():
        for text in reqs:
            r = Requirement(text)
            out.add((group, canonicalize_name(r.name), r.specifier, frozenset(r.extras)))
    return out


def _locked_project() -> dict:
    (pkg,) = [p for p in LOCK["package"] if p["name"] == PYPROJECT["project"]["name"]]
    return pkg


def _recorded() -> set[tuple]:
    """The same, as uv.lock records the project's own requirements (``[package.metadata] requires-dist``)."""
    out = set()
    for d in _locked_project()["metadata"]["requires-dist"]:
        out.add((_extra_of(d.get("marker")), canonicalize_name(d["name"]), SpecifierSet(d.get("specifier", "")),
                 frozenset(d.get("extras", ()))))
    return out


def test_the_lock_records_exactly_the_requirements_of_pyproject():
    assert _recorded() == _asked()
    assert LOCK["requires-python"] == PYPROJECT["project"]["requires-python"]
    assert sorted(_locked_project().get("metadata", {}).get("provides-extras", ())) == \
        sorted(PYPROJECT["project"].get("optional-dependencies", {}))


def test_every_locked_version_satisfies_pyproject():
    """Each requirement has a locked package, and every version locked for it (one per Python range
    where they fork) is one the specifier allows."""
    versions: dict[str, list[Version]] = {}
    for p in LOCK["package"]:
        versions.setdefault(canonicalize_name(p["name"]), []).append(Version(p["version"]))
    for group, name, spec, _extras in _asked():
        assert versions.get(name), (group, name)
        bad = [str(v) for v in versions[name] if not spec.contains(v, prereleases=True)]
        assert not bad, (name, str(spec), bad)


def _uv() -> str | None:
    for cand in (os.environ.get("UV"), shutil.which("uv"), str(REPO / ".tools" / "bin" / "uv")):
        if cand and os.access(cand, os.X_OK):
            return cand
    return None


def test_uv_finds_the_lock_up_to_date():
    uv = _uv()
    if uv is None:
        pytest.skip("no uv on PATH or in .tools/ (make installs one there)")
    r = subprocess.run([uv, "lock", "--check", "--offline"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
