"""Gait libraries: speed sweeps solved on Dask distributed by continuation, filed in a folder
with one index table (:mod:`.index`), and gaits interpolated between their entries.

- :func:`build` (:mod:`.build`): ``robots`` x ``gaits`` x ``speeds`` on a local or an existing
  Dask cluster, resumable and idempotent;
- :class:`Library` (:mod:`.library`): the entries of a folder, :meth:`Library.summary`,
  :meth:`Library.gait_at` and :meth:`Library.feasibility`.

An application layer like playback: only the CLI imports it.
"""

from .build import BuildReport, Chain, Progress, build, outward_order, parse_speeds, plan, solve_chain
from .index import COLUMNS, INDEX_NAME, Index, cost_of_transport, entry_key
from .library import FeasibilityReport, Library, blend

__all__ = ["build", "plan", "parse_speeds", "outward_order", "solve_chain", "Chain", "Progress",
           "BuildReport", "Library", "FeasibilityReport", "blend", "Index", "COLUMNS", "INDEX_NAME",
           "cost_of_transport", "entry_key"]
