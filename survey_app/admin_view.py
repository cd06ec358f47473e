"""The admin page: progress per rater and per item, behind a password (never a default).

The password comes from ``settings.admin_password()``; comparisons use ``hmac.compare_digest``.
The page shows counts and times, never a rater's ratings; the ratings CSV comes from
`sculpt survey export` on the server, never a download (Streamlit serves those without the password).
A rater's data is withdrawn here on request (pick the id, type it again, press the button), as with
`sculpt survey withdraw`; the withdrawals table shows what was removed, when and why.
"""

from __future__ import annotations

import hmac
import time

import streamlit as st

from pipeline.common.errors import InputError

from .context import get_store
from .settings import admin_password, load_settings
from .storage import WITHDRAWAL_COLUMNS

WRONG_PASSWORD_DELAY_S = 0.5  # slows guessing down


def check_password(given: str, expected: str) -> bool:
    """Constant-time comparison of two passwords."""
    return hmac.compare_digest(given.encode("utf-8"), expected.encode("utf-8"))


def login(expected: str) -> bool:
    """Ask for the password once per session; True when this session is logged in."""
    if st.session_state.get("admin_ok"):
        return True
    st.title("Survey admin")
    with st.form("admin_login"):
        given = st.text_input("Password", type="password")
        submitted = st.form_submit_button("Log in")
    if submitted:
        if check_password(given, expected):
            st.session_state["admin_ok"] = True
            st.rerun()
        time.sleep(WRONG_PASSWORD_DELAY_S)
        st.error("Wrong password.")
    return False


def dashboard() -> None:
    """Progress figures and tables."""
    import pandas as pd

    store = get_store(load_settings())
    progress = store.rater_progress()
    raters = pd.DataFrame(progress,
                          columns=["rater_id", "platform", "started_at", "finished_at", "answered", "assigned",
                                   "last_answer_at", "attention_passed", "withdrawn_at"])
    items = pd.DataFrame(store.item_progress(),
                         columns=["item_id", "kind", "shape", "source", "raters_done", "raters_assigned"])
    st.title("Survey admin")
    c1, c2, c3, c4 = st.columns(4)
    c1.metric("Raters started", len(raters))
    c2.metric("Raters finished", int(raters["finished_at"].notna().sum()) if len(raters) else 0)
    c3.metric("Items", len(items))
    c4.metric("Items answered", int(raters["answered"].sum()) if len(raters) else 0)
    st.subheader("Per rater")
    st.dataframe(raters, hide_index=True)
    st.subheader("Per item")
    st.dataframe(items, hide_index=True)
    withdraw_control(store, [r["rater_id"] for r in progress if r["withdrawn_at"] is None])
    # no download here: Streamlit serves a download's file at /media/<hash>.csv to anyone, password or not
    from .storage import redact_url

    st.caption("The ratings table: run this on the server.")
    st.code(f"sculpt survey export --db '{redact_url(store.url)}' --out ratings.csv", language="bash")
    if st.button("Log out"):
        st.session_state["admin_ok"] = False
        st.rerun()


def withdraw_control(store, active: list[str]) -> None:
    """Withdraw one rater: pick the id, type it again, press the button; then the withdrawals table.

    The rater's answers and assignments are removed (``SurveyStore.withdraw``), nobody else's.
    """
    st.subheader("Withdraw a rater")
    done = st.session_state.pop("withdraw_done", None)
    if done:
        st.success(done)
    st.caption("Removes every answer of one rater, on their request (a consent form promises it). "
               "It cannot be undone; the withdrawal itself is recorded below.")
    with st.form("withdraw_form", clear_on_submit=True):
        chosen = st.selectbox("Rater id", active, index=None, placeholder="choose the rater", key="withdraw_rater")
        typed = st.text_input("Type the rater id again to confirm", key="withdraw_confirm")
        reason = st.text_input("Reason (kept in the withdrawals table)", value="requested by the rater",
                               key="withdraw_reason")
        go = st.form_submit_button("Withdraw this rater's data", key="withdraw_go")
    if go:
        if not chosen:
            st.error("Choose a rater first; nothing was removed.")
        elif typed.strip() != chosen:
            st.error("The typed id does not match the chosen rater; nothing was removed.")
        else:
            try:
                n = store.withdraw(chosen, reason=reason.strip() or "requested", by="admin page")
            except InputError as e:
                st.error(str(e))
            else:
                st.session_state["withdraw_done"] = f"Rater {chosen} withdrawn: {n} answers removed."
                st.rerun()
    withdrawals = store.withdrawals()
    if withdrawals:
        import pandas as pd

        st.dataframe(pd.DataFrame(withdrawals, columns=list(WITHDRAWAL_COLUMNS)), hide_index=True)
    else:
        st.caption("No withdrawals so far.")


def render() -> None:
    expected = admin_password()
    if not expected:  # the page is not registered then; this guards a direct import
        st.error("The admin page is disabled: no admin password is configured.")
        return
    if login(expected):
        dashboard()
