"""Storage of runs, metrics, traces and artifacts; the run table is also the job queue.

Public API (import from the submodules; names are stable):

- ``db.settings``: ``Settings``, ``get_settings()`` (EMPC_* environment variables).
- ``db.engine``: ``make_engine(url)``, ``read_session(engine)``, ``write_session(engine)``,
  ``make_session_factory(engine, write=False)``, ``upgrade_to_head(engine_or_url)``,
  ``upgrade_to(engine_or_url, revision)``.
- ``db.models``: ``Base``, ``Run``, ``Sweep``, ``EpisodeMetric``, ``EvaluationEpisode``, ``Trace``,
  ``Artifact``, ``RunStatus``, ``FINISHED_STATUSES``, ``SUMMARY_COLUMNS`` (summary key -> Run
  column; ``Run.summary`` gives the dict with key "return" etc.), ``utc_now()``.
- ``db.queue``: ``enqueue`` (``source_run_id=`` for re-evaluations), ``enqueue_sweep``, ``cancel``, ``retry``, ``delete_run`` (user
  actions); ``claim``, ``heartbeat``, ``write_batch``, ``complete``, ``fail``, ``finish``,
  ``release``, ``requeue_stalled`` (worker side, fenced on (run id, attempt); ``complete`` and
  ``finish`` also store the final evaluation's JSON and episodes); errors
  ``RunNotFound``, ``InvalidTransition``, ``LeaseLost``, ``NonFiniteMetric``.
- ``db.queries``: ``get_run``, ``list_runs``, ``run_filter``, ``status_counts``,
  ``list_episodes(session, run_id, after_episode=N)``, ``list_evaluation_episodes(session,
  run_ids)``, ``list_trace_episodes``, ``get_trace``, ``RUN_SORT_COLUMNS``.
- ``db.traces``: ``encode_trace``, ``decode_trace`` (named numpy arrays <-> compressed bytes).

``db`` imports neither ``worker`` nor ``backend``: callers validate configs with ``RunConfig``.
"""
