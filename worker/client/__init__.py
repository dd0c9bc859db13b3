"""A Python client of the REST API (``docs/api.md``): submit, clone, retry and re-evaluate runs
and sweeps, start hyperparameter studies, wait for them, curate them, read their results and
CSV exports as pandas DataFrames, download their checkpoints and move them between servers as
bundles (``docs/client.md``).

    from worker.client import Client

    with Client("http://127.0.0.1:8000") as client:
        run = client.submit_run({"algorithm": "periodic", "hyperparameters": {"period_steps": 3}})
        run = client.wait(run["id"])
        episodes = client.episodes(run["id"])

Every answer of 400 or more raises ``ApiError`` with the server's ``detail``; a 422 (or a 409
with field errors) also lists the dotted field names it refuses (``error.fields``). Nothing here
imports the rest of the project: the package works against any server of the same API.
"""

from __future__ import annotations

import io
import time
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import httpx
import pandas as pd
from tqdm.auto import tqdm

from worker.client.errors import ApiError, RunFailedError
from worker.client.queries import (
    EPISODE_COLUMNS,
    EVALUATION_COLUMNS,
    attachment_suffix,
    detail,
    id_list,
    run_filters,
    selection,
    study_ended,
    without,
)

__all__ = ["DEFAULT_BASE_URL", "FINISHED_STATUSES", "ApiError", "Client", "RunFailedError"]

DEFAULT_BASE_URL = "http://127.0.0.1:8000"
FINISHED_STATUSES = frozenset({"succeeded", "failed", "cancelled"})
RUNS_PAGE_SIZE = 500  # the API's largest page (GET /api/runs limit)
EPISODES_PAGE_SIZE = 10_000  # the API's largest page (GET /api/runs/{id}/episodes limit)
TRACE_MAX_POINTS = 100_000  # the API's largest max_points: a whole trace, never downsampled


class Client:
    """The REST API at ``base_url``; ``token``: the server's ``EMPC_API_TOKEN`` (needed by
    POST, PATCH and DELETE when the server sets one)."""

    def __init__(
        self,
        base_url: str = DEFAULT_BASE_URL,
        token: str | None = None,
        *,
        timeout_s: float = 30.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        if not base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url: {base_url!r} is not an http:// or https:// URL")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"), headers=headers, timeout=timeout_s, transport=transport
        )

    # --- plumbing -------------------------------------------------------------------------

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        response = self._http.request(method, path, **kwargs)
        if response.status_code >= 400:
            raise ApiError(method, path, response.status_code, detail(response))
        return response

    def _json(self, method: str, path: str, **kwargs: Any) -> Any:
        return self._request(method, path, **kwargs).json()

    # --- server ---------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """``GET /healthz``: status, database, whether a token is required, version."""
        result: dict[str, Any] = self._json("GET", "/healthz")
        return result

    def algorithms(self) -> dict[str, Any]:
        """``GET /api/algorithms``: every algorithm (plugins too) with its hyperparameter form."""
        result: dict[str, Any] = self._json("GET", "/api/algorithms")
        return result

    # --- submitting -----------------------------------------------------------------------

    def submit_run(
        self,
        config: Mapping[str, Any] | None = None,
        *,
        name: str | None = None,
        tags: Iterable[str] | None = None,
        priority: int | None = None,
        **fields: Any,
    ) -> dict[str, Any]:
        """``POST /api/runs``: queue one run and return it (``status`` "queued").

        ``config`` is a RunConfig as JSON (missing fields take their defaults); keyword
        ``fields`` are added to it (``algorithm="always", rho_c=0.01``).
        """
        body: dict[str, Any] = {**(config or {}), **fields}
        if name is not None:
            body["name"] = name
        if tags is not None:
            body["tags"] = list(tags)
        if priority is not None:
            body["priority"] = priority
        result: dict[str, Any] = self._json("POST", "/api/runs", json=body)
        return result

    def submit_sweep(
        self,
        name: str,
        algorithms: Iterable[str],
        rho_c: Iterable[float],
        seeds: Iterable[int],
        *,
        base: Mapping[str, Any] | None = None,
        hyperparameters: Mapping[str, Mapping[str, Any]] | None = None,
        tags: Iterable[str] | None = None,
    ) -> dict[str, Any]:
        """``POST /api/sweeps``: queue algorithms x rho_c x seeds; returns ``{"sweep", "runs"}``.

        ``base``: RunConfig fields every run shares (not algorithm, rho_c, seed or
        hyperparameters); ``hyperparameters``: per algorithm.
        """
        body: dict[str, Any] = {
            "name": name,
            "algorithms": list(algorithms),
            "rho_c": list(rho_c),
            "seeds": list(seeds),
            "base": dict(base or {}),
            "hyperparameters": {k: dict(v) for k, v in (hyperparameters or {}).items()},
        }
        if tags is not None:
            body["tags"] = list(tags)
        result: dict[str, Any] = self._json("POST", "/api/sweeps", json=body)
        return result

    def cancel(self, run_id: int) -> dict[str, Any]:
        """``POST /api/runs/{id}/cancel``."""
        result: dict[str, Any] = self._json("POST", f"/api/runs/{int(run_id)}/cancel")
        return result

    def retry(self, run_id: int) -> dict[str, Any]:
        """``POST /api/runs/{id}/retry``: queue a failed or cancelled run again (a new attempt of
        the same run and id); returns it ``queued``. Any other status is a 409."""
        result: dict[str, Any] = self._json("POST", f"/api/runs/{int(run_id)}/retry")
        return result

    def clone(
        self,
        run_id: int,
        overrides: Mapping[str, Any] | None = None,
        *,
        name: str | None = None,
        tags: Iterable[str] | None = None,
        priority: int | None = None,
    ) -> dict[str, Any]:
        """``POST /api/runs/{id}/clone``: queue a new run with the source's config and
        ``overrides`` (RunConfig fields; nested objects merge) applied; returns the new Run.

        Tags and priority default to the source's, the name to a generated one. Overrides that
        do not fit the source (hyperparameters of another algorithm) are a 409 naming
        ``overrides.<field>``.
        """
        body: dict[str, Any] = {}
        if overrides is not None:
            body["overrides"] = dict(overrides)
        if name is not None:
            body["name"] = name
        if tags is not None:
            body["tags"] = list(tags)
        if priority is not None:
            body["priority"] = priority
        result: dict[str, Any] = self._json("POST", f"/api/runs/{int(run_id)}/clone", json=body)
        return result

    def reevaluate(self, run_id: int, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """``POST /api/runs/{id}/evaluations``: queue a run that scores this run's stored
        checkpoints again; returns that re-evaluation run (``source_run_id`` = ``run_id``).

        ``overrides``: dotted evaluation settings -> values (``{"evaluation.test_starts": 20}``;
        only ``evaluation.*``, ``eval_episodes`` and ``eval_random_episodes``). Only a succeeded
        learned run with a final checkpoint can be re-evaluated (else 409).
        """
        body: dict[str, Any] = {} if overrides is None else {"overrides": dict(overrides)}
        result: dict[str, Any] = self._json(
            "POST", f"/api/runs/{int(run_id)}/evaluations", json=body
        )
        return result

    # --- curating -------------------------------------------------------------------------

    def update_run(
        self,
        run_id: int,
        *,
        name: str | None = None,
        tags: Iterable[str] | None = None,
        notes: str | None = None,
    ) -> dict[str, Any]:
        """``PATCH /api/runs/{id}``: change the name, tags (replaced, not added) and/or notes
        (Markdown; ``""`` clears them) of a run in any status; returns the Run. Only the
        arguments given are sent: the others keep their values."""
        body: dict[str, Any] = {}
        if name is not None:
            body["name"] = name
        if tags is not None:
            body["tags"] = list(tags)
        if notes is not None:
            body["notes"] = notes
        result: dict[str, Any] = self._json("PATCH", f"/api/runs/{int(run_id)}", json=body)
        return result

    # --- reading runs ---------------------------------------------------------------------

    def run(self, run_id: int) -> dict[str, Any]:
        """``GET /api/runs/{id}``: one Run."""
        result: dict[str, Any] = self._json("GET", f"/api/runs/{int(run_id)}")
        return result

    def sweep(self, sweep_id: int) -> dict[str, Any]:
        """``GET /api/sweeps/{id}``: one Sweep (its ``run_ids`` and status counts)."""
        result: dict[str, Any] = self._json("GET", f"/api/sweeps/{int(sweep_id)}")
        return result

    def iter_runs(
        self,
        *,
        status: str | Iterable[str] | None = None,
        algorithm: str | Iterable[str] | None = None,
        sweep_id: int | None = None,
        tag: str | None = None,
        rho_c: float | None = None,
        q: str | None = None,
        sort: str | None = None,
        limit: int | None = None,
    ) -> Iterator[dict[str, Any]]:
        """Every Run matching the filters of ``GET /api/runs``, page by page (at most ``limit``).

        ``status`` and ``algorithm`` take one name or several; ``q`` is text in the name;
        ``sort`` a column or summary key, ``-`` prefix for descending (default ``-id``).
        """
        params = run_filters(status, algorithm, sweep_id, tag, rho_c, q, sort=sort)
        if limit is not None and limit < 1:
            raise ValueError("limit: must be >= 1 (or None for every run)")
        returned = offset = 0
        while limit is None or returned < limit:
            page_size = RUNS_PAGE_SIZE if limit is None else min(RUNS_PAGE_SIZE, limit - returned)
            page = self._json(
                "GET", "/api/runs", params={**params, "limit": page_size, "offset": offset}
            )
            yield from page["items"]
            returned += len(page["items"])
            offset += len(page["items"])
            if not page["items"] or offset >= page["total"]:
                return

    def runs(self, **filters: Any) -> pd.DataFrame:
        """``iter_runs(**filters)`` as a DataFrame: one row per run, indexed by ``id``, the
        summary as ``summary.<key>`` columns (``summary.cost``), the config as ``config``."""
        # Only the summary is spread over columns; config, evaluation and environment stay one
        # object per cell (spread, a config alone would be a hundred columns).
        rows = [
            {
                **{key: value for key, value in run.items() if key != "summary"},
                **{f"summary.{key}": value for key, value in (run.get("summary") or {}).items()},
            }
            for run in self.iter_runs(**filters)
        ]
        if not rows:
            return pd.DataFrame(columns=["id"]).set_index("id")
        return pd.DataFrame(rows).set_index("id")

    def wait(
        self,
        run_id: int,
        *,
        timeout_s: float | None = None,
        poll_interval_s: float = 1.0,
        progress: bool = True,
        raise_on_failure: bool = True,
    ) -> dict[str, Any]:
        """Poll ``GET /api/runs/{id}`` until the run finished; return the final Run.

        Shows a tqdm progress bar (``progress=False``: none). Raises ``RunFailedError`` when it
        ended failed or cancelled (unless ``raise_on_failure=False``) and ``TimeoutError``
        after ``timeout_s``.
        """
        if poll_interval_s <= 0:
            raise ValueError("poll_interval_s: must be > 0")
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        run = self.run(run_id)
        with tqdm(
            total=100,
            unit="%",
            desc=f"run {run['id']} {run['algorithm']}",
            disable=not progress,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed} {postfix}",
        ) as bar:
            while True:
                percent = round(100 * float(run.get("progress") or 0.0))
                bar.update(max(0, percent - bar.n))
                bar.set_postfix_str(run["status"])
                if run["status"] in FINISHED_STATUSES:
                    break
                if deadline is not None and time.monotonic() >= deadline:
                    raise TimeoutError(
                        f"run {run_id} is still {run['status']} after {timeout_s:g} s"
                    )
                time.sleep(poll_interval_s)
                run = self.run(run_id)
        if raise_on_failure and run["status"] != "succeeded":
            raise RunFailedError(run)
        return run

    # --- hyperparameter studies (docs/studies.md) --------------------------------------------

    def submit_study(
        self,
        algorithm: str,
        *,
        rho_c: float | None = None,
        n_trials: int | None = None,
        config: Mapping[str, Any] | None = None,
        hyperparameters: Mapping[str, Any] | None = None,
        search_space: Mapping[str, Mapping[str, Any]] | None = None,
        **fields: Any,
    ) -> dict[str, Any]:
        """``POST /api/studies``: start an Optuna search over ``algorithm``'s hyperparameters;
        returns the study with its first trials (their runs are queued at once).

        ``config``: RunConfig fields every trial's runs share; ``hyperparameters``: fixed ones;
        ``search_space``: hyperparameter -> ``{"low", "high", "log"}`` or ``{"choices"}`` (None:
        every searchable one over the algorithm's bounds). Keyword ``fields`` are the study's
        other fields (``parallel_trials``, ``seeds_per_trial``, ``sampler``, ``pruner``, ...).
        """
        body: dict[str, Any] = {"algorithm": algorithm, **fields}
        given = {
            "rho_c": rho_c,
            "n_trials": n_trials,
            "config": None if config is None else dict(config),
            "hyperparameters": None if hyperparameters is None else dict(hyperparameters),
            "search_space": None
            if search_space is None
            else {name: dict(bounds) for name, bounds in search_space.items()},
        }
        body.update({key: value for key, value in given.items() if value is not None})
        result: dict[str, Any] = self._json("POST", "/api/studies", json=body)
        return result

    def study(self, study_id: int) -> dict[str, Any]:
        """``GET /api/studies/{id}``: the study with its trials, best parameters and best run."""
        result: dict[str, Any] = self._json("GET", f"/api/studies/{int(study_id)}")
        return result

    def studies(self) -> pd.DataFrame:
        """``GET /api/studies``, every page: one row per study, indexed by ``id``, with its
        status, trial counts by state (``trials_<state>``) and best value."""
        rows: list[dict[str, Any]] = []
        offset = 0
        while True:
            page = self._json(
                "GET", "/api/studies", params={"limit": RUNS_PAGE_SIZE, "offset": offset}
            )
            for study in page["items"]:
                counts = {f"trials_{state}": n for state, n in study["trial_counts"].items()}
                rows.append({**without(study, "trial_counts", "search_space"), **counts})
            offset += len(page["items"])
            if not page["items"] or offset >= page["total"]:
                break
        if not rows:
            return pd.DataFrame(columns=["id"]).set_index("id")
        return pd.DataFrame(rows).set_index("id")

    def stop_study(self, study_id: int) -> dict[str, Any]:
        """``POST /api/studies/{id}/stop``: ask no more trials, cancel the unfinished ones."""
        result: dict[str, Any] = self._json("POST", f"/api/studies/{int(study_id)}/stop")
        return result

    def study_trials(self, study_id: int, *, save_to: str | Path | None = None) -> pd.DataFrame:
        """``GET /api/studies/{id}/trials.csv``: one row per trial (``number, state, value,
        pruned_step, param_<name>..., run_ids, error``)."""
        return self.read_csv(f"/api/studies/{int(study_id)}/trials.csv", save_to=save_to)

    def wait_study(
        self,
        study_id: int,
        *,
        timeout_s: float | None = None,
        poll_interval_s: float = 2.0,
        progress: bool = True,
    ) -> dict[str, Any]:
        """Poll ``GET /api/studies/{id}`` until the study is no longer running (completed, or
        stopped with every trial ended); return it. A tqdm bar counts the ended trials
        (``progress=False``: none); ``TimeoutError`` after ``timeout_s``."""
        if poll_interval_s <= 0:
            raise ValueError("poll_interval_s: must be > 0")
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        study = self.study(study_id)
        with tqdm(
            total=int(study["n_trials"]),
            unit="trial",
            desc=f"study {study['id']} {study['algorithm']}",
            disable=not progress,
        ) as bar:
            while True:
                ended = sum(n for state, n in study["trial_counts"].items() if state != "running")
                bar.update(max(0, ended - bar.n))
                bar.set_postfix_str(f"{study['status']}, best {study['best_value']}")
                if study_ended(study):
                    return study
                if deadline is not None and time.monotonic() >= deadline:
                    raise TimeoutError(
                        f"study {study_id} is still {study['status']} after {timeout_s:g} s"
                    )
                time.sleep(poll_interval_s)
                study = self.study(study_id)

    # --- results as DataFrames ------------------------------------------------------------

    def _episode_pages(self, run_id: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        episodes: list[dict[str, Any]] = []
        evaluations: list[dict[str, Any]] = []
        after = -1
        while True:
            page = self._json(
                "GET",
                f"/api/runs/{int(run_id)}/episodes",
                params={"after": after, "limit": EPISODES_PAGE_SIZE},
            )
            episodes.extend(page["items"])
            evaluations.extend(page["evaluations"])
            if len(page["items"]) < EPISODES_PAGE_SIZE or page["last_episode"] == after:
                return episodes, evaluations
            after = page["last_episode"]

    def episodes(self, run_id: int) -> pd.DataFrame:
        """Training episodes (baselines: evaluation episodes) of ``GET /api/runs/{id}/episodes``:
        columns ``episode, env_step, train_return, A_f, E_mpc, length``, in episode order."""
        rows, _ = self._episode_pages(run_id)
        return pd.DataFrame(rows, columns=EPISODE_COLUMNS)

    def evaluations(self, run_id: int) -> pd.DataFrame:
        """Evaluation rows of the run (``eval_return, cost, A_f, E_mpc, ...`` per episode)."""
        _, rows = self._episode_pages(run_id)
        return pd.DataFrame(rows, columns=EVALUATION_COLUMNS)

    def trace(
        self,
        run_id: int,
        episode: int | str = "last",
        *,
        fields: Iterable[str] | None = None,
        max_points: int = TRACE_MAX_POINTS,
    ) -> pd.DataFrame:
        """The per-step trace of one evaluation (``GET /api/runs/{id}/trace``): one row per step,
        one column per field (``t, l_x, l_y, tracking_error, a, ...``).

        ``episode``: "last" or an episode index. The whole trace unless it has more than
        ``max_points`` steps (then the API's min/max downsampling). Empty (no rows, no columns)
        while a queued or running run has no trace yet (the API's 204).
        """
        params: dict[str, Any] = {"episode": episode, "max_points": max_points}
        if fields is not None:
            params["fields"] = ",".join(fields)
        response = self._request("GET", f"/api/runs/{int(run_id)}/trace", params=params)
        if response.status_code == 204:
            return pd.DataFrame()
        body = response.json()
        frame = pd.DataFrame(body["points"], columns=body["fields"])
        frame.attrs.update(
            run_id=body["run_id"], episode=body["episode"], downsampled=body["downsampled"]
        )
        return frame

    def compare(self, run_ids: Iterable[int]) -> dict[str, Any]:
        """``GET /api/compare?ids=``: the runs, the method x rho_c matrix and the config diff."""
        ids = ",".join(str(int(i)) for i in run_ids)
        result: dict[str, Any] = self._json("GET", "/api/compare", params={"ids": ids})
        return result

    # --- checkpoints ----------------------------------------------------------------------

    def artifacts(self, run_id: int) -> list[dict[str, Any]]:
        """``GET /api/runs/{id}/artifacts``: the checkpoints of the run's current attempt."""
        result: list[dict[str, Any]] = self._json("GET", f"/api/runs/{int(run_id)}/artifacts")
        return result

    def download_checkpoints(
        self, run_id: int, directory: str | Path, *, kinds: Iterable[str] | None = None
    ) -> dict[str, Path]:
        """Download the run's checkpoints (``final``, ``best``; only ``kinds`` when given) into
        ``directory`` as ``run-<id>-<kind><suffix>``; returns kind -> path.

        Each file is written under a temporary name and renamed once complete, so a failed
        download never leaves a file that looks whole. Baselines have none: ``{}``.
        """
        wanted = None if kinds is None else set(kinds)
        target = Path(directory)
        target.mkdir(parents=True, exist_ok=True)
        saved: dict[str, Path] = {}
        for artifact in self.artifacts(run_id):
            kind = str(artifact["kind"])
            if wanted is not None and kind not in wanted:
                continue
            url = str(artifact["url"])
            partial = target / f"run-{int(run_id)}-{kind}.partial"
            headers = self._stream_to_file(url, partial)
            suffix = attachment_suffix(headers.get("content-disposition", ""))
            path = partial.replace(target / f"run-{int(run_id)}-{kind}{suffix}")
            saved[kind] = path
        return saved

    def _stream_to_file(
        self, url: str, partial: Path, params: Mapping[str, Any] | None = None
    ) -> httpx.Headers:
        """GET ``url`` into ``partial`` chunk by chunk; the response headers (an error status
        raises ``ApiError`` before anything is written)."""
        with self._http.stream("GET", url, params=params) as response:
            if response.status_code >= 400:
                response.read()
                raise ApiError("GET", url, response.status_code, detail(response))
            try:
                with partial.open("wb") as handle:
                    for chunk in response.iter_bytes():
                        handle.write(chunk)
            except BaseException:
                partial.unlink(missing_ok=True)
                raise
            return response.headers

    # --- CSV exports ----------------------------------------------------------------------

    def read_csv(
        self,
        api_path: str,
        params: Mapping[str, Any] | None = None,
        *,
        save_to: str | Path | None = None,
    ) -> pd.DataFrame:
        """Any CSV export of the API (``"/api/runs.csv"``) as a DataFrame (``pd.read_csv`` of the
        body); ``save_to``: also write the body, as sent, to this file.

        Text cells the server neutralised against spreadsheet formulas keep their leading
        ``'`` (a name ``-x`` reads ``'-x``); lists (tags, run_ids) are one ``;``-joined cell.
        """
        query = {key: value for key, value in (params or {}).items() if value is not None}
        content = self._request("GET", api_path, params=query).content
        if save_to is not None:
            target = Path(save_to)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(content)
        return pd.read_csv(io.BytesIO(content))

    def runs_csv(
        self,
        *,
        status: str | Iterable[str] | None = None,
        algorithm: str | Iterable[str] | None = None,
        sweep_id: int | None = None,
        tag: str | None = None,
        rho_c: float | None = None,
        q: str | None = None,
        notes: str | None = None,
        sort: str | None = None,
        limit: int | None = None,
        offset: int | None = None,
        save_to: str | Path | None = None,
    ) -> pd.DataFrame:
        """``GET /api/runs.csv``: one row per run matching the filters of ``GET /api/runs``
        (``notes``: text in the notes), at most ``limit`` (the server's cap: 100000) from
        ``offset``; columns ``id, name, algorithm, method, ..., notes, uuid``."""
        params = run_filters(status, algorithm, sweep_id, tag, rho_c, q, sort=sort, notes=notes)
        params.update({k: v for k, v in (("limit", limit), ("offset", offset)) if v is not None})
        return self.read_csv("/api/runs.csv", params, save_to=save_to)

    def compare_csv(
        self, run_ids: Iterable[int], *, save_to: str | Path | None = None
    ) -> pd.DataFrame:
        """``GET /api/compare.csv``: the comparison matrix, one row per method x rho_c cell
        (``n``, ``run_ids``, ``<key>_mean``, ``<key>_std``, ``outcome_*_sum``)."""
        params = {"ids": id_list(run_ids, "run_ids")}
        return self.read_csv("/api/compare.csv", params, save_to=save_to)

    def compare_config_csv(
        self, run_ids: Iterable[int], *, save_to: str | Path | None = None
    ) -> pd.DataFrame:
        """``GET /api/compare/config.csv``: the config keys whose values differ among the runs,
        one row per key (``key``, then ``run_<id>`` per run; keys equal everywhere are left
        out)."""
        params = {"ids": id_list(run_ids, "run_ids")}
        return self.read_csv("/api/compare/config.csv", params, save_to=save_to)

    def episodes_csv(self, run_id: int, *, save_to: str | Path | None = None) -> pd.DataFrame:
        """``GET /api/runs/{id}/episodes.csv``: the training episodes with their evaluation
        columns (``eval_return, cost, eval_A_f, ...``; empty where an episode had none)."""
        return self.read_csv(f"/api/runs/{int(run_id)}/episodes.csv", save_to=save_to)

    def evaluation_episodes_csv(
        self,
        run_id: int | None = None,
        *,
        run_ids: Iterable[int] | None = None,
        sweep_id: int | None = None,
        save_to: str | Path | None = None,
    ) -> pd.DataFrame:
        """Every episode of the final evaluation (current attempt): of one run (``run_id``:
        ``GET /api/runs/{id}/evaluation_episodes.csv``) or of many (``run_ids`` or ``sweep_id``:
        ``GET /api/evaluation_episodes.csv``, for paired statistics). Give exactly one.

        Columns ``run_id, attempt, model, set, index, return, cost, A_f, E_mpc, mpc_solves,
        mpc_time_s, length, outcome``.
        """
        if run_id is not None:
            if run_ids is not None or sweep_id is not None:
                raise ValueError("run_id: give run_id, run_ids or sweep_id, only one of them")
            path = f"/api/runs/{int(run_id)}/evaluation_episodes.csv"
            return self.read_csv(path, save_to=save_to)
        params = selection(run_ids, sweep_id)
        return self.read_csv("/api/evaluation_episodes.csv", params, save_to=save_to)

    def trace_csv(
        self, run_id: int, episode: int | str = "last", *, save_to: str | Path | None = None
    ) -> pd.DataFrame:
        """``GET /api/runs/{id}/trace.csv``: the whole trace of one evaluation episode ("last"
        or an index), never downsampled, one row per step and one column per field."""
        params = {"episode": episode}
        return self.read_csv(f"/api/runs/{int(run_id)}/trace.csv", params, save_to=save_to)

    # --- bundles --------------------------------------------------------------------------

    def export_bundle(
        self,
        path: str | Path,
        *,
        run_ids: Iterable[int] | None = None,
        sweep_id: int | None = None,
        without_files: bool = False,
        skip_unfinished: bool = False,
    ) -> Path:
        """``GET /api/export``: download a bundle (``.tar.gz``) of the listed runs or of a
        sweep's (exactly one of ``run_ids``, ``sweep_id``) to the file ``path``; returns it.

        ``without_files``: leave the checkpoint files out; ``skip_unfinished``: leave queued
        and running runs out (else they are a 409). Written to ``<path>.partial`` first and
        renamed once complete.
        """
        params = selection(run_ids, sweep_id)
        if without_files:
            params["without_files"] = "true"
        if skip_unfinished:
            params["skip_unfinished"] = "true"
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.with_name(target.name + ".partial")
        self._stream_to_file("/api/export", partial, params)
        return partial.replace(target)

    def import_bundle(self, path: str | Path) -> dict[str, Any]:
        """``POST /api/import``: upload the bundle file ``path`` (streamed); returns the summary
        (``runs_imported``, ``runs_present``: runs this server held already, ``run_ids``: the
        bundle's id -> this server's, ``sweeps_created``, ``files_written``, ...). Importing a
        bundle twice adds nothing."""
        with Path(path).open("rb") as handle:
            result: dict[str, Any] = self._json(
                "POST",
                "/api/import",
                content=handle,
                headers={"Content-Type": "application/gzip"},
            )
        return result
