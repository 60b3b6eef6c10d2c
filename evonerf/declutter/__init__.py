"""Sequential decluttering in simulation: the Evo-NeRF loop, its baselines, their records and reports.

`run_declutter` runs every method × capture mode × scene of the `declutter` config into a run folder;
`run_round` is one method clearing one scene. Names load on first use, so the config imports cheaply.
"""

from __future__ import annotations

import configs

_SOURCES = {
    "DeclutterConfig": "evonerf.declutter.config",
    "METHODS": "evonerf.declutter.config",
    "CAPTURES": "evonerf.declutter.config",
    "run_round": "evonerf.declutter.loop",
    "run_declutter": "evonerf.declutter.run",
    "read_records": "evonerf.declutter.run",
    "metrics": "evonerf.declutter.report",
    "SimTable": "evonerf.declutter.table",
}

__all__ = list(_SOURCES)


__getattr__, __dir__ = configs.lazy_exports(__name__, _SOURCES, globals())
