"""Storage of runs, metrics, traces and artifacts; the run table is also the job queue.

Public API (import from the submodules; names are stable):

- ``db.settings``: ``Settings``, ``get_settings()`` (EMPC_* environment variables).
- ``db.engine``: ``make_engine(url)``, ``read_session(engine)``, ``write_session(engine)``,
  ``make_session_factory(engine, write=False)``, ``upgrade_to_head(engine_or_url)``,
  ``upgrade_to(engine_or_url, revision)``.
- ``db.models``: ``Base``, ``Run``, ``Sweep``, ``EpisodeMetric``, ``EvaluationEpisode``, ``Trace``,
  ``Artifact``, ``RunStatus``, ``FINISHED_STATUSES``, ``SUMMARY_COLUMNS`` (summary key -> Run
  column; ``Run.summary`` gives the dict with key "return" etc.), ``utc_now()``.
- ``db.queue``: ``enqueue`` (``source_run_id=`` for re-evaluations), ``enqueue_sweep``, ``cancel``, ``retry``, ``delete_run``,
  ``delete_sweep`` (user actions); ``new_run`` (an unsaved queued row, for callers with their own transaction);
  ``claim``, ``heartbeat``, ``write_batch``, ``complete``, ``fail``, ``finish``,
  ``release``, ``requeue_stalled`` (worker side, fenced on (run id, attempt); ``complete`` and
  ``finish`` also store the final evaluation's JSON and episodes); ``DEFAULT_MAX_ATTEMPTS``;
  errors ``RunNotFound``, ``InvalidTransition``, ``LeaseLost``, ``NonFiniteMetric``. It
  re-exports what three modules hold: ``db.lease`` (``Lease``, ``LeaseLost``,
  ``HeartbeatResult``), ``db.lease_expiry`` (``requeue_stalled``, ``hand_back``: the
  expired-lease rules) and ``db.run_deletion`` (``delete_run``, ``delete_sweep``).
- ``db.metric_batch``: ``MetricBatch`` (what a run reports between writes; ``db.queue`` re-exports
  it) and its validation before any transaction (``NonFiniteMetric`` names the bad value).
- ``db.queries`` (the read layer: everything the API and CLI read): ``list_runs(session,
  RunFilters(...), sort="-id", limit, offset)`` -> (runs, total), ``SORT_KEYS``, ``get_run``,
  ``get_runs``, ``existing_run_ids``, ``run_log``, ``list_reevaluations``, ``status_counts(session,
  sweep_id=None)``, ``list_artifacts``, ``artifact_file``, ``list_episodes(session, run_id,
  after_episode=N)``, ``list_trace_episodes``, ``load_trace`` (and ``get_trace``),
  ``list_evaluation_episodes(session, run_ids)``, ``get_sweep``, ``find_sweep``,
  ``sweep_run_ids``, ``list_sweeps``; and the edits of what users label runs and sweeps with,
  ``update_run`` (name, tags, notes) and ``rename_sweep``.
- ``db.errors``: ``NotFound`` (``RunNotFound``, ``RunsNotFound``, ``SweepNotFound``,
  ``TraceNotFound``, ``TraceFieldsNotFound``, ``ArtifactNotFound``) and ``Conflict``
  (``InvalidTransition``, ``ReevaluationRefused``, ``SweepBusy``, ``SweepNameTaken``): what
  ``backend.errors`` maps to 404 and 409.
- ``db.sweeps``: ``ensure_sweep(engine, name, grid, cells)`` -> ``SweepPlan`` (plan or resume a
  named sweep; ``dry_run=True`` -> ``SweepPreview``, nothing written), ``cells_of``,
  ``sweep_status``.
- ``db.traces``: ``encode_trace``, ``decode_trace`` (named numpy arrays <-> compressed bytes).

``db`` imports neither ``worker`` nor ``backend``: callers validate configs with ``RunConfig``.
"""
