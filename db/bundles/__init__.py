"""Export and import bundles: finished runs with everything stored about them, in one archive.

A bundle is a gzip-compressed tar archive (``.tar.gz``) of regular files only:

- ``traces/<n>.npz``: the blob of row n of ``traces.json`` (the stored ``.npz`` bytes as they are);
- ``files/<run uuid>/attempt-<a>/<name>``: the artifact (checkpoint) files, unless the bundle was
  made ``with_files=False``;
- ``sweeps.json``, ``runs.json``, ``episode_metrics.json``, ``evaluation_episodes.json``,
  ``traces.json``, ``artifacts.json``: the rows, one JSON list per table, keyed by column name
  (times as ISO 8601 strings). Rows refer to each other by uuid, never by id: a run has
  ``sweep_uuid`` and ``source_run_uuid``, a child row ``run_uuid``; ``id`` of a run or sweep is
  the exporting database's, kept for the id mapping an import reports; an artifact row's
  ``member`` names its file (``null``: not in the bundle);
- ``manifest.json`` (the last member): ``format`` ("empc-bundle"), ``format_version``,
  ``schema_version`` (the exporting code's Alembic head revision), ``with_files``, ``counts``,
  ``skipped_runs`` and ``members``: name -> ``{"sha256", "size"}`` of every other member.

``export_bundle`` writes one; only finished runs (succeeded, failed, cancelled) are exported, a
queued or running one is refused (``ExportRefused``) unless ``skip_unfinished``. ``import_bundle``
validates the whole archive before it writes anything (``BundleError`` naming the member and
field, ``BundleTooLarge`` over the size limit), then writes the files and all rows in one
transaction (its files are removed again if that fails). Ids are remapped; a run or sweep whose
uuid the database already holds is not imported again (the run counts as present, the sweep is
matched and new runs of it join it), so importing a bundle twice adds nothing.

The work is split by job: ``db.bundles.format`` (names, errors, summaries), ``export``,
``reading`` (the archive), ``rows`` (row validation) and ``importing``. The public names are
imported from here.
"""

from __future__ import annotations

from db.bundles.export import export_bundle
from db.bundles.format import (
    BundleError,
    BundleTooLarge,
    ExportRefused,
    ExportSummary,
    ImportConflict,
    ImportSummary,
    head_revision,
    schema_revisions,
)
from db.bundles.importing import import_bundle
from db.bundles.reading import Bundle, check_member_name, read_bundle

__all__ = [
    "Bundle",
    "BundleError",
    "BundleTooLarge",
    "ExportRefused",
    "ExportSummary",
    "ImportConflict",
    "ImportSummary",
    "check_member_name",
    "export_bundle",
    "head_revision",
    "import_bundle",
    "read_bundle",
    "schema_revisions",
]
