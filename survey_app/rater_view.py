"""The rater flow: consent, instructions, one item at a time, thanks.

A rater is a random token in the URL (``?rater=TOKEN``), made on consent, so the same link resumes.
With a crowd platform (a bundle built with ``--platform prolific|mturk``) the platform's id in the
link (``PROLIFIC_PID``; MTurk's ``workerId``) becomes the rater id on consent instead, and the end
page shows the completion code and sends the rater on to the completion URL (``survey_app.crowd``).
The page shows only the item's image and its shape word; it never shows any stored answer.
Both questions must be answered before Next; each item's answers are committed when Next is pressed.
A value the page did not offer (a tampered request) is refused: nothing is stored.
"""

from __future__ import annotations

import html
import logging
import json
import uuid

import streamlit as st

from pipeline.common.errors import InputError
from pipeline.trial.ratings import QUESTION_TEXT, QUESTIONS, SCALE, SCALE_ENDS

from .context import get_bundle, get_store, image_bytes
from .crowd import PLATFORM_PARAMS, Arrival, completion, platform_name, read_arrival
from .rerun_guard import RerunLimit, over_limit
from .settings import load_settings

LOG = logging.getLogger(__name__)

QUERY_KEY = "rater"
VISIT_KEY = "survey_visit"  # this browser session's visit id (made once per session)
REFUSED_KEY = "survey_answer_refused"
REDIRECT_S = 5  # seconds the end page waits before sending a platform rater on
MAX_REFUSALS = 50  # forged values refused per item and session before an error is let through
REFUSED = "That answer was not accepted: please choose a value from 1 to 5."
# Both scales lay out the same at any width: a 5-column grid, value k of either question in column k.
RADIO_GRID_SELECTOR = '[data-testid="stRadio"] [data-testid="stRadioGroup"]'

CSS = """
<style>
.block-container {max-width: 760px; padding-top: 2rem;}
header[data-testid="stHeader"] {display: none;}
[data-testid="stElementToolbar"] {display: none;}
[data-testid="stFullScreenFrame"]:has([data-testid="stImage"]) {display: flex; justify-content: center;}
[data-testid="stImage"] img {border-radius: 10px; box-shadow: 0 2px 12px rgba(0,0,0,.14);}
[data-testid="stRadio"] [data-testid="stWidgetLabel"] p {font-size: 1.08rem;}
[data-testid="stRadioOption"] p {font-size: 1rem;}
[data-testid="stRadio"] {width: 100%;}
RADIO_GRID {display: grid; grid-template-columns: repeat(5, minmax(0, 1fr)); column-gap: .5rem;
  row-gap: .25rem; align-items: start; width: 100%;}
RADIO_GRID > * {min-width: 0;}
@media (max-width: 640px) {  /* a phone: each value's circle above its label, centred in its column */
  RADIO_GRID {column-gap: .25rem;}
  RADIO_GRID [data-testid="stRadioOption"] > div {flex-direction: column; align-items: center; gap: .25rem;}
  RADIO_GRID [data-testid="stRadioOption"] p {font-size: .88rem; text-align: center; overflow-wrap: break-word;
    hyphens: auto;}
  RADIO_GRID [data-testid="stRadioOption"] {padding-right: 0;}
}
.survey-shape {font-size: 1.15rem; color: #444; text-align: center; margin: .3rem 0 1rem 0;}
.survey-code {font-size: 2rem; font-weight: 700; letter-spacing: .08em; text-align: center; padding: .8rem;
  margin: .5rem 0 1rem 0; border: 2px dashed #888; border-radius: 10px; font-family: monospace;}
</style>
""".replace("RADIO_GRID", RADIO_GRID_SELECTOR)


def _scale_label(question: str):
    low, high = SCALE_ENDS[question]

    def fmt(v: int) -> str:
        return f"{v} = {low}" if v == SCALE[0] else f"{v} = {high}" if v == SCALE[-1] else str(v)

    return fmt


def _items_per_rater(bundle) -> int:
    """How many items one rater sees: K shape items (or all) plus every attention check."""
    k = bundle.config.items_per_rater
    if k is None:
        return len(bundle.items)
    return int(k) + sum(1 for it in bundle.items if it.kind == "attention")


def _survey_text(n_items: int, platform: str) -> str:
    minutes = max(1, round(n_items * 20 / 60))
    if platform == "none":
        stored = ("We store only your ratings and when you gave them, under a random code. No name, e-mail or\n"
                  "  other personal data is asked for or kept.")
        code = "the code in your link"
    else:
        name = platform_name(platform)
        stored = (f"We store your ratings, when you gave them, and your {name} ID with the study and session\n"
                  f"  ids {name} sends (to match your submission). No name, e-mail or other personal data is\n"
                  "  asked for or kept.")
        code = f"your {name} ID"
    return f"""
This short survey is part of a research project on robots that sculpt clay from a text prompt.
You will see **{n_items} images** of clay shapes, one at a time, and answer two questions about each
on a scale from 1 to 5. It takes about **{minutes} minute{'s' if minutes != 1 else ''}**.

- Taking part is voluntary; you may stop at any time and come back later with the same link.
- {stored}
- Your ratings are used for research and may be published in aggregate form.
- You may withdraw: ask the researchers to remove your ratings, quoting {code}.
"""


def consent_page(store, n_items: int, *, arrival: Arrival | None = None) -> None:
    """Consent: what the survey is, what is stored, and an explicit agreement before a rater is
    registered (a random token, or with ``arrival`` the platform's participant id)."""
    st.title("Rating clay shapes")
    st.markdown(_survey_text(n_items, arrival.platform if arrival else "none"))
    agreed = st.checkbox("I have read the above and agree to take part.", key="consent")
    if st.button("Start the survey", type="primary", disabled=not agreed):
        if arrival is None:
            _enter(store.new_rater())
        try:
            rater_id = store.arrive(arrival.platform, arrival.participant, study_id=arrival.study_id,
                                    session_id=arrival.session_id)
        except InputError as e:  # withdrew meanwhile, or an id the store refuses
            st.error(f"This survey link cannot be used: {e}")
            return
        _enter(rater_id)


def _enter(rater_id: str) -> None:
    """Put the rater's id in the link (dropping any platform parameters) and start over from it."""
    for key in PLATFORM_PARAMS:
        if key in st.query_params:
            del st.query_params[key]
    st.query_params[QUERY_KEY] = rater_id
    st.session_state["instructions_seen"] = False
    st.rerun()


def preview_page(n_items: int, platform: str) -> None:
    """An MTurk HIT preview: what the task is, no start."""
    st.title("Rating clay shapes")
    st.markdown(_survey_text(n_items, platform))
    st.info("This is a preview. Accept the HIT to start the survey.")


def instructions_page(total: int) -> None:
    """How to rate, before the first item."""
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
    st.button("Begin", type="primary", on_click=_begin)  # a callback: the next run shows the first item


def _begin() -> None:
    st.session_state["instructions_seen"] = True


def thanks_page() -> None:
    """The end of a survey without a platform."""
    st.title("Thank you!")
    st.success("All your answers are saved. You can close this page now.")


def redirect_html(url: str, where: str, seconds: int = REDIRECT_S) -> str:
    """A countdown that sends the browser to ``url`` (a link stays on the page if it is blocked)."""
    target = json.dumps(url).replace("<", "\\u003c").replace(">", "\\u003e")
    return f"""
<p class="survey-redirect">Taking you back to {html.escape(where)} in <span id="survey-countdown">{seconds}</span> s.
If nothing happens, use the link: <a href="{html.escape(url, quote=True)}">{html.escape(url)}</a></p>
<script>
(function () {{
  if (window.__surveyRedirect) return;
  window.__surveyRedirect = true;
  var left = {int(seconds)};
  var timer = setInterval(function () {{
    left -= 1;
    var el = document.getElementById("survey-countdown");
    if (el) el.textContent = String(Math.max(left, 0));
    if (left <= 0) {{ clearInterval(timer); window.location.assign({target}); }}
  }}, 1000);
}})();
</script>
"""


def end_page(store, bundle, rater_id: str) -> None:
    """The last page: thanks; with a platform also the completion code and the way back to it."""
    store.finish(rater_id)
    info = store.rater_info(rater_id) or {}
    target = completion(bundle.config, info.get("attention_passed"))
    if target is None:
        thanks_page()
        return
    code, url = target
    name = platform_name(bundle.config.platform)
    st.title("Thank you!")
    st.success("All your answers are saved.")
    st.markdown(f"Your {name} completion code:")
    st.markdown(f"<div class='survey-code'>{html.escape(code)}</div>", unsafe_allow_html=True)
    st.code(code, language=None)
    if url:
        st.link_button(f"Back to {name} to complete your submission", url, type="primary")
        st.html(redirect_html(url, name), unsafe_allow_javascript=True)
    else:
        st.info(f"Enter this code on the {name} page of the task to complete it, then close this page.")


def _radio_key(question: str, item_id: str, generation: int) -> str:
    return f"{question}_{item_id}" if generation == 0 else f"{question}_{item_id}_{generation}"


def _drop_widget(key: str) -> None:
    try:
        del st.session_state[key]
    except Exception:  # noqa: BLE001 - best effort: the next run uses fresh keys anyway
        pass


def _visit() -> str:
    """This browser session's visit id (one per session: a resume in a new session is a new visit)."""
    if VISIT_KEY not in st.session_state:
        st.session_state[VISIT_KEY] = uuid.uuid4().hex
    return st.session_state[VISIT_KEY]


def _offered(value) -> bool:
    return type(value) is int and value in SCALE


def item_page(store, bundle, rater_id: str, item, done: int, total: int) -> None:
    """One item: progress, the image, the shape word and the questions not yet answered."""
    if st.session_state.get("shown_item") != item.id:
        store.mark_shown(rater_id, item.id, visit=_visit())
        st.session_state["shown_item"] = item.id
    st.progress(done / total, text=f"Shape {done + 1} of {total}")
    st.image(image_bytes(bundle, item), width=512, output_format="PNG")
    st.markdown(f"<div class='survey-shape'>Prompt: <b>{html.escape(item.shape, quote=True)}</b></div>",
                unsafe_allow_html=True)
    if st.session_state.pop(REFUSED_KEY, False):
        st.warning(REFUSED)
    pending = [q for q in QUESTIONS if q not in store.answered_questions(rater_id, item.id)]
    gen_key = f"survey_form_generation_{item.id}"
    generation = st.session_state.get(gen_key, 0)
    with st.form(key=f"form_{item.id}", border=False):
        values = {}
        for n, q in enumerate(pending, 1):
            key = _radio_key(q, item.id, generation)
            try:
                values[q] = st.radio(f"**{n}. {QUESTION_TEXT[q].format(shape=item.shape)}**", SCALE, index=None,
                                     horizontal=True, format_func=_scale_label(q), key=key, width="stretch")
            except (TypeError, ValueError, KeyError, IndexError):  # a forged value of another type
                if generation >= MAX_REFUSALS:  # not a forged value, then: never rerun in a loop
                    raise
                for q2 in pending:
                    _drop_widget(_radio_key(q2, item.id, generation))
                st.session_state[gen_key] = generation + 1  # fresh radios: the forged state is left behind
                st.session_state[REFUSED_KEY] = True
                st.rerun()
        submitted = st.form_submit_button("Next", type="primary")
    if not submitted:
        return
    missing = [q for q, v in values.items() if v is None]
    if missing:
        st.warning("Please answer both questions before going on. Please choose a value from 1 to 5 for each."
                   if len(pending) > 1 else
                   "Please answer the question before going on. Please choose a value from 1 to 5.")
        return
    if not all(_offered(v) for v in values.values()):  # never reaches the store
        st.warning(REFUSED)
        return
    try:
        store.answer_item(rater_id, item.id, values)
    except InputError:
        pass  # already answered (a double click, or another tab): the next rerun moves on
    st.rerun()


def unknown_link_page() -> None:
    """A ?rater= code the database does not know."""
    st.title("Rating clay shapes")
    st.error("This survey link is not valid. Check that you copied the whole link, or start anew.")
    if st.button("Start a new survey"):
        del st.query_params[QUERY_KEY]
        st.rerun()


def withdrawn_page() -> None:
    """A rater who withdrew: their data is gone, and the link starts nothing."""
    st.title("Rating clay shapes")
    st.info("You withdrew from this survey, and your ratings were removed at your request. "
            "Nothing more can be added under this code. Thank you for your time.")


def bad_platform_link_page(message: str) -> None:
    """A platform link that cannot be used (a malformed id, or a survey not run on that platform)."""
    st.title("Rating clay shapes")
    st.error(message)


def arrival_page(store, bundle) -> None:
    """A link without a rater id: consent (a platform id in the link becomes the rater id), an MTurk
    preview, or a page saying why the link cannot be used."""
    cfg = bundle.config
    n = _items_per_rater(bundle)
    try:
        arrival = read_arrival(st.query_params.to_dict())
    except InputError as e:
        bad_platform_link_page(f"This survey link is not valid ({e}). Open the survey again from the study page.")
        return
    if arrival is None:
        if cfg.platform != "none":
            name = platform_name(cfg.platform)
            bad_platform_link_page(f"This survey is run through {name}: open it from your {name} study page "
                                   f"(that link carries your {name} ID).")
            return
        consent_page(store, n)
        return
    if arrival.platform != cfg.platform:
        name = platform_name(arrival.platform)
        bad_platform_link_page(f"This survey link is not valid: the survey is not run through {name}. "
                               "Check the link with the researchers.")
        return
    if arrival.preview:
        preview_page(n, arrival.platform)
        return
    if store.is_withdrawn(arrival.participant):
        withdrawn_page()
        return
    if store.has_rater(arrival.participant):  # back again: resume (consent was given the first time)
        try:
            _enter(store.arrive(arrival.platform, arrival.participant, study_id=arrival.study_id,
                                session_id=arrival.session_id))
        except InputError as e:
            bad_platform_link_page(f"This survey link cannot be used: {e}")
        return
    consent_page(store, n, arrival=arrival)


def render() -> None:
    """The rater page: picks the step from the URL's rater token and what the database holds."""
    st.html(CSS)
    if over_limit(st.session_state):  # a rerun loop, whatever started it, ends here
        LOG.warning("survey: a session ran more than %d times in %.0f s; its page stopped", RerunLimit().runs,
                    RerunLimit().window_s)
        st.warning("This page reloaded itself too often and has paused. Reload the page to go on; your "
                   "answers so far are saved.")
        st.stop()
    settings = load_settings()
    store, bundle = get_store(settings), get_bundle(settings)
    rater_id = st.query_params.get(QUERY_KEY)
    if not rater_id:
        arrival_page(store, bundle)
        return
    if store.is_withdrawn(rater_id):
        withdrawn_page()
        return
    if not store.has_rater(rater_id):
        unknown_link_page()
        return
    nxt = store.next_item(rater_id)
    if nxt is None:
        end_page(store, bundle, rater_id)
        return
    done, total = store.progress(rater_id)
    if done == 0 and not st.session_state.get("instructions_seen", False):
        instructions_page(total)
        return
    _, item = nxt
    item_page(store, bundle, rater_id, item, done, total)
