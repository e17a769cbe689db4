"""The formats a plan is exported to (``rplan plan export --format``; ``exports/<plan_id>/<format>/``).

Stdlib only, like every name the command line's parser shows: ``rplan --help`` loads no storage code.
"""

from __future__ import annotations

#: Export formats: ``btcpp`` (a BehaviorTree.CPP v4 document and its sidecar), ``pytrees`` (a py_trees module).
EXPORT_FORMATS: tuple[str, ...] = ("btcpp", "pytrees")
