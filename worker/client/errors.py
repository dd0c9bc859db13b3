"""The client's errors: an error answer of the server, a run that did not succeed."""

from __future__ import annotations

from typing import Any


class ApiError(Exception):
    """The server answered with an error status (4xx or 5xx).

    ``detail`` is the body's ``detail`` as sent (a string, or for 422 and field-level 409s a
    list of ``{"field", "loc", "msg", "type"}``); ``fields`` are the dotted field names of that
    list (``["hyperparameters.batch_size"]``), empty when the detail is a plain message.
    """

    def __init__(self, method: str, url: str, status_code: int, detail: Any) -> None:
        self.method = method
        self.url = url
        self.status_code = status_code
        self.detail = detail
        self.fields: list[str] = [
            str(item["field"])
            for item in (detail if isinstance(detail, list) else [])
            if isinstance(item, dict) and "field" in item
        ]
        super().__init__(f"{method} {url}: {status_code} {self._describe()}")

    def _describe(self) -> str:
        if isinstance(self.detail, list):
            parts = [
                f"{item.get('field') or 'request'}: {item.get('msg')}"
                if isinstance(item, dict)
                else str(item)
                for item in self.detail
            ]
            return "; ".join(parts)
        return str(self.detail)


class RunFailedError(Exception):
    """``Client.wait`` saw the run end as failed or cancelled; ``run`` is the final Run."""

    def __init__(self, run: dict[str, Any]) -> None:
        self.run = run
        reason = f": {run['error']}" if run.get("error") else ""
        super().__init__(f"run {run['id']} ended {run['status']}{reason}")
