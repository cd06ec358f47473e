"""The rater flow: consent, instructions, one item at a time, thanks.

A rater is a random token in the URL (``?rater=TOKEN``), made on consent, so the same link resumes.
The page shows only the item's image and its shape word; it never shows any stored answer.
Both questions must be answered before Next; each item's answers are committed when Next is pressed.
"""

from __future__ import annotations

import streamlit as st

from pipeline.common.errors import InputError
from pipeline.trial.ratings import QUESTION_TEXT, QUESTIONS, SCALE, SCALE_ENDS

from .context import get_bundle, get_store, image_bytes
from .settings import load_settings

QUERY_KEY = "rater"

CSS = """
<style>
.block-container {max-width: 760px; padding-top: 2rem;}
header[data-testid="stHeader"] {display: none;}
[data-testid="stElementToolbar"] {display: none;}
[data-testid="stFullScreenFrame"]:has([data-testid="stImage"]) {display: flex; justify-content: center;}
[data-testid="stImage"] img {border-radius: 10px; box-shadow: 0 2px 12px rgba(0,0,0,.14);}
[data-testid="stRadio"] [data-testid="stWidgetLabel"] p {font-size: 1.08rem;}
[data-testid="stRadioOption"] p {font-size: 1rem;}
.survey-shape {font-size: 1.15rem; color: #444; text-align: center; margin: .3rem 0 1rem 0;}
</style>
"""


def _scale_label(question: str):
    low, high = SCALE_ENDS[question]

    def fmt(v: int) -> str:
        return f"{v} = {low}" if v == SCALE[0] else f"{v} = {high}" if v == SCALE[-1] else str(v)

    return fmt


def consent_page(store, n_items: int) -> None:
    """Consent: what the survey is, what is stored, and an explicit agreement before a token is made."""
    st.title("Rating clay shapes")
    minutes = max(1, round(n_items * 20 / 60))
    st.markdown(
        f"""
This short survey is part of a research project on robots that sculpt clay from a text prompt.
You will see **{n_items} images** of clay shapes, one at a time, and answer two questions about each
on a scale from 1 to 5. It takes about **{minutes} minute{'s' if minutes != 1 else ''}**.

- Taking part is voluntary; you may stop at any time and come back later with the same link.
- We store only your ratings and when you gave them, under a random code. No name, e-mail or
  other personal data is asked for or kept.
- Your ratings are used for research and may be published in aggregate form.
"""
    )
    agreed = st.checkbox("I have read the above and agree to take part.", key="consent")
    if st.button("Start the survey", type="primary", disabled=not agreed):
        rater_id = store.new_rater()
        st.query_params[QUERY_KEY] = rater_id
        st.session_state["instructions_seen"] = False
        st.rerun()


def instructions_page(total: int) -> None:
    st.title("Instructions")
    st.markdown(
        f"""
You will see **{total} shapes**, one at a time. For each shape, please answer both questions:

1. *How well does this shape match the prompt?* from **1 = not at all** to **5 = extremely**.
2. *What would you rate the quality of this shape?* from **1 = poor** to **5 = excellent**.

There are no right or wrong answers: go with your first impression. Once you press **Next**, your
answers are saved and cannot be changed. A few items may ask you to pick a particular value:
please do as they say.

The address in your browser now holds your personal code. Bookmark it to finish later.
"""
    )
    if st.button("Begin", type="primary"):
        st.session_state["instructions_seen"] = True
        st.rerun()


def thanks_page() -> None:
    st.title("Thank you!")
    st.success("All your answers are saved. You can close this page now.")


def item_page(store, bundle, rater_id: str, item, done: int, total: int) -> None:
    """One item: progress, the image, the shape word and the questions not yet answered."""
    if st.session_state.get("shown_item") != item.id:
        store.mark_shown(rater_id, item.id)
        st.session_state["shown_item"] = item.id
    st.progress(done / total, text=f"Shape {done + 1} of {total}")
    st.image(image_bytes(bundle, item), width=512, output_format="PNG")
    st.markdown(f"<div class='survey-shape'>Prompt: <b>{_escape(item.shape)}</b></div>", unsafe_allow_html=True)
    pending = [q for q in QUESTIONS if q not in store.answered_questions(rater_id, item.id)]
    with st.form(key=f"form_{item.id}", border=False):
        values = {}
        for n, q in enumerate(pending, 1):
            values[q] = st.radio(f"**{n}. {QUESTION_TEXT[q].format(shape=item.shape)}**", SCALE, index=None,
                                 horizontal=True, format_func=_scale_label(q), key=f"{q}_{item.id}")
        submitted = st.form_submit_button("Next", type="primary")
    if not submitted:
        return
    missing = [q for q, v in values.items() if v is None]
    if missing:
        st.warning("Please answer both questions before going on." if len(pending) > 1
                   else "Please answer the question before going on.")
        return
    try:
        store.answer_item(rater_id, item.id, values)
    except InputError:
        pass  # already answered (a double click, or another tab): the next rerun moves on
    st.rerun()


def _escape(text: str) -> str:
    import html

    return html.escape(text, quote=True)


def unknown_link_page() -> None:
    st.title("Rating clay shapes")
    st.error("This survey link is not valid. Check that you copied the whole link, or start anew.")
    if st.button("Start a new survey"):
        del st.query_params[QUERY_KEY]
        st.rerun()


def render() -> None:
    """The rater page: picks the step from the URL's rater token and what the database holds."""
    st.html(CSS)
    settings = load_settings()
    store, bundle = get_store(settings), get_bundle(settings)
    rater_id = st.query_params.get(QUERY_KEY)
    if not rater_id:
        consent_page(store, len(bundle.items))
        return
    if not store.has_rater(rater_id):
        unknown_link_page()
        return
    nxt = store.next_item(rater_id)
    if nxt is None:
        store.finish(rater_id)
        thanks_page()
        return
    done, total = store.progress(rater_id)
    if done == 0 and not st.session_state.get("instructions_seen", False):
        instructions_page(total)
        return
    _, item = nxt
    item_page(store, bundle, rater_id, item, done, total)
