"""The worker's part in hyperparameter studies (``db.studies``, ``docs/studies.md``).

``StudyHooks`` is called by the worker loop (``worker.runner.worker_loop``) at three points:

- ``evaluation(run_id, record)``: a periodic evaluation of a run arrived from its process; for a
  study run its value (validation cost, or the x0 episode's cost without validation starts) is
  reported to the trial at step = the training episode it followed, and the pruner is asked.
  True: stop the run, its trial is pruned;
- ``run_finished(run_id)``: the run's outcome was written; for a study run its study is advanced
  (finished trials told, the next ones asked and queued);
- ``sweep()``: from the worker's periodic sweep, every study that needs it is advanced (runs
  cancelled through the API, a worker that died before telling).

None of them ever fails a run: a database error is logged and the study catches up at the next
sweep. Which runs belong to a study is looked up once per run and remembered.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from db import studies
from worker.config.study import OBJECTIVE_VALIDATION, trial_config

log = logging.getLogger("empc.worker.studies")

_UNKNOWN = object()


class StudyHooks:
    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._runs: dict[int, studies.RunStudyInfo | None] = {}

    def _info(self, run_id: int) -> studies.RunStudyInfo | None:
        found: Any = self._runs.get(run_id, _UNKNOWN)
        if found is _UNKNOWN:
            found = studies.run_study_info(self.engine, run_id)
            self._runs[run_id] = found
        return found

    def evaluation(self, run_id: int, record: Mapping[str, Any]) -> bool:
        """True when the run should stop because its trial was pruned."""
        try:
            info = self._info(run_id)
            if info is None:
                return False
            env_step = int(record.get("env_step") or 0)
            if info.total_steps and env_step >= info.total_steps:
                return False  # the final evaluation: its value is the trial's, not a step's
            key = "validation_cost" if info.objective == OBJECTIVE_VALIDATION else "cost"
            value = record.get(key)
            if value is None:
                return False
            return studies.report_intermediate(
                self.engine, run_id, int(record.get("episode") or 0), float(value)
            )
        except (SQLAlchemyError, studies.StudyUnsupported) as error:
            log.error("run %d: could not report its evaluation to its study: %s", run_id, error)
        except Exception:  # Optuna's own errors must not take the worker down
            log.exception("run %d: reporting to its study failed", run_id)
        return False

    def run_finished(self, run_id: int) -> None:
        info = self._runs.pop(run_id, None)
        try:
            study_id = info.study_id if info else studies.study_of_run(self.engine, run_id)
            if study_id is not None:
                studies.advance_study(self.engine, study_id, trial_config)
        except (SQLAlchemyError, studies.StudyUnsupported) as error:
            log.error("run %d: could not advance its study (next sweep will): %s", run_id, error)
        except Exception:
            log.exception("run %d: advancing its study failed", run_id)

    def sweep(self) -> None:
        try:
            studies.advance_due_studies(self.engine, trial_config)
        except (SQLAlchemyError, studies.StudyUnsupported) as error:
            log.error("study sweep failed: %s", error)
        except Exception:
            log.exception("study sweep failed")
