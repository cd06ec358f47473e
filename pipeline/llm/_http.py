"""A small JSON-over-HTTP POST with a timeout (stdlib urllib); every failure is a BackendError."""

from __future__ import annotations

import json
import socket
import urllib.error
import urllib.request

from .base import BackendError


def post_json(url: str, body: dict, headers: dict | None = None, timeout: float = 60.0) -> dict:
    """POST ``body`` as JSON to ``url``; return the decoded JSON response object."""
    return request_json(url, body, headers, timeout)


def get_json(url: str, headers: dict | None = None, timeout: float = 5.0) -> dict:
    """GET ``url``; return the decoded JSON response object."""
    return request_json(url, None, headers, timeout)


def request_json(url: str, body: dict | None, headers: dict | None = None, timeout: float = 60.0) -> dict:
    """POST ``body`` as JSON (GET when it is None) to ``url``; the decoded JSON object, or a BackendError."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method="GET" if body is None else "POST",
                                 headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            text = resp.read().decode("utf-8", "replace")
    except urllib.error.HTTPError as e:
        try:
            detail = e.read().decode("utf-8", "replace")[:300]
        except Exception:
            detail = ""
        raise BackendError(f"HTTP {e.code} from {url}: {detail}".strip()) from None
    except (socket.timeout, TimeoutError):
        raise BackendError(f"timed out after {timeout:g} s waiting for {url}") from None
    except urllib.error.URLError as e:
        reason = e.reason
        if isinstance(reason, (socket.timeout, TimeoutError)):
            raise BackendError(f"timed out after {timeout:g} s waiting for {url}") from None
        raise BackendError(f"cannot reach {url}: {reason}") from None
    except (ConnectionError, OSError) as e:
        raise BackendError(f"connection to {url} failed: {e}") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError:
        raise BackendError(f"response from {url} is not JSON: {text[:200]!r}") from None
    if not isinstance(obj, dict):
        raise BackendError(f"response from {url} is not a JSON object")
    return obj
