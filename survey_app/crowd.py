"""Crowd platforms (Prolific, MTurk): what a participant's link carries, and the end page's code.

A Prolific study links to ``/?PROLIFIC_PID=...&STUDY_ID=...&SESSION_ID=...``; an MTurk HIT to
``/?workerId=...&assignmentId=...&hitId=...`` (``assignmentId=ASSIGNMENT_ID_NOT_AVAILABLE`` while a
worker previews the HIT). The platform id becomes the rater id (``SurveyStore.arrive``); the study
and session ids (MTurk: the HIT and assignment ids) are stored beside it.

At the end a participant gets the bundle's completion code and, where there is one, is sent on to
the completion URL: Prolific's ``https://app.prolific.com/submissions/complete?cc=CODE`` unless
``--completion-url`` names another. A rater who failed an attention check gets the failed-check code
(its URL: the same URL with ``cc`` set to that code).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Mapping
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

from pipeline.common.errors import InputError

NO_PLATFORM = "none"
PLATFORM_NAMES = {"prolific": "Prolific", "mturk": "MTurk"}
CODE_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
URL_CHARS_RE = re.compile(r"[A-Za-z0-9\-._~:/?#\[\]@!$&()*+,;=%]+")  # RFC 3986, less quotes
PROLIFIC_COMPLETION_URL = "https://app.prolific.com/submissions/complete?cc={code}"
MTURK_PREVIEW = "ASSIGNMENT_ID_NOT_AVAILABLE"


@dataclass(frozen=True)
class LinkKeys:
    """A platform's query parameters: the participant id, the study and the session."""

    participant: str
    study: str
    session: str


LINK_KEYS = {"prolific": LinkKeys("PROLIFIC_PID", "STUDY_ID", "SESSION_ID"),
             "mturk": LinkKeys("workerId", "hitId", "assignmentId")}
PLATFORM_PARAMS = tuple(k for keys in LINK_KEYS.values() for k in (keys.participant, keys.study, keys.session))


@dataclass(frozen=True)
class Arrival:
    """A participant arriving from a platform's link (``participant`` None in an MTurk preview)."""

    platform: str
    participant: str | None
    study_id: str | None = None
    session_id: str | None = None

    @property
    def preview(self) -> bool:
        return self.participant is None


def platform_name(platform: str) -> str:
    """How a platform is named to raters ('Prolific', 'MTurk')."""
    return PLATFORM_NAMES.get(platform, platform)


def study_link(platform: str, base: str) -> str:
    """The link to give the platform: ``base`` with its placeholders (Prolific fills in
    ``{{%PROLIFIC_PID%}}`` etc.; an MTurk external HIT appends workerId, assignmentId and hitId)."""
    if platform == "prolific":
        return base + "?PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"
    if platform == "mturk":
        return base + "?workerId=...&assignmentId=...&hitId=..."
    return base


def read_arrival(params: Mapping[str, str]) -> Arrival | None:
    """The platform arrival in a link's query parameters; None when the link carries no platform
    parameter. A malformed id, or parameters of two platforms at once, is an InputError."""
    from .storage import check_extra_id, check_platform_id

    found = [p for p, keys in LINK_KEYS.items()
             if any(k in params for k in (keys.participant, keys.study, keys.session))]
    if not found:
        return None
    if len(found) > 1:
        raise InputError("the link carries both Prolific and MTurk parameters", field="link")
    platform, keys = found[0], LINK_KEYS[found[0]]
    participant, study, session = (params.get(k) or None for k in (keys.participant, keys.study, keys.session))
    if platform == "mturk" and session == MTURK_PREVIEW:
        return Arrival(platform, None, check_extra_id(keys.study, study), None)
    if participant is None:
        raise InputError(f"the link has no {keys.participant}", field=keys.participant)
    check_platform_id(platform, participant)
    return Arrival(platform, participant, check_extra_id(keys.study, study), check_extra_id(keys.session, session))


# --- the build config's platform fields -------------------------------------------------------

def check_code(flag: str, code: object) -> None:
    """A completion code: 1..64 letters, digits, '-' or '_' (it goes into a URL and onto the page)."""
    if not isinstance(code, str) or not CODE_RE.fullmatch(code):
        raise InputError("a completion code is 1 to 64 letters, digits, '-' or '_'", field=flag, value=code)


def check_url(flag: str, url: object) -> None:
    """A completion URL: http(s) with a host, no spaces or quotes."""
    ok = isinstance(url, str) and URL_CHARS_RE.fullmatch(url) is not None
    parts = urlsplit(url) if ok else None
    if not ok or parts.scheme not in ("http", "https") or not parts.netloc:
        raise InputError("must be an http:// or https:// URL with a host", field=flag, value=url)


def check_platform_config(cfg) -> None:
    """The platform fields of a BuildConfig (errors name the `sculpt survey build` flag)."""
    from .storage import PLATFORMS

    if cfg.platform not in PLATFORMS:
        raise InputError(f"must be one of {', '.join(PLATFORMS)}", field="platform", value=cfg.platform)
    given = {"completion-code": cfg.completion_code, "completion-url": cfg.completion_url,
             "failed-check-code": cfg.failed_check_code}
    if cfg.platform == NO_PLATFORM:
        for flag, value in given.items():
            if value is not None:
                raise InputError("needs --platform prolific or mturk", field=flag, value=value)
        return
    if cfg.completion_code is None:
        raise InputError(f"--platform {cfg.platform} needs a --completion-code", field="completion-code")
    check_code("completion-code", cfg.completion_code)
    if cfg.failed_check_code is not None:
        check_code("failed-check-code", cfg.failed_check_code)
    if cfg.completion_url is not None:
        check_url("completion-url", cfg.completion_url)


def default_completion_url(cfg) -> str | None:
    """The completion URL when none is given: Prolific's with the code; MTurk has none (the worker
    enters the code on the HIT)."""
    if cfg.platform == "prolific" and cfg.completion_code:
        return PROLIFIC_COMPLETION_URL.format(code=cfg.completion_code)
    return None


def _with_code(url: str, code: str) -> str:
    """``url`` with its ``cc`` query parameter (if it has one) set to ``code``."""
    parts = urlsplit(url)
    query = parse_qsl(parts.query, keep_blank_values=True)
    if not any(k == "cc" for k, _ in query):
        return url
    return urlunsplit(parts._replace(query=urlencode([(k, code if k == "cc" else v) for k, v in query])))


def completion(cfg, attention_passed: bool | None) -> tuple[str, str | None] | None:
    """(code, URL or None) for the end page of a rater; None for a survey without a platform.

    ``attention_passed`` False (an attention check failed) gives the failed-check code where one was
    set, else the normal code.
    """
    if cfg.platform == NO_PLATFORM or not cfg.completion_code:
        return None
    code = cfg.failed_check_code if attention_passed is False and cfg.failed_check_code else cfg.completion_code
    url = cfg.completion_url or default_completion_url(cfg)
    return code, (_with_code(url, code) if url else None)
