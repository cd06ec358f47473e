"""A bound on how often one browser session's page may run: a guard against rerun loops.

Streamlit has shipped versions in which ``st.rerun()`` after a button press reran forever
(streamlit#7629, #9232), and the issue reports a server re-running a page at high CPU long after
its browsers had gone. A person cannot make a page run 40 times in 5 seconds; a loop does so at
once. Past that rate the page stops without rerunning, so a loop ends on its first pass through
the guard whatever started it, and a rater who reloads gets a fresh session.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, MutableMapping


@dataclass(frozen=True)
class RerunLimit:
    """At most ``runs`` script runs of one session within ``window_s`` seconds."""

    runs: int = 40
    window_s: float = 5.0


STATE_KEY = "_survey_run_times"


def over_limit(state: MutableMapping, limit: RerunLimit = RerunLimit(),
               clock: Callable[[], float] = time.monotonic) -> bool:
    """Record this run in ``state`` (a session's state) and say whether the session ran more than
    ``limit.runs`` times within the last ``limit.window_s`` seconds."""
    now = clock()
    times = state.get(STATE_KEY)
    if not isinstance(times, deque):
        times = deque(maxlen=limit.runs + 1)
        state[STATE_KEY] = times
    times.append(now)
    while times and now - times[0] > limit.window_s:
        times.popleft()
    return len(times) > limit.runs
