"""What ``rplan verify`` checks of one artefact directory, for every reader that must trust one
(``rplan verify``, ``rplan build``'s up-to-date check).

The store's check (:func:`rplan.store.artefact.verify`: the manifest sealed and at its address, every
file's size and SHA-256, nothing unlisted), then per kind the content: a dataset's partitions' row
counts (:func:`rplan.store.dataset.verify`), a plan's id recomputed from its content and compared
with its directory's name (:func:`rplan.plan.io.load_plan`).
"""

from __future__ import annotations

from pathlib import Path

from rplan.plan.io import load_plan
from rplan.store import artefact, dataset


def artefact_problems(d: Path) -> list[str]:
    """Every problem of the artefact ``d``, one line each (empty when sound)."""
    problems = artefact.verify(d)
    deep = {"transitions": dataset.verify, "plans": load_plan}.get(d.parent.name)
    if not problems and deep is not None:
        try:
            deep(d)
        except ValueError as e:
            problems = [str(e)]
    return problems
