"""The SQLite store: one file per study holding every run, evaluation, generation and checkpoint.

The schema (declared once, in :mod:`symreward.schema`) is the contract with the analysis layer,
which checks every column it reads (:mod:`analysis.load`).

The file is in WAL mode, so readers can open it while a run writes. Every write is one
transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``): a generation's evaluations, its statistics row
and the run's checkpoint land together or not at all, and a process killed at any point leaves
the last committed generation intact.

A new store is built in a temp file beside it and linked into place, so its name never shows a
half-made file (:meth:`Store._create`); a file an older version left half-made is finished by the
next writer. The runs of one study are checked, created and locked in one transaction
(:meth:`Store.transaction`, :meth:`Store.lock_runs`), so concurrent starts and resumes cannot
duplicate or interleave them. Faults of the file (read-only, disk full, corrupt, busy) surface as
one-line :class:`StoreError` s; a writer finds them when it opens the store, before any work.
A non-empty file without SQLite's header is refused, never replaced (SQLite itself would take a
short one for an empty database), and so is a store with a run whose ``config_json`` is not a
JSON object. A writer that is refused or only reads leaves the file, and a ``-wal`` a killed
writer left beside it, byte for byte as they were (:func:`symreward.store.files.wal_guard`).
Beside the store live SQLite's ``-wal``/``-shm`` files while it is open, and ``<store>.lock``,
the (empty) file the run locks are taken on.

:class:`Store` is composed of one part per responsibility:

* :mod:`.connection`: the connection, its transactions, closing, and the check that a file is
  ours (:class:`~.connection.StoreBase`);
* :mod:`.opening`: opening to write, atomic creation (:mod:`.files`), checks and
  :mod:`.migrations`;
* :mod:`.runs`: runs, their locks and checkpoints;
* :mod:`.generations`: a search's generations as it writes them;
* :mod:`.evaluations`: queries over the evaluations (reuse, best, top, counts);
* :mod:`.trainings`: the trainings of ``symreward train --db``;

with :mod:`.faults` (one-line errors) and :mod:`.records` (the rows handed out and taken).
"""

from __future__ import annotations

from symreward.schema import APP, BASELINE, OPERATORS, RESCORE, SCHEMA_VERSION

from .evaluations import SEARCH_ROWS, Evaluations
from .faults import StoreError, is_foreign
from .generations import Generations
from .opening import Opening
from .records import EvaluationRecord, RunInfo, StoredResult
from .runs import Runs
from .trainings import Trainings

__all__ = [
    "APP",
    "SCHEMA_VERSION",
    "StoreError",
    "RunInfo",
    "EvaluationRecord",
    "StoredResult",
    "Store",
]


class Store(Opening, Runs, Generations, Evaluations, Trainings):
    """A connection to one store file. Use :meth:`open` (``create=True``: making it first), then
    ``close()`` or a ``with`` block; :meth:`inspect` only reads one."""
