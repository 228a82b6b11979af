"""Cohorts: many cases in one command, on a local pool of processes or a Dask cluster.

:mod:`.manifest` reads the cases (a CSV/YAML manifest or a folder of inputs) and keys
them; :mod:`.runner` builds one case as ``python -m thickwall build`` in its own capped
process, atomically into ``DIR/<id>/``; :mod:`.executors` runs the cases on a local pool or
a Dask cluster, skipping those finished before with the same key;
:mod:`.summary` writes ``DIR/summary.csv`` and ``DIR/summary.html``.
"""

from .manifest import COLUMNS, Case, case_key, cases_from_folder, check_id, read_manifest
from .executors import finished_record, run_batch
from .runner import STATUSES, CaseResult, Limits, run_case
from .summary import FIELDS, summary_rows, write_summary

__all__ = ["COLUMNS", "Case", "case_key", "cases_from_folder", "check_id", "read_manifest", "STATUSES",
           "CaseResult", "Limits", "finished_record", "run_batch", "run_case", "FIELDS", "summary_rows",
           "write_summary"]
