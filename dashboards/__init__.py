"""Static, offline HTML dashboard of the plan, its data and its validation.

``dashboards.build(root, out=None, presets=None) -> Path`` writes
``<root>/dashboard/index.html`` plus one page per preset
(``preset_page(root, preset)``). Offline: no CDN, no server; inline SVG
charts (written in Python by :mod:`dashboards.svg`; the growth and Fig. 7 charts by matplotlib), an inline
replay script.
"""

from .pages import build, preset_page

__all__ = ["build", "preset_page"]
